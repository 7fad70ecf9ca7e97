"""Formations reach their geometry: final angles, distances and ranges against
numbers computed here independently (CONVENTIONS.md reference outcomes)."""
import math
from dataclasses import replace

import numpy as np
import pytest

from mission_files import paper, perfect_sensing
from mavformation.report import formation_problems
from mavformation.simulate import simulate

PHI_S = 2 * math.degrees(math.asin(10 / 30))  # eq. (9): 38.94 deg


def chord(phi_deg, r1, r2):
    return math.sqrt(r1 ** 2 + r2 ** 2 - 2 * r1 * r2 * math.cos(math.radians(phi_deg)))


def angle_for(d, r1, r2):
    return math.degrees(math.acos((r1 ** 2 + r2 ** 2 - d ** 2) / (2 * r1 * r2)))


def links(rep):
    return {(l["from"], l["to"]): l for l in rep["links"]}


def final(rep):
    return {v["id"]: v for v in rep["final"]["vehicles"]}


def angdiff(a, b):
    return abs((a - b + 180) % 360 - 180)


def test_fig6_still_target_settles_at_phi_s_on_every_link():
    rep = simulate(perfect_sensing(paper("fig6-uniform-angle-two-orbits").with_still_target())).report
    L = links(rep)
    for pair in ((1, 2), (2, 3), (3, 4)):
        assert L[pair]["angle_deg"]["mean"] == pytest.approx(PHI_S, abs=0.1)
    assert L[(1, 2)]["distance_m"]["mean"] == pytest.approx(chord(PHI_S, 15, 15), abs=0.05)  # 10.0
    assert L[(2, 3)]["distance_m"]["mean"] == pytest.approx(chord(PHI_S, 15, 18), abs=0.05)  # 11.36
    assert L[(3, 4)]["distance_m"]["mean"] == pytest.approx(chord(PHI_S, 18, 18), abs=0.05)  # 12.0
    for err in rep["range_error_m"].values():
        assert err["max"] < 0.01


def test_fig7_still_target_settles_at_d_s_on_every_link():
    rep = simulate(perfect_sensing(paper("fig7-uniform-distance-two-orbits").with_still_target())).report
    L = links(rep)
    for pair in ((1, 2), (2, 3), (3, 4)):
        assert L[pair]["distance_m"]["mean"] == pytest.approx(10.0, abs=0.05)
    assert L[(1, 2)]["angle_deg"]["mean"] == pytest.approx(angle_for(10, 15, 15), abs=0.2)  # 38.9
    assert L[(2, 3)]["angle_deg"]["mean"] == pytest.approx(angle_for(10, 15, 18), abs=0.2)  # 33.7
    assert L[(3, 4)]["angle_deg"]["mean"] == pytest.approx(angle_for(10, 18, 18), abs=0.2)  # 32.3


@pytest.mark.parametrize("name", ["fig6-uniform-angle-two-orbits", "fig7-uniform-distance-two-orbits"])
def test_fig6_fig7_moving_target_stay_inside_measured_bounds(name):
    """Proposition 1: ultimately bounded. Measured: range error <= 0.75 m, angles within 5 deg."""
    m = paper(name)
    rep = simulate(m).report
    assert max(e["max"] for e in rep["range_error_m"].values()) < 1.0
    for l in rep["links"]:
        if name.startswith("fig6"):
            assert angdiff(l["angle_deg"]["mean"], PHI_S) < 3.0
            assert l["angle_deg"]["max"] - l["angle_deg"]["min"] < 12.0
        else:
            assert l["distance_m"]["mean"] == pytest.approx(10.0, abs=1.0)
    assert rep["settle_time_s"] is not None


@pytest.mark.parametrize("law", ["balanced-all-to-all", "balanced-ring", "balanced-cyclic"])
def test_balanced_still_target_72_deg(law):
    rep = simulate(perfect_sensing(paper(law).with_still_target())).report
    b = sorted(v["bearing_deg"] for v in rep["final"]["vehicles"])
    gaps = np.diff(b + [b[0] + 360])
    assert np.allclose(gaps, 72.0, atol=0.5), gaps
    assert max(e["max"] for e in rep["range_error_m"].values()) < 0.05


def test_cyclic_pursuit_winding_trap_and_its_fix():
    """Started in an order that winds twice, pinned pursuit settles at 144 deg; angular order at 72."""
    base = perfect_sensing(paper("balanced-cyclic").with_still_target())
    # ids 1..5 listed front to back, each 144 deg behind the one before: winding twice
    bearings = [0, 216, 72, 288, 144]
    from mavformation.mission import Pose
    vehicles = tuple(replace(v, start=Pose(25 * math.sin(math.radians(b)), 25 * math.cos(math.radians(b)),
                                           (b + 90) % 360)) for v, b in zip(base.vehicles, bearings))
    m = replace(base, vehicles=vehicles, spawn=None)
    for order, gap in (("listed", 144.0), ("angular", 72.0)):
        mm = replace(m, layers=(replace(m.layers[0], order=order),))
        rep = simulate(mm).report
        for l in rep["links"]:
            assert l["angle_deg"]["mean"] == pytest.approx(gap, abs=1.0), (order, l)


def fig8_geometry(rep):
    """Balanced leaders: 120 deg apart in the mean over the window (the moving target makes them ripple)."""
    (layer,) = [l for l in rep["balanced_layers"] if l["name"] == "leaders"]
    assert sorted(layer["members"]) == [1, 4, 7]
    assert np.allclose(layer["gaps_deg"], 120, atol=6), layer
    return final(rep)


def test_fig8a_balanced_line_radial_lines_on_the_leaders_side():
    rep = simulate(paper("fig8a-balanced-line")).report
    f = fig8_geometry(rep)
    for lead, members in ((1, (2, 3)), (4, (5, 6)), (7, (8, 9))):
        for m in members:  # on the leader's radial line, on the leader's side (not 180 deg off)
            assert angdiff(f[m]["bearing_deg"], f[lead]["bearing_deg"]) < 8, (lead, m)
    assert not formation_problems(rep, paper("fig8a-balanced-line"))


def test_fig8a_with_the_papers_law_settles_on_the_mirror_trap4():
    m = paper("fig8a-balanced-line")
    m = replace(m, layers=tuple(replace(l, variant="paper") for l in m.layers))
    L = links(simulate(m).report)
    for pair in ((2, 1), (5, 4), (8, 7)):  # on the far side of the target from the leader
        assert angdiff(L[pair]["angle_deg"]["mean"], 180.0) < 10, pair


def test_fig8b_uniform_line():
    m = paper("fig8b-uniform-line")
    rep = simulate(m).report
    f = final(rep)
    for lead, members in ((1, (2, 3)), (4, (5, 6)), (7, (8, 9))):
        for k in members:
            assert angdiff(f[k]["bearing_deg"], f[lead]["bearing_deg"]) < 8
    # leaders 60 deg apart along the chain
    for l in rep["links"]:
        if l["layer"] == "leaders":
            assert angdiff(l["angle_deg"]["mean"], 60.0) < 6
    assert not formation_problems(rep, m)


@pytest.mark.parametrize("name", ["fig8c-balanced-triangle", "fig8d-uniform-triangle"])
def test_fig8_triangles(name):
    m = paper(name)
    rep = simulate(m).report
    if name.startswith("fig8c"):
        fig8_geometry(rep)
    L = links(rep)
    for pair in ((2, 1), (3, 2), (5, 4), (6, 5), (8, 7), (9, 8)):
        assert L[pair]["distance_m"]["mean"] == pytest.approx(10.0, abs=1.5)
        # each follower behind its predecessor by the triangle's angle (15 and 19 m orbits)
        assert angdiff(L[pair]["angle_deg"]["mean"], angle_for(10, 15, 19)) < 6
    assert not formation_problems(rep, m)


@pytest.mark.slow
@pytest.mark.xdist_group("compiled")  # on the worker that compiles the engine once (tests/test_compiled.py)
def test_fig9_avoidance_keeps_vehicles_apart():
    """Without u_a the closest approach falls far below d_min = 7 m; with it, it stays
    near d_min (measured over noise seeds 0-7: 6.1-7.8 m); the paper's (18) alone does
    less well than the along-track variant the mission ships with. Flown by the compiled
    engine, which flies as the numpy one (tests/test_compiled.py)."""
    on_m, off_m = paper("fig9-avoidance-on"), paper("fig9-avoidance-off")
    paper_m = replace(on_m, avoidance=replace(on_m.avoidance, variant="paper"))
    offs, ons, printed, off_shape = [], [], [], 0
    for seed in range(8):
        offs.append(simulate(off_m, seed=seed, engine="compiled").report["min_separation_m"])
        on = simulate(on_m, seed=seed, engine="compiled").report
        ons.append(on["min_separation_m"])
        printed.append(simulate(paper_m, seed=seed, engine="compiled").report["min_separation_m"])
        off_shape += bool(formation_problems(on, on_m))
    # judged live (worst tick): measured 1.3-3.4 m off 10 m over these seeds, inside the mission's 4 m
    # (the window's means were within 1.55 m: seed 6 failed the old 1.5 m on its mean)
    assert off_shape == 0
    assert max(offs) < 7.0 and min(offs) < 2.0
    assert sum(d >= 7.0 for d in ons) >= 5, ons  # not every seed: see README
    assert min(ons) > 6.0, ons
    assert np.mean(ons) > np.mean(printed) + 0.5, (ons, printed)


def test_simulation_is_deterministic_for_a_seed():
    m = paper("balanced-cyclic")
    a, b, c = simulate(m, seed=4).report, simulate(m, seed=4).report, simulate(m, seed=5).report
    assert a == b
    assert a["final"] != c["final"]


def test_laws_see_the_estimate_not_the_truth():
    """A biased sensor moves the formation's centre: the controller only has reports."""
    m = perfect_sensing(paper("balanced-cyclic").with_still_target())
    rep = simulate(m).report
    assert max(e["max"] for e in rep["range_error_m"].values()) < 0.05
    noisy = replace(m, target=replace(m.target, measurement=replace(m.target.measurement, noise_m=3.0)))
    rep = simulate(noisy).report
    assert rep["target_estimate_error"]["position_m"]["mean"] > 0.3
    assert max(e["max"] for e in rep["range_error_m"].values()) > 0.5
