"""Issue 14: many seeds flown as one batch give each seed the report its own `simulate` gives,
bit for bit (compared as JSON text, so that even a last-bit difference fails)."""
import json
from dataclasses import replace

import numpy as np
import pytest

from mission_files import paper
from mavformation.batch import NotBatchable, simulate_batch, simulate_seeds, stack_plans
from mavformation.estimation import SeedEstimates, TargetEstimate
from mavformation.mission import Wind
from mavformation.plan import make_plan
from mavformation.simulate import simulate
from mavformation.spawn import initial_poses
from mavformation.step import Snapshot, step
from mavformation.sweep import seed_problems, sweep


def same_as_serial(mission, seeds, record_dt_s=0.05):
    """Every seed's batched report and history against its own serial run's."""
    for seed, got in zip(seeds, simulate_seeds(mission, seeds, record_dt_s=record_dt_s)):
        want = simulate(mission.with_seed(seed), seed=seed, record_dt_s=record_dt_s)
        assert json.dumps(got.report, sort_keys=True) == json.dumps(want.report, sort_keys=True), seed
        g, w = got.history.arrays(got.plan), want.history.arrays(want.plan)
        assert g.keys() == w.keys() and all(np.array_equal(g[k], w[k]) for k in w), seed


def shortened(name, duration_s):
    return replace(paper(name), duration_s=duration_s)


def test_fig8a_batched_equals_serial():
    """Leaders all-to-all, their order read at engagement (per seed), phase chains: 4 seeds, 30 s."""
    same_as_serial(shortened("fig8a-balanced-line", 30.0), [0, 3, 7, 11])


@pytest.mark.parametrize("name", ["fig9-avoidance-on", "fig9-avoidance-safety"])
def test_avoidance_batched_equals_serial(name):
    """Eq. (18) over per-seed close pairs; the safety filter solved seed by seed."""
    same_as_serial(shortened(name, 30.0), [0, 1, 2])


@pytest.mark.parametrize("name", ["fig6-uniform-angle-two-orbits", "fig7-uniform-distance-two-orbits"])
def test_virtual_agents_batched_equals_serial(name):
    """Eq. (11)'s projections with per-seed pursuit orders (who is projected onto whom)."""
    same_as_serial(shortened(name, 30.0), [0, 1, 2])


def test_the_wind_and_its_gusts_batched_equal_serial():
    """Under the paper's law the wind moves every seed as it moves each one alone (the gusts drawn
    from the wind's own seed); the report's wind truth is each seed's too. Flown without the wind,
    the same seeds report other ranges: the batch did fly it."""
    m = replace(shortened("fig6-uniform-angle-two-orbits", 30.0), wind=Wind(3.0, -2.0, 0.8, 4.0, 7))
    same_as_serial(m, [0, 4])
    windy, calm = simulate_seeds(m, [4])[0].report, simulate_seeds(replace(m, wind=Wind(0.0, 0.0)), [4])[0].report
    assert windy["wind_truth_mps"]["east"]["mean"] != 0.0 and "wind_truth_mps" not in calm
    assert windy["range_error_m"] != calm["range_error_m"]


@pytest.mark.parametrize("field", ["law", "model"])
def test_what_the_batch_cannot_fly_is_refused_and_swept_seed_by_seed(field):
    """The standoff law (its airspeeds, the wind as estimated) and the manoeuvre filter are
    simulate's alone: refused here, so that sweep flies them seed by seed, not without them."""
    m = shortened("balanced-ring", 5.0)
    m = (replace(m, tracking=replace(m.tracking, law="standoff")) if field == "law"
         else replace(m, target=replace(m.target, model="acceleration")))
    with pytest.raises(NotBatchable, match="seed by seed"):
        simulate_seeds(m, [0, 1])
    swept = list(sweep(m, range(2), jobs=1))
    assert swept == [seed_problems(m, s) for s in range(2)]


def test_one_seed_is_a_batch_too():
    same_as_serial(shortened("balanced-ring", 20.0), [5])


def random_plans_and_snapshot(mission, seeds):
    """Plans made at random places (pursuit orders differ per seed) and a snapshot of them all."""
    rng = np.random.default_rng(0)
    plans, xs, ys, psis = [], [], [], []
    for s in seeds:
        x, y, psi = initial_poses(mission.with_seed(s), 0.0, 0.0)
        plans.append(make_plan(mission, x, y, 0.0, 0.0))
        xs.append(x), ys.append(y), psis.append(psi)
    vx, vy = rng.normal(0, 2, len(seeds)), rng.normal(0, 2, len(seeds))
    est = SeedEstimates(rng.normal(0, 3, (len(seeds), 1)), rng.normal(0, 3, (len(seeds), 1)),
                        vx[:, None], vy[:, None])
    return plans, Snapshot(np.stack(xs), np.stack(ys), np.stack(psis), est)


def one_seed(snap, s):
    e = snap.target
    target = TargetEstimate(float(e.x_m[s, 0]), float(e.y_m[s, 0]), float(e.vx_mps[s, 0]), float(e.vy_mps[s, 0]))
    return Snapshot(snap.x_m[s], snap.y_m[s], snap.heading_rad[s], target)


@pytest.mark.parametrize("name", ["fig8a-balanced-line", "fig6-uniform-angle-two-orbits", "balanced-cyclic",
                                  "balanced-all-to-all", "fig9-avoidance-on"])
def test_the_stacked_step_is_each_seeds_step(name):
    mission = paper(name)
    plans, snap = random_plans_and_snapshot(mission, range(12))
    on = np.arange(12) % 3 != 0  # some seeds not yet engaged: no formation terms
    rates = step(stack_plans(plans), snap, on)
    for s, plan in enumerate(plans):
        flown = plan if on[s] else replace(plan, families=(), all_to_all=())
        want = step(flown, one_seed(snap, s))
        for field in ("tracking_rps", "formation_rps", "avoidance_rps", "total_rps", "range_m", "bearing_rad"):
            assert np.array_equal(getattr(rates, field)[s], getattr(want, field)), (s, field)


def test_seeds_with_and_without_virtual_links_stack():
    """A seed whose plan projects nobody (NaN scales) beside one that does: each as alone."""
    plans, snap = random_plans_and_snapshot(paper("fig6-uniform-angle-two-orbits"), range(4))
    assert any(f.virtual_scale is not None for f in plans[0].families)
    plans[1] = replace(plans[1], families=tuple(replace(f, virtual_scale=None) for f in plans[1].families))
    rates = step(stack_plans(plans), snap)
    for s, plan in enumerate(plans):
        assert np.array_equal(rates.total_rps[s], step(plan, one_seed(snap, s)).total_rps), s


def test_missions_that_differ_in_more_than_starts_are_not_batched():
    m = shortened("fig8a-balanced-line", 5.0)
    with pytest.raises(NotBatchable):
        simulate_batch([(m.with_seed(0), 0), (replace(m.with_seed(1), window_s=3.0), 1)])


@pytest.mark.slow
def test_fig8a_whole_flight_batched_equals_serial():
    """The whole 120 s of Fig. 8(a), 3 seeds: the serial flights are the cost (6 were 60-120 s
    of one worker); the seed axis is as batched with 3 as with 6."""
    same_as_serial(paper("fig8a-balanced-line"), list(range(3)))
