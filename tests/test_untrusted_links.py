"""Links that cannot be trusted: each row of the untrusted-links table, run again.

The shim is a real process on loopback; the controller is the real CLI. What a row
asserts is what the README's table says: no crash, nothing forged or replayed taken
as new, nothing sent where it was not asked to go, a verdict and exit code that
match what was flown, and every vehicle in a safe mode at the end.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

import impair
from shim_client import Shim
from mission_files import MISSIONS, cut_short

pytestmark = pytest.mark.slow  # flights over MAVLink: left out by -m "not slow"

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
COMMANDS = {"COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_READ", "PARAM_SET", "SET_MODE", "SET_ATTITUDE_TARGET"}


def run(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mavformation", "run", *args], capture_output=True, text=True,
                          timeout=timeout)


def sent_by_us(tlog) -> set[str]:
    """The message types the controller (sysid 255) sent, from its own .tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    kinds = set()
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() == 255:
            kinds.add(msg.get_type())
    return kinds


@pytest.fixture
def shim():
    s = Shim(CYCLIC, "--speedup", "10")
    yield s
    s.stop()


def test_two_vehicles_given_one_port_fail_preflight_before_any_command(shim, tmp_path):
    tlog = tmp_path / "r.tlog"
    p = run(CYCLIC, "--connect", f"1={shim.vehicles[1]}", f"2={shim.vehicles[1]}", f"3={shim.vehicles[3]}",
            "--target", shim.target[1], "--preflight-timeout", "4", "--tlog", str(tlog), "--quiet", timeout=60)
    assert p.returncode == 3, p.stderr
    assert "vehicle 2" in p.stderr and "carries system(s) 1" in p.stderr and "nothing was commanded" in p.stderr
    assert not sent_by_us(tlog) & COMMANDS, sent_by_us(tlog)


def test_target_given_a_vehicle_port_fails_preflight_before_any_command(shim, tmp_path):
    tlog = tmp_path / "r.tlog"
    p = run(CYCLIC, "--connect", *(f"{v}={shim.vehicles[v]}" for v in (1, 2, 3)), "--target", shim.vehicles[3],
            "--preflight-timeout", "4", "--tlog", str(tlog), "--quiet", timeout=60)
    assert p.returncode == 3, p.stderr
    assert "target sysid 200" in p.stderr and "system(s) 3" in p.stderr
    assert not sent_by_us(tlog) & COMMANDS


def test_two_of_three_lost_is_no_success(tmp_path):
    """Two radios out for good at 60 s: both lost 3 s later. Flown for 100 s, not the mission's 240:
    nothing judged here happens after the losses, and the suite is bound by CPU."""
    report, mission = tmp_path / "r.json", cut_short(CYCLIC, tmp_path, 100)
    p = run(str(mission), "--sitl", "--lockstep", "--link-loss", "2@60", "--link-loss", "3@60",
            "--report", str(report), "--quiet")
    rep = json.loads(report.read_text())
    # not reached, and two vehicles whose mode at the end nobody could confirm: the safety code wins
    assert p.returncode == 6, (p.returncode, p.stderr)
    assert rep["formation_reached"] is False and rep["exit_code"] == 6
    assert rep["disengage"]["2"] == rep["disengage"]["3"] == "lost, not heard"
    assert set(rep["lost"]) == {"2", "3"}
    assert any("lost during the run" in problem for problem in rep["verdict_problems"])
    assert rep["disengage"]["1"] == "ok"               # the one still flown is handed back


# ----- flights through impaired and hostile paths -------------------------------------------
# Lock-step: the shim's time moves with the controller's tick, so a machine short of CPU changes
# how long a flight takes, not what is judged (at 10x wall clock two loaded cores lost vehicles).
# Impairments (latency, jitter) and floods are in wall time.

KEY_TEXT = "mavformation untrusted-links test key"
FLIGHT_TIMEOUT_S = 200.0  # wall seconds finish() waits for a flight


class Hook:
    """A proxy rewrite hook that changes frames of one system from its own clock's ``from_boot_s``
    on (the frame's time_boot_ms: vehicle time, so a lock-step flight meets it at the same point
    however fast the machine runs it)."""

    def __init__(self, sysid: int, change, from_boot_s: float = 0.0, count: int | None = None, kind="GLOBAL_POSITION_INT"):
        self.sysid, self.change, self.kind = sysid, change, kind
        self.from_ms = from_boot_s * 1000.0
        self.left = count
        self.changed = 0

    def _mine(self, m) -> bool:
        return m.get_type() == self.kind and m.get_srcSystem() == self.sysid and m.time_boot_ms >= self.from_ms

    def __call__(self, data: bytes) -> bytes:
        if self.left == 0:
            return data
        msgs = impair.parse_frames(data)
        if not msgs or not any(self._mine(m) for m in msgs):
            return data
        out = b"".join(self.change(m) if self._mine(m) else bytes(m.get_msgbuf()) for m in msgs)
        self.changed += 1
        if self.left is not None:
            self.left -= 1
        return out


class Appender:
    """A proxy rewrite hook that appends one queued old datagram to each datagram passing."""

    def __init__(self):
        self.frames: list[bytes] = []

    def __call__(self, data: bytes) -> bytes:
        return data + self.frames.pop(0) if self.frames else data


def restamped(offset_ms: int | None = None, absolute_ms: int | None = None):
    """A change: the same position, its time_boot_ms moved (or set), re-packed unsigned."""
    def change(m) -> bytes:
        t = absolute_ms if absolute_ms is not None else m.time_boot_ms + offset_ms
        return impair.forged_position(m.get_srcSystem(), m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0,
                                      relative_alt_m=m.relative_alt / 1000.0,
                                      vel_ms=(m.vx / 100, m.vy / 100, m.vz / 100), time_boot_ms=t)
    return change


def fast_telemetry(tmp_path, duration_s: int = 240):
    """cyclic-three with its telemetry and setpoints at 20 Hz: the rows were measured there, where
    reordering, forged runs and replays have frames to work on (at 4 Hz, 50 forged positions
    would be 12.5 s without one believed, and the vehicle lost); flown for ``duration_s``."""
    path = cut_short(CYCLIC, tmp_path, duration_s)
    text = path.read_text()
    radio = "telemetry: {position_hz: 4, attitude_hz: 2, airspeed_hz: 6, setpoint_hz: 4, wind_hz: 1}"
    assert radio in text
    path.write_text(text.replace(radio, "telemetry_hz: 20"))
    return path


class Flight:
    """The shim, a proxy per system, and the CLI flying through them."""

    def __init__(self, tmp_path, *shim_args: str, paths: dict | None = None, key: bool = False,
                 run_args: tuple[str, ...] = (), duration_s: int = 240):
        self.tmp = tmp_path
        self.key_args = []
        if key:
            (tmp_path / "key").write_text(KEY_TEXT)
            self.key_args = ["--key", str(tmp_path / "key")]
        mission = str(fast_telemetry(tmp_path, duration_s))
        self.shim = Shim(mission, "--lockstep", *self.key_args, *shim_args)
        timing = ["--lockstep", "%s:%d" % self.shim._shim.lockstep]
        ports = {**{vid: int(c.rsplit(":", 1)[1]) for vid, c in self.shim.vehicles.items()},
                 200: int(self.shim.target[1].rsplit(":", 1)[1])}
        opts = paths or {}
        # the proxies outlive the longest flight finish() waits for: one that stopped before the
        # hand-back left every vehicle "no answer" (exit 6) on a loaded CI machine
        self.paths = {sysid: impair.ImpairedPath(("127.0.0.1", port), lifetime_s=FLIGHT_TIMEOUT_S + 30.0,
                                                 max_datagrams=400_000,
                                                 **opts.get(sysid, {}))
                      for sysid, port in ports.items()}
        self.report = tmp_path / "r.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mavformation", "run", mission, *timing, *self.key_args,
             "--connect", *(f"{v}={self.paths[v].connection_string}" for v in (1, 2, 3)),
             "--target", self.paths[200].connection_string, "--report", str(self.report), "--quiet", *run_args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def controller_port(self, sysid: int, timeout_s: float = 20.0) -> int:
        """The controller's own UDP port for a system's link (the proxy has heard it)."""
        deadline = time.monotonic() + timeout_s
        while self.paths[sysid].client is None and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.paths[sysid].client[1]

    def finish(self, timeout_s: float = FLIGHT_TIMEOUT_S):
        try:
            out, err = self.proc.communicate(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            for p in self.paths.values():
                p.close()
            self.shim.stop()
        rep = json.loads(self.report.read_text()) if self.report.exists() else None
        return self.proc.returncode, out, err, rep


def test_forged_times_a_flood_and_jitter_change_nothing(tmp_path):
    """No key. A forged target frame stamped 0xFFFFFF00, 30 of vehicle 1's positions (1.5 s) stamped
    1000 s ahead, 20+-5 ms of jitter on vehicle 2's link, and 100 000 datagrams from 1000 source
    ports at vehicle 3's link, 20 000 a second: the flight runs its 150 s, reaches its formation,
    and the flood gets nothing back.

    Lock-step: at 10x wall clock a loaded machine (2 cores, the suite beside it) lost vehicles in
    a few tenths of a wall second (vehicle 1 at 62.9 s, all three once), for want of CPU, not of
    anything the links did. Lock-step keeps every refusal this test counts and takes the clock
    out. The flood comes from a process of its own (impair.flood_apart): from this one it starved
    the proxies' threads. 30 forged, not 50: 50 at 20 Hz were 2.5 s without a position to believe,
    a breath from the 3 s after which a vehicle is lost. Flown for 150 s of the mission's 240: the
    forgeries come by the vehicles' 60th second, and every frame here passes through a proxy in
    Python, so this flight was one of the suite's costliest (the suite is bound by CPU)."""
    target_hook = Hook(200, restamped(absolute_ms=0xFFFFFF00), from_boot_s=40.0, count=1)
    v1_hook = Hook(1, restamped(offset_ms=1_000_000), from_boot_s=60.0, count=30)  # 1.5 s at 20 Hz
    jitter = impair.Impairment(latency_s=0.02, jitter_s=0.005)
    paths = {200: {"rewrite": target_hook}, 1: {"rewrite": v1_hook}, 2: {"down": jitter}}
    f = Flight(tmp_path, paths=paths, duration_s=150)
    port = f.controller_port(3)
    time.sleep(2.0)
    back = sum(impair.flood_apart(port, datagrams=50_000, source_ports=500, seed=seed, max_s=30.0,
                                  rate_per_s=20_000.0) for seed in (1, 2))
    code, out, err, rep = f.finish()
    assert code == 0, (code, err, rep and rep["verdict_problems"])
    assert back == 0                                   # nothing sent to an address not given
    assert rep["formation_reached"] and rep["duration_s"] >= 149.0
    assert target_hook.changed == 1 and v1_hook.changed == 30
    clocks, links = rep["refused"]["clock"], rep["refused"]["links"]
    assert clocks["target 200"]["ahead"] == 1          # the forged stamp refused, the estimate kept
    # none of the 1000 s jumps believed, each refused as ahead. When this flew at 10x wall clock, a
    # starved reader also made a few genuine reports look early and refused them (seen once: 103
    # for 50), and a shim that stalled and skipped ahead was re-learned (seen once: one resync);
    # the bounds allow both. Neither is a jump of 1000 s believed
    assert clocks["1"]["ahead"] >= 30 and clocks["1"]["largest_resync_s"] < 100.0, clocks["1"]
    assert clocks["2"]["stale"] > 50                   # jitter reorders: the older of each pair refused
    flooded = next(c for spec, c in links.items() if spec == f.paths[3].connection_string)
    assert flooded["foreign_datagrams"] >= 95_000      # the kernel may drop a few under the burst
    assert rep["target_estimate_vs_reports_m"]["max"] < 10.0
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}


def test_signed_links_refuse_relayed_and_replayed_frames(tmp_path):
    """--key on both sides. Vehicle 1's positions relayed 300 m north (re-packed unsigned) from
    its 100th second on; vehicle 3's frames captured, replayed in its path, and replayed again
    from a new port; a flood at vehicle 2's link. Nothing forged or replayed is believed:
    vehicle 1 is lost for want of a position it can trust, and the verdict says so.
    Lock-step, as the flood test above and for its reason: at 10x wall clock the flood lost
    vehicle 2 as well in 2 of 6 runs on this machine, for want of CPU. Flown for 150 s of the
    mission's 240: vehicle 1 is lost by its 104th second, the replays come from the start."""
    relay = Hook(1, impair.PositionOffset(1, 300.0)._frame, from_boot_s=100.0)
    in_path = Appender()
    f_paths = {1: {"rewrite": relay}, 3: {"capture": True, "rewrite": in_path}}
    f = Flight(tmp_path, paths=f_paths, key=True, duration_s=150)
    port2, port3 = f.controller_port(2), f.controller_port(3)
    time.sleep(3.0)
    captured = list(f.paths[3].captured[:1201])
    in_path.frames = list(captured)   # a man in the middle: each genuine datagram, then an old one
    outside = impair.replay(port3, captured, delay_s=0.0)
    back = impair.flood_apart(port2, datagrams=20_000, source_ports=200, seed=3, max_s=20.0, rate_per_s=20_000.0)
    code, out, err, rep = f.finish()
    assert back == 0 and outside.bytes_back == 0
    # the relay starts at vehicle 1's 100th second; run time starts after preflight (30 s of the
    # vehicles' time here: lost at 73.05 s with the machine loaded past its cores), and a vehicle
    # is lost after 3 s without a position believed: 40 s allows any preflight up to a minute
    assert rep["lost"].keys() == {"1"} and 40.0 < rep["lost"]["1"] < 104.0, rep["lost"]
    assert rep["formation_reached"] is False and code == 5, (code, err)
    assert any(p.startswith("vehicle(s) 1 lost") for p in rep["verdict_problems"]), rep["verdict_problems"]
    links = rep["refused"]["links"]
    v1 = links[f.paths[1].connection_string]
    v3 = links[f.paths[3].connection_string]
    # every relayed position refused (the relay goes on a moment after the controller has closed)
    assert v1["unsigned"] >= 0.9 * relay.changed > 100
    assert v3["foreign_datagrams"] >= len(captured) - 5  # the replay from a new port: not a peer
    appended = len(captured) - len(in_path.frames)
    assert appended > 500 and v3["bad_signature"] >= appended - 5  # the replay in the path: not new
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}  # 1 still heard in GUIDED: handed back


def test_thirty_percent_loss_and_duplicates_from_the_start(tmp_path):
    """30 % of datagrams lost both ways on every link, 10 % duplicated: preflight retries what
    is not answered, duplicates are refused as not new, nobody is lost, the orbits hold to
    within a few metres of the tolerance, and the verdict says what was flown.
    Lock-step: losses need no wall clock, and a busy machine then changes nothing. A lost command
    is sent again after 0.2 s, not 1 s (--answer-timeout): the frozen shim answers within
    milliseconds, and half the tries here go unanswered (16 s of the test's 30 were those waits)."""
    lossy = impair.Impairment(loss=0.3, duplicate=0.1)
    paths = {sysid: {"up": lossy, "down": lossy, "seed": sysid} for sysid in (1, 2, 3, 200)}
    f = Flight(tmp_path, paths=paths, run_args=("--answer-timeout", "0.2"))
    code, out, err, rep = f.finish()
    assert rep is not None, err
    # the ranges sit at the edge of the 8 m bound (tolerance + 2 noise_m): reached in most
    # runs, 8.27 m seen once; either way the exit code must match the verdict
    assert code == (0 if rep["formation_reached"] else 5), (code, rep["disengage"], rep["lost"], err)
    assert max(e["max"] for e in rep["range_error_vs_reports_m"].values()) < 10.0
    (layer,) = rep["balanced_layers"]
    assert layer["gap_error_deg"] < 8.0
    assert rep["lost"] == {}
    assert all(rep["refused"]["clock"][v]["stale"] > 100 for v in "123")  # duplicates
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}


def test_a_target_that_stops_reporting_ends_the_run_safely(tmp_path):
    """The target falls silent for good at 131 s (shim time): a warning, the estimate held for
    target.lost_after_s (10 s), then every vehicle to LOITER and exit 4 with the report kept."""
    report = tmp_path / "r.json"
    p = run(CYCLIC, "--sitl", "--lockstep", "--link-loss", "200@131", "--report", str(report), "--quiet")
    assert p.returncode == 4, (p.returncode, p.stderr)
    assert "target sysid 200: no report for" in p.stderr
    rep = json.loads(report.read_text())
    assert rep["formation_reached"] is False and rep["exit_code"] == 4
    assert 125.0 < rep["target_lost_at_s"] < 145.0        # run time: the shim started a few s earlier
    assert any("flying on its estimate" in w for w in rep["warnings"])
    assert rep["disengage"] == {"1": "ok", "2": "ok", "3": "ok"}


def test_require_signing_without_a_key_is_bad_input(tmp_path):
    p = run(CYCLIC, "--sitl", "--lockstep", "--require-signing", "--quiet", timeout=60)
    assert p.returncode == 2 and "--require-signing needs --key" in p.stderr


def test_a_vehicle_that_does_not_sign_fails_preflight_by_name(shim, tmp_path):
    """The controller has a key, the shim none: every frame arrives unsigned and is refused;
    preflight says so instead of 'no heartbeat', and commands nothing."""
    (tmp_path / "key").write_text(KEY_TEXT)
    tlog = tmp_path / "r.tlog"
    p = run(CYCLIC, "--connect", *(f"{v}={shim.vehicles[v]}" for v in (1, 2, 3)), "--target", shim.target[1],
            "--key", str(tmp_path / "key"), "--require-signing", "--preflight-timeout", "3", "--tlog", str(tlog),
            "--quiet", timeout=60)
    assert p.returncode == 3, p.stderr
    assert "vehicle 1" in p.stderr and "unsigned" in p.stderr
    assert not sent_by_us(tlog) & COMMANDS


def test_an_absurd_trim_airspeed_is_dropped_with_a_warning(shim, tmp_path):
    """AIRSPEED_CRUISE scales the thrust's feed-forward: a vehicle that says 500 m/s (outside its own
    AIRSPEED_MIN..MAX) is flown from the mission's airspeed instead, and the report says so."""
    from pymavlink import mavutil

    from shim_client import Client
    c = Client(shim.vehicles[2])
    c.mav.param_set_send(2, 1, b"AIRSPEED_CRUISE", 500.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    c.wait("PARAM_VALUE", condition=lambda m: m.param_id == "AIRSPEED_CRUISE" and m.param_value == 500.0)
    c.close()
    mission = tmp_path / "short.yaml"
    mission.write_text(open(CYCLIC).read().replace("duration_s: 240", "duration_s: 50"))
    report = tmp_path / "r.json"
    p = run(str(mission), "--connect", *(f"{v}={shim.vehicles[v]}" for v in (1, 2, 3)), "--target", shim.target[1],
            "--speedup", "10", "--report", str(report), "--quiet", timeout=120)
    assert p.returncode in (0, 5), p.stderr
    warnings = json.loads(report.read_text())["warnings"]
    assert any("vehicle 2: AIRSPEED_CRUISE 500 is outside its airspeed limits" in w for w in warnings), warnings
    assert not any("vehicle 1: AIRSPEED_CRUISE" in w or "vehicle 3: AIRSPEED_CRUISE" in w for w in warnings), warnings
