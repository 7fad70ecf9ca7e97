"""Staggered: each system's turn once a period, the turns spread over the period."""
from collections import Counter

from mavformation.runtime.schedule import Staggered

PERIOD_S = 5.0


def _ticks(sched: Staggered, t0: float, dt: float, n: int) -> list[list[int]]:
    return [sched.take(t0 + dt * (k + 1)) for k in range(n)]


def test_every_system_once_a_period_and_never_all_in_one_tick():
    ids = list(range(1, 251)) + [254]          # 250 vehicles and the target, at 50 Hz
    sched = Staggered(ids, 100.0, PERIOD_S)
    per_tick = _ticks(sched, 100.0, 0.02, 500)  # two periods
    first, second = Counter(i for t in per_tick[:250] for i in t), Counter(i for t in per_tick[250:] for i in t)
    assert first == Counter(ids) and second == Counter(ids)
    # 251 turns over 250 ticks: one a tick, two in exactly one of them
    assert max(len(t) for t in per_tick) == 2 and sum(len(t) == 2 for t in per_tick[:250]) == 1


def test_a_systems_turns_are_a_period_apart():
    sched = Staggered([7, 8, 9, 10], 0.0, PERIOD_S)
    when: dict[int, list[float]] = {}
    for k in range(1, 2001):  # 20 s at 100 Hz
        for i in sched.take(k * 0.01):
            when.setdefault(i, []).append(k * 0.01)
    # system k of 4 first at (k + 1) / 4 of a period: 1.25, 2.5, 3.75 and 5 s
    assert [round(when[i][0], 6) for i in (7, 8, 9, 10)] == [1.25, 2.5, 3.75, 5.0]
    for i, ts in when.items():
        assert len(ts) == 4 and all(abs(b - a - PERIOD_S) < 1e-6 for a, b in zip(ts, ts[1:])), (i, ts)


def test_a_stalled_loop_sends_each_turn_once_then_a_period_from_now():
    sched = Staggered([1, 2, 3], 0.0, PERIOD_S)
    assert sorted(sched.take(17.0)) == [1, 2, 3]   # three periods late: once each, not a backlog
    assert sched.take(17.0 + PERIOD_S - 0.01) == []
    assert sorted(sched.take(17.0 + PERIOD_S)) == [1, 2, 3]


def test_no_systems_nothing_due():
    assert Staggered([], 0.0, PERIOD_S).take(1e6) == []
