"""Time per system: each system's boot clock mapped onto the controller's, lies refused."""
import pytest

from mavformation.mav.clock import MAX_AHEAD_S, RESYNC_REPORTS, SystemClock

KIND = "GLOBAL_POSITION_INT"


def feed(clock: SystemClock, boot0_s: float, start_s: float, n: int, period_s: float, latency_s=lambda k: 0.0):
    """Reports stamped on a clock booted ``boot0_s`` before the controller's zero, sent from
    ``start_s`` every ``period_s``; returns the controller times they map to."""
    out = []
    for k in range(n):
        sent = start_s + k * period_s
        out.append(clock.accept(KIND, boot0_s + sent, sent + latency_s(k)))
    return out


def test_systems_booted_apart_map_onto_one_clock():
    # two aircraft booted 35 s apart report the same instant: both map to it
    a, b = SystemClock(), SystemClock()
    ta = feed(a, 100.0, 10.0, 50, 0.05, lambda k: 0.01 + 0.02 * (k % 3))
    tb = feed(b, 65.0, 10.0, 50, 0.05, lambda k: 0.01 + 0.02 * (k % 2))
    # once each has seen its fastest path (latency 0.01 s), a report maps to its send time + 0.01
    assert abs(ta[-1] - (10.0 + 49 * 0.05 + 0.01)) < 1e-9
    assert abs(tb[-1] - (10.0 + 49 * 0.05 + 0.01)) < 1e-9
    assert abs(a.offset_s - (-100.0 + 0.01)) < 1e-9 and abs(b.offset_s - (-65.0 + 0.01)) < 1e-9


def test_jitter_does_not_age_a_report_more_than_its_own_delay():
    clock = SystemClock()
    lat = [0.15, 0.25, 0.2, 0.18, 0.22] * 20
    mapped = feed(clock, 5.0, 0.0, 100, 0.05, lambda k: lat[k])
    # the offset settles on the smallest latency seen (0.15 s): each report's mapped time is
    # its send time + 0.15, so its age at receipt is its own extra delay, never negative
    for k in range(10, 100):
        if mapped[k] is not None:
            assert abs(mapped[k] - (k * 0.05 + 0.15)) < 1e-9


def test_reordered_and_duplicated_reports_are_refused():
    clock = SystemClock()
    assert clock.accept(KIND, 10.0, 1.0) is not None
    assert clock.accept(KIND, 10.2, 1.2) is not None
    assert clock.accept(KIND, 10.1, 1.25) is None      # sent before the newest: reordered
    assert clock.accept(KIND, 10.2, 1.3) is None       # the same stamp again: a duplicate
    assert clock.accept("ATTITUDE", 10.1, 1.3) is not None   # newest of its own kind
    assert clock.counts.stale == 2


def test_a_stamp_from_the_future_is_refused_and_does_not_move_the_clock():
    clock = SystemClock()
    feed(clock, 50.0, 0.0, 20, 0.05)
    offset = clock.offset_s
    # a forged frame: time_boot_ms 0xFFFFFF00 (about 4.3 million seconds of uptime)
    assert clock.accept(KIND, 0xFFFFFF00 / 1000.0, 1.0) is None
    # and 50 frames 1000 s ahead, interleaved with the real stream, never take over
    for k in range(50):
        t = 1.0 + 0.05 * k
        assert clock.accept(KIND, 50.0 + t + 1000.0, t + 0.001) is None
        assert clock.accept(KIND, 50.0 + t + 0.02, t + 0.02) is not None
    assert abs(clock.offset_s - offset) < 1e-9 and clock.counts.ahead == 51 and clock.counts.resyncs == 0


def test_ahead_within_the_margin_is_believed():
    clock = SystemClock()
    clock.accept(KIND, 10.0, 1.0)
    # a faster path than any before: the stamp maps slightly past its receipt, not refused
    assert clock.accept(KIND, 10.3, 1.3 - MAX_AHEAD_S / 2) is not None


def test_a_reboot_is_believed_once_the_whole_stream_agrees():
    clock = SystemClock()
    feed(clock, 500.0, 0.0, 40, 0.05)          # up for 500 s
    results = feed(clock, -2.0, 2.0, 40, 0.05)  # rebooted: its clock starts again at 0
    first = next(k for k, r in enumerate(results) if r is not None)
    # believed only after RESYNC_REPORTS refused reports spanning RESYNC_SPAN_S (1 s: 20 reports)
    assert first == max(RESYNC_REPORTS - 1, 20) and all(r is not None for r in results[first:])
    assert clock.counts.resyncs == 1
    # offset (received - stamped) before: -500 s (booted 500 s before zero); after: +2 s
    assert clock.counts.largest_resync_s == 502.0
    assert abs(results[-1] - (2.0 + 39 * 0.05)) < 1e-9


def test_a_slow_remote_clock_is_followed():
    # a simulator falling 5 % behind: its stamps advance 0.95 s per controller second
    clock = SystemClock()
    mapped = [clock.accept(KIND, 0.95 * (k * 0.05), k * 0.05) for k in range(400)]
    # the windowed minimum follows within window x drift (2 s x 5 % = 0.1 s)
    assert all(m is not None for m in mapped)
    assert abs(mapped[-1] - 399 * 0.05) <= 0.1 + 1e-9


def test_link_delay_is_half_the_smallest_recent_round_trip():
    from mavformation.mav.clock import LinkDelay
    d = LinkDelay(window_s=10.0)
    assert d.one_way_s == 0.0
    d.on_reply(0.0, 1.2)
    d.on_reply(1.0, 2.0)
    d.on_reply(2.0, 3.4)
    assert d.one_way_s == pytest.approx(0.5)
    d.on_reply(3.0, 2.0)    # an echo "from the future": not ours
    d.on_reply(0.0, 30.0)   # a 30 s round trip: not ours either
    assert d.one_way_s == pytest.approx(0.5)
    d.on_reply(20.0, 20.8)  # the 1.0 s trip has left the window
    assert d.one_way_s == pytest.approx(0.4)


def test_a_measured_latency_makes_a_steady_delay_visible_in_the_mapped_time():
    """500 ms on the way, always: receipts alone map each report to its receipt; with the
    delay known it maps to when it was true."""
    clock = SystemClock()
    for k in range(20):
        t = clock.accept("GLOBAL_POSITION_INT", 100.0 + 0.1 * k, 0.5 + 0.1 * k)
    assert t == pytest.approx(0.5 + 1.9)
    clock.latency_s = 0.5
    t = clock.accept("GLOBAL_POSITION_INT", 102.0, 2.5)
    assert t == pytest.approx(2.0)
