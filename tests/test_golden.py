"""Behaviour frozen: a few shipped missions' reports against the recorded set in tests/golden/.

``scripts/golden_reports.py`` flies every shipped mission (lock-step over the bundled shim,
and ``simulate``) and compares the reports, scrubbed of what differs run to run, with the
set recorded by ``--record``. Here: one ArduPlane mission and one PX4 mission in lock-step,
and four missions' offline ``simulate``. A mission whose behaviour changes on purpose is
re-recorded (``python scripts/golden_reports.py --record MISSION``) in the commit that
changes it.
"""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("golden_reports", ROOT / "scripts" / "golden_reports.py")
assert _spec is not None and _spec.loader is not None
golden = importlib.util.module_from_spec(_spec)
sys.modules["golden_reports"] = golden  # its dataclass looks its module up
_spec.loader.exec_module(golden)

LOCKSTEP = ["fixed-wing/cyclic-three", "fixed-wing/px4-sih-cyclic-three"]  # ArduPlane; PX4 (OFFBOARD)
ALL = [golden.mission_key(m) for m in golden.mission_files([])]
# in CI a few offline ones beside the two flights (all 27 were 2-4 min of one worker); the
# script compares every shipped mission both ways when run by hand, as each split was
SIMULATE = ["paper/balanced-ring", "paper/fig9-avoidance-safety", "fixed-wing/px4-sih-cyclic-three-wind",
            "beyond/two-targets"]


def _same(kind: str, key: str) -> None:
    if key in golden.EXCLUDED[kind]:
        pytest.skip(golden.EXCLUDED[kind][key])
    outcome = golden.one(kind, golden.MISSIONS / f"{key}.yaml", record=False)
    assert outcome.ok, outcome.line


@pytest.mark.slow
@pytest.mark.parametrize("key", LOCKSTEP)
def test_lockstep_report_as_recorded(key):
    _same("lockstep", key)


@pytest.mark.slow
@pytest.mark.parametrize("key", SIMULATE)
def test_simulate_report_as_recorded(key):
    _same("simulate", key)


def test_every_shipped_mission_is_recorded():
    missing = [f"{kind} {key}" for kind in golden.KINDS for key in ALL
               if key not in golden.EXCLUDED[kind] and not golden.golden_path(kind, key).exists()]
    assert not missing, f"not in tests/golden/ (scripts/golden_reports.py --record): {missing}"


def test_scrub_drops_what_differs_run_to_run():
    report = {"tick_latency_ms": {"p50": 1.0}, "missed_ticks": 0,
              "refused": {"clock": {"1": {"accepted": 5, "stale": 2}},
                          "links": {"udpout:127.0.0.1:4000": {"bad_frames": 0, "bytes_in": 9, "bytes_out": 3}}},
              "link_bytes_per_s": {"1": {"down": 8.0, "up": 5.0, "down_by_message": {"COMMAND_ACK": 2.0, "ATTITUDE": 6.0},
                                         "up_by_message": {"HEARTBEAT": 9.8, "COMMAND_LONG": 1.0, "X": 1.0}}}}
    assert golden.scrub(report) == {
        "missed_ticks": 0, "refused": {"clock": {"1": {"accepted": 5}}, "links": [{"bad_frames": 0}]},
        "link_bytes_per_s": {"1": {"down_by_message": {"ATTITUDE": 6.0}, "up_by_message": {"X": 1.0}}}}


def test_first_difference_names_the_field():
    old = {"a": 1, "links": [{"angle_deg": {"mean": 72.0}}], "b": [1, 2]}
    assert golden.first_difference(old, json.loads(json.dumps(old))) is None
    new = {"a": 1, "links": [{"angle_deg": {"mean": 72.5}}], "b": [1, 2]}
    assert golden.first_difference(old, new).startswith(".links[0].angle_deg.mean: recorded 72.0, now 72.5")
    assert "missing" in golden.first_difference(old, {"a": 1, "links": old["links"]})
    assert "1 items recorded, 2 now" in golden.first_difference({"b": [1]}, {"b": [1, 2]})
    assert "recorded 1, now 1.0" in golden.first_difference({"a": 1}, {"a": 1.0})  # int vs float is a change


def test_history_statistics_allow_another_cpus_last_bits_and_nothing_more(tmp_path):
    """A history flown on another CPU differs in its last bits (1e-12 m measured): within the
    tolerance. A change of behaviour moves a column's sum by far more: a difference, named."""
    import numpy as np
    rng = np.random.default_rng(0)
    x = rng.normal(200.0, 80.0, size=(1800, 3))
    np.savez(tmp_path / "a.npz", x_m=x, t_s=np.arange(1800) * 0.05, spec=np.array("{}"))
    np.savez(tmp_path / "b.npz", x_m=x + 1.5e-12, t_s=np.arange(1800) * 0.05, spec=np.array("{}"))
    np.savez(tmp_path / "c.npz", x_m=x + np.where(np.arange(1800)[:, None] == 900, 0.01, 0.0),
             t_s=np.arange(1800) * 0.05, spec=np.array("{}"))
    a, b, c = (json.loads(json.dumps({"history_stats": golden.history_stats(tmp_path / f"{k}.npz")})) for k in "abc")
    assert golden.first_difference(a, b) is None
    assert golden.first_difference(a, c).startswith(".history_stats.x_m.sum[")  # 1 cm at one sample
    assert a["history_stats"]["spec"]["sha256"]  # text is compared exactly
