"""simulate's compiled engine (compiled.py) against the numpy engine, which it must fly the same.

The laws are the same functions in both; what the compiled engine writes anew is which law
runs on which links, the loop, the recorder's feed and the filter's estimates made ahead.
The two are not bit-equal (numpy's SIMD atan2, hypot, asin and log differ from the C
library's in the last bit), so trajectories are compared to a micrometre and reports,
which round, field by field.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavformation.mission import Mission, Tracking, Wind, load_mission
from mavformation.simulate import EngineError, simulate

pytest.importorskip("numba", reason="the compiled engine needs numba (pip install 'mavformation[fast]')")

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions" / "paper"
FIG6 = PAPER / "fig6-uniform-angle-two-orbits.yaml"
CYCLIC_THREE = ROOT / "missions" / "fixed-wing" / "cyclic-three.yaml"
GUSTY = Wind(3.0, -2.0, 0.5, 5.0, 1)  # 3.6 m/s to the east-south-east, gusts of 0.5 m/s over 5 s
# one compile (about a minute on this machine, then numba's cache): every test here on one worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("compiled")]


def _mission(path: Path) -> Mission:
    """The mission as the compiled engine flies it: cyclic-three as shipped flies the standoff law
    in a band with a target filter that follows turns (numpy only), so here by the paper's (5) at its
    fixed 20 m/s with the constant-velocity filter, as it was shipped before."""
    m = load_mission(path)
    if m.tracking.law == "standoff":
        m = dataclasses.replace(m, tracking=Tracking(law="paper"), target=dataclasses.replace(m.target, model="velocity"),
                                vehicles=tuple(dataclasses.replace(v, airspeed_band_mps=None) for v in m.vehicles))
    return m


def _without_engine(report: dict) -> str:
    return json.dumps({k: v for k, v in report.items() if k != "engine"}, sort_keys=True)


@pytest.mark.parametrize("name", [
    "fig6-uniform-angle-two-orbits",   # chain_angle through virtual agents (11)
    "fig8c-balanced-triangle",         # all-to-all (13) over distance chains (16): the hierarchy
    "fig9-avoidance-on",               # avoidance (18), orbit variant
    "fig9-avoidance-safety",           # and the safety filter
    "balanced-ring",                   # ring (14), engaged from random starts
])
def test_the_compiled_engine_reports_what_the_numpy_engine_reports(name):
    mission = load_mission(PAPER / f"{name}.yaml")
    fast, slow = simulate(mission, engine="compiled"), simulate(mission)
    assert fast.report["engine"] == "compiled" and "engine" not in slow.report
    assert _without_engine(fast.report) == _without_engine(slow.report)
    a, b = fast.history.arrays(fast.plan), slow.history.arrays(slow.plan)
    assert len(a["t_s"]) == len(b["t_s"]) == int(round(mission.duration_s / 0.05))
    for field in ("x_m", "y_m", "total_rps", "avoidance_rps"):
        np.testing.assert_allclose(a[field], b[field], rtol=0, atol=1e-6, err_msg=field)


@pytest.mark.parametrize("path", [FIG6, CYCLIC_THREE], ids=["fig6", "cyclic-three"])
def test_wind_and_its_gusts_fly_the_same_in_both_engines(path):
    """The same truth on every tick (wind.py, through simulate's ``_Air``): the reports equal field
    for field, the trajectories to a micrometre, as in calm air."""
    mission = dataclasses.replace(_mission(path), wind=GUSTY)
    fast, slow = simulate(mission, engine="compiled"), simulate(mission)
    assert _without_engine(fast.report) == _without_engine(slow.report)
    assert fast.report["wind_truth_mps"] == slow.report["wind_truth_mps"]
    a, b = fast.history.arrays(fast.plan), slow.history.arrays(slow.plan)
    for field in ("x_m", "y_m", "total_rps", "avoidance_rps"):
        np.testing.assert_allclose(a[field], b[field], rtol=0, atol=1e-6, err_msg=field)


@pytest.mark.parametrize("path, t_s, atol_m", [(FIG6, 0.1, 0.01), (CYCLIC_THREE, 0.5, 0.01)],
                         ids=["fig6", "cyclic-three"])
def test_the_wind_moves_the_compiled_flight_by_wind_times_time(path, t_s, atol_m):
    """A steady 3 m/s east, 2 m/s south. Early on, before the two flights' commands part (at
    first every turn is at its roll limit in both), each vehicle is displaced from its calm
    flight by the wind times the time: (0.3, -0.2) m at 0.1 s, (1.5, -1.0) m at 0.5 s. Later the
    paper's law pulls it back towards its orbit, so that over the flight the displacement is tens
    of metres, not the wind's 320-870 m, but the flights stay apart."""
    calm_m = _mission(path)
    calm = simulate(calm_m, engine="compiled")
    windy = simulate(dataclasses.replace(calm_m, wind=Wind(3.0, -2.0)), engine="compiled")
    a, c = windy.history.arrays(windy.plan), calm.history.arrays(calm.plan)
    row = int(np.flatnonzero(np.isclose(a["t_s"], t_s))[0])
    np.testing.assert_array_equal(a["x_m"][0], c["x_m"][0])  # the same start
    np.testing.assert_allclose(a["x_m"][row] - c["x_m"][row], 3.0 * t_s, rtol=0, atol=atol_m)
    np.testing.assert_allclose(a["y_m"][row] - c["y_m"][row], -2.0 * t_s, rtol=0, atol=atol_m)
    moved = np.hypot(a["x_m"][-1] - c["x_m"][-1], a["y_m"][-1] - c["y_m"][-1])
    assert np.all(moved > 0.1) and np.all(moved < math.hypot(3.0, -2.0) * calm_m.duration_s / 3)
    assert windy.report["wind_truth_mps"] == {"east": {"mean": 3.0}, "north": {"mean": -2.0}}
    assert "wind_truth_mps" not in calm.report


def test_wind_under_the_standoff_law_is_still_refused():
    mission = dataclasses.replace(load_mission(CYCLIC_THREE), wind=GUSTY)
    assert mission.tracking.law == "standoff"  # as shipped
    with pytest.raises(EngineError, match="the standoff range law"):
        simulate(mission, engine="compiled")


@pytest.mark.parametrize("spawn_seed", [2, 7])
def test_random_starts_and_noise_seeds_fly_the_same_in_both_engines(spawn_seed):
    mission = load_mission(PAPER / "fig8a-balanced-line.yaml").with_seed(spawn_seed)
    fast, slow = simulate(mission, seed=spawn_seed, engine="compiled"), simulate(mission, seed=spawn_seed)
    assert _without_engine(fast.report) == _without_engine(slow.report)
    assert fast.report["engaged_at_s"] == slow.report["engaged_at_s"] is not None


def test_the_compiled_engine_is_deterministic_per_seed():
    mission = load_mission(PAPER / "fig9-avoidance-on.yaml")

    def flown(seed: int) -> dict:
        result = simulate(mission, seed=seed, engine="compiled")
        return result.history.arrays(result.plan)
    runs = [flown(s) for s in (4, 4, 5)]
    assert np.array_equal(runs[0]["x_m"], runs[1]["x_m"]) and np.array_equal(runs[0]["y_m"], runs[1]["y_m"])
    assert not np.array_equal(runs[0]["x_m"], runs[2]["x_m"])  # the seed drives the target's noise


def test_a_mission_the_compiled_engine_cannot_fly_is_refused_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "mavformation", "simulate", "missions/beyond/two-targets.yaml",
                           "--engine", "compiled", "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: --engine compiled: missions/beyond/two-targets.yaml: the compiled engine does not fly several "
        "targets; the numpy engine does"]
    with pytest.raises(EngineError, match="radio outages"):
        simulate(load_mission(PAPER / "fig6-uniform-angle-two-orbits.yaml"), outages=[(1, 10.0, 20.0)],
                 engine="compiled")


def test_the_cache_folder_changes_with_any_function_compiled_into_the_loop(monkeypatch):
    """numba checks only the compiled function's own file: a law edited elsewhere must not be
    flown from the machine code of the old one."""
    import inspect

    from mavformation import compiled
    from mavformation.laws import geometry, safety

    functions = compiled._callees(compiled._fly)
    assert {geometry.wrap_pi, safety.project_yaw_rates_rps, compiled._step_rates} <= set(functions)
    before = compiled._cache_dir(functions)
    source = inspect.getsource
    monkeypatch.setattr(inspect, "getsource", lambda f: source(f) + ("#" if f is geometry.wrap_pi else ""))
    assert compiled._cache_dir(functions) != before


def test_a_cold_cache_is_told_apart_from_a_warm_one(tmp_path, monkeypatch):
    """simulate says "compiling ..." before a minute of silence, and only then."""
    from mavformation import compiled

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    compiled._loop_cache_dir.cache_clear()  # read once a process, as numba reads it
    monkeypatch.setattr(compiled, "_loop_cache_dir", compiled._loop_cache_dir.__wrapped__)
    assert compiled.cold()
    folder = Path(compiled._cache_dir(compiled._callees(compiled._fly)))
    (folder / "mavformation").mkdir(parents=True)
    (folder / "mavformation" / "compiled._swept_rows_loops-456.py311.nbi").write_bytes(b"")
    assert compiled.cold()   # the recorder's sweep, compiled into the same folder, is not the loop
    (folder / "mavformation" / "compiled._fly-123.py311.nbi").write_bytes(b"")
    assert not compiled.cold()


def test_estimates_made_ahead_in_any_chunks_are_the_filters_tick_by_tick():
    """The compiled loop's target estimates, made a chunk ahead of it in uneven steps, equal
    what simulate's numpy loop asks of the filter each tick (a report where one is sent, then
    ``estimate`` of that tick), bit for bit."""
    from mavformation.compiled import Estimates
    from mavformation.estimation import TargetEstimator
    from mavformation.simulate import _TargetTrack

    mission = load_mission(PAPER / "fig9-avoidance-safety.yaml")  # 10 Hz reports, 2 % dropped, at 100 Hz
    target = mission.target

    def filter_() -> TargetEstimator:
        return TargetEstimator(target.accel_noise_mps2, target.measurement.noise_m)
    track = _TargetTrack.of(mission, target, 3, 0.0)
    serial, expected = filter_(), []
    for k in range(len(track.t)):
        if track.reported[k]:
            serial.report(track.t[k], track.x[k] + track.noise_x[k], track.y[k] + track.noise_y[k])
        e = serial.estimate(track.t[k])
        expected.append((e.x_m, e.y_m, e.vx_mps, e.vy_mps))
    assert sum(track.reported) < len(track.t) / 5  # most ticks extrapolate from an older report

    made = Estimates(track, filter_())
    rng = np.random.default_rng(0)
    while made.made < len(track.t):
        rows = made.upto(made.made + int(rng.integers(1, 700)))
    assert np.array_equal(rows, np.array(expected))


def test_the_loops_rows_do_not_grow_with_the_flight(monkeypatch):
    """The loop writes two chunks' rows in turn, not the whole flight's: mid-flight, what
    compiled.py holds (numpy's arrays are traced by tracemalloc) is a fraction of six rows of an
    80 s flight, and a 20 s flight holds as much."""
    import tracemalloc

    from mavformation import compiled
    from mavformation.mission import parse_mission

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_core import team

    def held_mid_flight(seconds: float) -> int:
        m = parse_mission(team(100, "chain_angle", orbit_m=300.0, duration_s=seconds), "<chain-100>")
        simulate(dataclasses.replace(m, duration_s=0.1, window_s=0.1), engine="compiled")  # the cache loaded
        held: list[int] = []
        fly = compiled.fly

        def counting(*args, **kwargs):
            def progress(k: int) -> None:   # after each chunk: what compiled.py's lines hold now
                snap = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(True, compiled.__file__)])
                held.append(sum(stat.size for stat in snap.statistics("filename")))
            return fly(*args[:9], progress, *args[10:], **kwargs)
        monkeypatch.setattr(compiled, "fly", counting)
        tracemalloc.start()
        try:
            simulate(m, engine="compiled")
        finally:
            tracemalloc.stop()
            monkeypatch.setattr(compiled, "fly", fly)
        return max(held)
    whole_flight_rows = 6 * 8 * 100 * 8000   # six rows of 100 agents over 80 s at 100 Hz: 38 MB
    long, short = held_mid_flight(80.0), held_mid_flight(20.0)
    assert long < whole_flight_rows / 4
    assert long <= 1.1 * short
