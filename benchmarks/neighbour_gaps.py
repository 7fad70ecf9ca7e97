"""Neighbours through gaps: how far a stale neighbour is believed from the truth, and what
an outage does to the formation, dropped (predict_neighbours_s 0) or predicted (10 s).

1. From a simulated flight of the mission (no outage): every 5 s from 100 s to 220 s, each
   vehicle's state is taken as its last report and carried 2 s and 10 s by each predictor
   (its last position; along its arc; flown on by (5), as the controller does under the
   paper's law; on the standoff field, as it does under the standoff law); the table
   gives the distance from where it truly was then, mean and max.
2. Vehicle 2's radio out at 150 s for 2 s and 10 s (simulate's outages: it hears nobody,
   nobody hears it), each way: the largest distance of any vehicle from where it flew
   without the outage, and the largest gap error (deg off 360/n) minus the flight's own,
   over the outage and the 60 s after it.

Run: python benchmarks/neighbour_gaps.py [MISSION]   (default: fixed-wing/cyclic-three)
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from mavformation.mission import load_mission
from mavformation.model import advance
from mavformation.prediction import by_tracking_law, on_the_field
from mavformation.simulate import simulate
from mavformation.estimation import TargetEstimate

DEFAULT = Path(__file__).resolve().parent.parent / "missions" / "fixed-wing" / "cyclic-three.yaml"
OUTAGE_AT_S, AFTER_S = 150.0, 60.0


def tracks(res):
    h = res.history.arrays(res.plan)
    n = res.plan.n
    return h["t_s"], h["x_m"].reshape(-1, n), h["y_m"].reshape(-1, n), h["target_x_m"], h["target_y_m"]


def gap_error_deg(x, y, tx, ty) -> np.ndarray:
    """Per sample: the worst gap between neighbouring bearings, off 360/n."""
    b = np.sort(np.arctan2(x - tx[:, None], y - ty[:, None]) % (2 * np.pi), axis=1)
    gaps = np.diff(np.concatenate([b, b[:, :1] + 2 * np.pi], axis=1), axis=1)
    return np.degrees(np.abs(gaps - 2 * np.pi / x.shape[1]).max(axis=1))


def prediction_errors(mission, res) -> dict:
    t, x, y, tx, ty = tracks(res)
    dt = t[1] - t[0]
    tv = np.gradient(tx, dt), np.gradient(ty, dt)
    out: dict = {}
    for gap in (2.0, 10.0):
        errs: dict[str, list] = {"last position": [], "its arc": [], "flown on by (5)": [],
                                 "on the standoff field": []}
        for k0 in range(int(100 / dt), int(220 / dt), int(5 / dt)):
            kg = k0 + int(round(gap / dt))
            vx, vy = (x[k0 + 1] - x[k0 - 1]) / (2 * dt), (y[k0 + 1] - y[k0 - 1]) / (2 * dt)
            psi, speed = np.arctan2(vx, vy), np.hypot(vx, vy)
            before = np.arctan2(x[k0] - x[k0 - 1], y[k0] - y[k0 - 1])
            rate = (np.arctan2(x[k0 + 1] - x[k0], y[k0 + 1] - y[k0]) - before + np.pi) % (2 * np.pi) - np.pi
            truth = x[kg], y[kg]
            ax, ay, _ = advance(x[k0], y[k0], psi, speed, rate / dt, gap)
            est = TargetEstimate(tx[kg], ty[kg], tv[0][kg], tv[1][kg])
            lx, ly, _ = by_tracking_law(x[k0], y[k0], psi, speed, np.full(len(psi), gap), est,
                                        res.plan.orbit_m, res.plan.k1, res.plan.k2, res.plan.max_yaw_rate_rps)
            fx, fy, _ = on_the_field(x[k0], y[k0], np.full(len(psi), gap), est, res.plan.orbit_m,
                                     res.plan.airspeed_mps / res.plan.orbit_m, res.plan.k1)
            for name, (px, py) in (("last position", (x[k0], y[k0])), ("its arc", (ax, ay)),
                                   ("flown on by (5)", (lx, ly)), ("on the standoff field", (fx, fy))):
                errs[name] += list(np.hypot(px - truth[0], py - truth[1]))
        out[gap] = {k: (float(np.mean(v)), float(np.max(v))) for k, v in errs.items()}
    return out


def outage_effects(mission, base) -> list[tuple]:
    t, x0, y0, tx0, ty0 = tracks(base)
    own = gap_error_deg(x0, y0, tx0, ty0)
    rows = []
    for duration in (2.0, 10.0):
        for predict in (0.0, 10.0):
            res = simulate(replace(mission, predict_neighbours_s=predict),
                           outages=[(mission.vehicle_ids[1], OUTAGE_AT_S, OUTAGE_AT_S + duration)])
            _, x, y, tx, ty = tracks(res)
            sel = (t >= OUTAGE_AT_S) & (t <= OUTAGE_AT_S + duration + AFTER_S)
            moved = float(np.hypot(x - x0, y - y0)[sel].max())
            extra = float((gap_error_deg(x, y, tx, ty) - own)[sel].max())
            rows.append((duration, predict, moved, extra))
    return rows


def main(argv: list[str]) -> int:
    mission = load_mission(argv[0] if argv else DEFAULT)
    base = simulate(mission)
    print(f"{mission.name}: a stale neighbour's believed position vs the truth (m, mean / max)\n")
    print("| predictor | 2 s | 10 s |\n|---|---:|---:|")
    errs = prediction_errors(mission, base)
    for name in errs[2.0]:
        print(f"| {name} | {errs[2.0][name][0]:.2f} / {errs[2.0][name][1]:.2f} | "
              f"{errs[10.0][name][0]:.2f} / {errs[10.0][name][1]:.2f} |")
    print(f"\nvehicle {mission.vehicle_ids[1]} silent at {OUTAGE_AT_S:g} s: against the flight without the outage\n")
    print("| outage | neighbour | largest move m | largest extra gap error deg |\n|---:|---|---:|---:|")
    for duration, predict, moved, extra in outage_effects(mission, base):
        how = "predicted 10 s" if predict else "dropped after 1.5 s"
        print(f"| {duration:g} s | {how} | {moved:.2f} | {extra:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
