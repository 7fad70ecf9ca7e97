"""What a run measured, and what fails its verdict: pure functions of arrays and of the
recorder's window, no state of a run.

The closest pair of vehicles (dense, or from a k-d tree on large teams), a target's track
interpolated at the window's ticks, circular statistics, the final window itself
(:class:`_Window`, with :class:`_Track` and :class:`_Block`), the report's rows built from it
(links, balanced layers, ranges against the target's reports, the final positions), and
:func:`formation_problems`, the verdict read from a report. Imports the mission's types, the
plan and the laws' geometry.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Final, Literal, SupportsFloat

import numpy as np

from ..laws.geometry import TWO_PI, wrap_pi
from ..mission import Mission, Tolerances
from ..plan import Plan

# which series a report's range verdict judges (its "range_verdict")
VERDICT_ESTIMATE: Final = "estimate"
VERDICT_REPORTS: Final = "reports (tolerance + 2 noise_m)"
VERDICT_TRUTH: Final = "truth"
RangeVerdict = Literal["estimate", "reports (tolerance + 2 noise_m)", "truth"]


def min_separation_m(x_m: np.ndarray, y_m: np.ndarray) -> float:
    """Closest distance between any two vehicles now."""
    return float(_min_separation_rows(np.asarray(x_m)[None, :], np.asarray(y_m)[None, :])[0])


_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    if n not in _PAIRS:
        _PAIRS[n] = np.triu_indices(n, 1)
    return _PAIRS[n]


# above this many vehicles a tick's closest pair comes from a sweep over the vehicles sorted
# along the wider axis (:func:`_swept_rows`), every row of a block at once; below it all pairs
# are cheaper. At 250 vehicles all 31,125 pairs took 2.3 ms a tick, scipy's k-d tree 0.15 ms (most
# of it the call), the sweep about 0.01 ms a tick over a block of 16 (benchmarks/bench_separation.py)
SEPARATION_TREE_FROM = 64
# a sweep that has compared each vehicle with this many of its sorted successors and still may
# not be done (vehicles bunched across the sorted axis) hands its rows to the k-d tree
SWEEP_MAX_OFFSET = 32


def _min_separation_rows(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Closest distance between any two vehicles, for each row (tick) of (ticks, n) arrays."""
    ticks, n = x_m.shape
    if n < 2:
        return np.full(ticks, np.inf)
    if n <= SEPARATION_TREE_FROM:
        i, j = _pairs(n)
        return np.sqrt(((x_m[:, i] - x_m[:, j]) ** 2 + (y_m[:, i] - y_m[:, j]) ** 2).min(axis=1))
    return _swept_rows(x_m, y_m)


def _swept_rows(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Each row's closest pair by a sweep: O(n log n) to sort plus n per offset compared.

    Each row is sorted along its wider axis (u, the other v). The pairs k apart in that order are
    compared for k = 1, 2, ...; a row is done once every pair k apart is at least its best
    distance apart in u alone, since pairs further apart in the order are further apart in u. The
    distance is the dense formula's (sqrt(du^2 + dv^2), and + commutes exactly), so it is the
    same to the bit. Rows not done within SWEEP_MAX_OFFSET go to the k-d tree, whose pair is
    measured by the same formula (:func:`_nearest_pair2`): whichever order the sort left ties in,
    every row's value is the closest pair's."""
    ticks, n = x_m.shape
    wide_y = np.ptp(y_m, axis=1) > np.ptp(x_m, axis=1)
    u = np.where(wide_y[:, None], y_m, x_m)
    v = np.where(wide_y[:, None], x_m, y_m)
    order = np.argsort(u, axis=1)
    u, v = np.take_along_axis(u, order, axis=1), np.take_along_axis(v, order, axis=1)
    best2 = np.full(ticks, np.inf)
    rows = np.arange(ticks)
    for k in range(1, n):
        du, dv = u[rows, k:] - u[rows, :-k], v[rows, k:] - v[rows, :-k]
        best2[rows] = np.minimum(best2[rows], (du * du + dv * dv).min(axis=1))
        rows = rows[~(du * du >= best2[rows, None]).all(axis=1)]
        if not len(rows):
            break
        if k == SWEEP_MAX_OFFSET:
            best2[rows] = [_nearest_pair2(x_m[r], y_m[r]) for r in rows]
            break
    return np.sqrt(best2)


def warm_up(vehicles: int) -> None:
    """Import what a recorder of this many vehicles may need, before the flight: scipy's
    import takes 1-2 s, a stall no tick should meet."""
    if vehicles > SEPARATION_TREE_FROM:
        import scipy.spatial  # noqa: F401


def _nearest_pair2(x_m: np.ndarray, y_m: np.ndarray) -> float:
    """The closest pair's squared distance: each vehicle's nearest by a k-d tree (O(n log n) where
    all pairs are O(n^2)), measured dx^2 + dy^2 as the sweep and the dense search measure it, not by
    the tree's own rounding (a vehicle with a twin at its place may be its own neighbour: 0, right)."""
    from scipy.spatial import cKDTree
    xy = np.column_stack((x_m, y_m))
    _, nearest = cKDTree(xy).query(xy, k=2)
    dx, dy = x_m - x_m[nearest[:, 1]], y_m - y_m[nearest[:, 1]]
    return float((dx * dx + dy * dy).min())


@dataclass
class _Track:
    """What one target reported (or, offline, its true track), on the recorder's clock."""
    period_s: float
    t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)


class _Window:
    """The ticks a report's statistics are taken over, block by block: from a fixed start (the
    final window), or the newest ``span_s`` (rolling: a phase, whose end is not known ahead).

    The links' columns (angle, dist, rel*) start again when the plan's links change.
    """
    LINK_COLUMNS = ("angle", "dist")

    def __init__(self, start_s: float | None, span_s: float):
        self.start_s, self.span_s = start_s, span_s
        self.blocks: list[dict[str, np.ndarray]] = []

    def takes(self, t_s: np.ndarray) -> np.ndarray:
        """Which of a block's ticks belong to the window."""
        if self.start_s is None:
            return np.ones(len(t_s), dtype=bool)
        return t_s >= self.start_s - 1e-9

    def add(self, block: dict[str, np.ndarray]) -> None:
        self.blocks.append(block)
        if self.start_s is None:  # rolling: blocks wholly older than the span are dropped
            newest = float(block["t"][-1])
            while len(self.blocks) > 1 and float(self.blocks[0]["t"][-1]) < newest - self.span_s - 1e-9:
                self.blocks.pop(0)

    def links_changed(self) -> None:
        for b in self.blocks:
            for key in [k for k in b if k in self.LINK_COLUMNS or k.startswith("rel")]:
                del b[key]

    def since(self, from_s: float) -> "_Window":
        """A rolling window of this one's ticks at or after ``from_s``."""
        out = _Window(None, self.span_s)
        for b in self.blocks:
            keep = b["t"] >= from_s - 1e-9
            if keep.any():
                out.blocks.append({k: v[keep] for k, v in b.items()})
        return out

    def cut(self, from_s: float) -> None:
        """Only the ticks at or after ``from_s`` from now on."""
        self.blocks = self.since(from_s).blocks

    def column(self, key: str, default: Any = None) -> Any:
        """One series over the window, ticks first (``default`` if no block holds it)."""
        parts = [b[key] for b in self.blocks if key in b]
        return np.concatenate(parts) if parts else default


@dataclass(frozen=True)
class _Block:
    """A block of buffered ticks measured: (ticks,) or (ticks, vehicles) or (ticks, links) arrays."""
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    rng: np.ndarray          # range to the target
    range_err: np.ndarray    # |range - orbit|, NaN for a lost vehicle
    bearing: np.ndarray      # from the target
    angle: np.ndarray        # each link's separation angle at the target
    dist: np.ndarray         # each link's distance
    sep: np.ndarray          # closest pair of active vehicles


def interpolate_track(t_s: np.ndarray, track_t_s: np.ndarray, track_x_m: np.ndarray,
                      track_y_m: np.ndarray, hold_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_m, y_m, covered) of a time-stamped track, linear in time at ``t_s``.

    Covered: from the track's first point to ``hold_s`` after its last, where it is
    extrapolated along its last two points; x and y are NaN elsewhere. Points are
    taken in time order; of two at the same time, the later received counts.
    """
    t_s = np.asarray(t_s, dtype=float)
    nan = np.full(t_s.shape, np.nan)
    if len(track_t_s) == 0:
        return nan, nan.copy(), np.zeros(t_s.shape, dtype=bool)
    order = np.argsort(track_t_s, kind="stable")
    tt, xx, yy = (np.asarray(a, dtype=float)[order] for a in (track_t_s, track_x_m, track_y_m))
    last = np.append(tt[1:] != tt[:-1], True)
    tt, xx, yy = tt[last], xx[last], yy[last]
    x, y = np.interp(t_s, tt, xx), np.interp(t_s, tt, yy)
    after = t_s > tt[-1]
    if len(tt) > 1 and after.any():
        ahead = (t_s[after] - tt[-1]) / (tt[-1] - tt[-2])
        x[after] = xx[-1] + (xx[-1] - xx[-2]) * ahead
        y[after] = yy[-1] + (yy[-1] - yy[-2]) * ahead
    covered = (t_s >= tt[0]) & (t_s <= tt[-1] + hold_s + 1e-9)
    return np.where(covered, x, np.nan), np.where(covered, y, np.nan), covered


def circular_stats_deg(angle_rad: np.ndarray) -> dict:
    """Mean, min, max of angles near each other, each reported in [0, 360).

    Taken around the circular mean, so a set-point of 0 deg (a radial line) does
    not average 359 and 1 into 180.
    """
    return _circular_columns_deg(angle_rad[:, None])[0]


def _circular_columns_deg(angle_rad: np.ndarray) -> list[dict]:
    """:func:`circular_stats_deg` of each column of (samples, k) at once, the same to the bit: each
    column made a contiguous row, so that its sums are added in the order of a single series."""
    rows = np.ascontiguousarray(angle_rad.T)
    centre = np.angle(np.mean(np.exp(1j * rows), axis=1))
    rel = wrap_pi(rows - centre[:, None])
    as_deg = lambda a: _rounded(np.degrees(a) % 360.0)
    return [{"mean": mean, "min": lo, "max": hi} for mean, lo, hi in zip(
        as_deg(centre + rel.mean(axis=1)), as_deg(centre + rel.min(axis=1, initial=np.inf)),
        as_deg(centre + rel.max(axis=1, initial=-np.inf)))]


def _stats_columns(values: np.ndarray) -> list[dict]:
    """The mean, min and max of each column of (samples, k), each as one series' own to the bit
    (as :func:`_circular_columns_deg`)."""
    rows = np.ascontiguousarray(values.T)
    return [{"mean": mean, "min": lo, "max": hi} for mean, lo, hi in zip(
        _rounded(rows.mean(axis=1)), _rounded(rows.min(axis=1, initial=np.inf)),
        _rounded(rows.max(axis=1, initial=-np.inf)))]


def _nan_stat(f: Callable[[np.ndarray], Any], values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return _round(f(finite)) if len(finite) else None


def nan_stats_columns(values: np.ndarray) -> list[dict[str, float | None]]:
    """{"max", "mean"} of each column's finite values, None where it has none: :func:`_nan_stat`'s
    of each column, the same to the bit; the columns that are all finite at once."""
    rows = np.ascontiguousarray(values.T)
    whole = np.isfinite(rows).all(axis=1)
    maxes, means = _rounded(rows.max(axis=1, initial=-np.inf)), _rounded(rows.mean(axis=1))
    return [{"max": maxes[k], "mean": means[k]} if whole[k] else
            {"max": _nan_stat(np.nanmax, rows[k]), "mean": _nan_stat(np.nanmean, rows[k])}
            for k in range(len(rows))]


_ROUND_EXACT_BELOW = 2.0 ** 51   # |v 10^d| under this: its halves are doubles, its floor exact
_ROUND_EXACT_DIGITS = 22         # 10^d is a double up to here (5^22 < 2^53)


def _rounded(values: np.ndarray, digits: int = 4) -> list[float | None]:
    """:func:`_round` of each value, the same to the bit, over the array at once (a 250-agent
    report rounds 5,000 values: 2.8 ms one by one, 0.1 ms here).

    Python's ``round(v, d)`` is the double nearest k / 10^d, k the integer nearest the exact
    v 10^d (ties to even). The product y = v 10^d is that exact value rounded to a double, and
    rounding is monotone and keeps a half (a double here): y is on the same side of every half
    as the exact value, or on the half itself. So where y is not a half its nearest integer is
    k, and k / 10^d, one IEEE division of two exact doubles, is round's result. The rest (a half,
    huge or not finite) go through :func:`_round` itself."""
    v = np.asarray(values, dtype=float)
    if not 0 <= digits <= _ROUND_EXACT_DIGITS:  # 10^d is not a double then: one by one
        return [_round(x, digits) for x in v.tolist()]
    scale = 10.0 ** digits
    with np.errstate(over="ignore", invalid="ignore"):  # inf and nan: not safe, rounded one by one
        y = v * scale
        safe = (y - np.floor(y) != 0.5) & (np.abs(y) < _ROUND_EXACT_BELOW)
        out: list[float | None] = (np.rint(y) / scale).tolist()
    for k in np.flatnonzero(~safe).tolist():
        out[k] = _round(float(v[k]), digits)
    return out


def _round(value: SupportsFloat | None, digits: int = 4) -> float | None:
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None  # a float's: math's, not numpy's scalar call


def formation_problems(report: dict, mission: Mission) -> list[str]:
    """What keeps a report's final window from the mission's intended geometry.

    Empty when, over the final window, every range error, every link's angle or
    distance and every balanced layer's gaps are within the mission's tolerances at
    every tick: each is judged by its worst live value (a link's ``worst_off_deg`` or
    ``worst_off_m``, a layer's ``live_gap_error_deg``), not by the window's mean, so a
    formation that swings about its set-points by more than the tolerance fails even
    when the swing averages out. A moving target makes the geometry ripple with the
    orbit period (CONVENTIONS.md trap 5): a mission's tolerances say how much it
    holds. Ranges are judged on the series ``range_verdict`` names (see
    :func:`judged_ranges`). One line per problem, with the worst value and the tolerance.
    """
    loitered = [f"target {name} lost at {t:g} s: its group circled its last estimate"
                for name, t in (report.get("targets_loitered") or {}).items()]
    if loitered:
        return loitered + formation_problems({**report, "targets_loitered": None}, mission)
    if report.get("phases"):  # every phase on its own window (the top level repeats the last)
        return [f"phase {ph['name']}: {p}" for ph in report["phases"]
                for p in formation_problems({**ph, "phases": None}, mission)]
    problems = []
    errors, allowed_m, against = judged_ranges(report, mission)
    for vid, err in errors.items():
        if err["max"] is not None and err["max"] > allowed_m:
            problems.append(f"vehicle {vid}: range error up to {err['max']:.2f} m > {allowed_m:g} m{against}")
    problems += [p for link in report["links"] if (p := _link_problem(link, mission.tolerances))]
    tol_deg = mission.tolerances.angle_deg
    for layer in report["balanced_layers"]:
        worst = layer["live_gap_error_deg"]
        if worst is None or worst > tol_deg:
            live, n = layer["live_gaps_deg"], len(layer["members"])
            problems.append(f"layer {layer['name']}: worst live gap {_or_none(worst, 1)} deg off 360/{n} "
                            f"> {tol_deg:g} deg (live gaps {_or_none(live['min'], 1)}-{_or_none(live['max'], 1)} "
                            f"deg; mean gaps off by {_or_none(layer['gap_error_deg'], 1)} deg)")
    return problems


def _link_problem(link: dict, tol: Tolerances) -> str | None:
    """A link's problem line if its worst live angle (distance) is off its set-point by more than
    the tolerance, else None."""
    name = f"link {link['from']}->{link['to']} ({link['layer']})"
    if link["check"] == "angle":
        worst = link["worst_off_deg"]
        if worst is None or worst > tol.angle_deg:
            return (f"{name}: worst live angle {_or_none(worst, 1)} deg off {link['intended_angle_deg']:.1f} deg "
                    f"> {tol.angle_deg:g} deg (mean {_or_none(link['angle_deg']['mean'], 1)} deg)")
    elif link["check"] == "distance":
        worst = link["worst_off_m"]
        if worst is None or worst > tol.distance_m:
            return (f"{name}: worst live distance {_or_none(worst, 2)} m off {link['intended_distance_m']:.2f} m "
                    f"> {tol.distance_m:g} m (mean {_or_none(link['distance_m']['mean'], 2)} m)")
    return None


def _or_none(value: float | None, digits: int) -> str:
    """A judged value as the verdict prints it: none over the window says so."""
    return "none" if value is None else f"{value:.{digits}f}"


def judged_ranges(report: dict, mission: Mission) -> tuple[dict, float, str]:
    """(range errors, allowed error in m, a note naming the series) that a report's verdict uses.

    Against the target's reports: the tolerance plus 2 x the reports' noise_m, as a
    report's own noise moves the range measured from it. Against the truth: the
    tolerance. Against the estimate (no reports series): the tolerance.
    """
    verdict = report.get("range_verdict", VERDICT_ESTIMATE)
    series = report.get("range_error_vs_reports_m")
    tol_m = mission.tolerances.range_m
    if verdict == VERDICT_REPORTS and series:  # several targets: the noisiest one's allowance
        noise_m = max(t.measurement.noise_m for t in mission.all_targets)
        return series, tol_m + 2.0 * noise_m, " (vs the target's reports)"
    if verdict == VERDICT_TRUTH and series:
        return series, tol_m, " (vs the true target)"
    return report["range_error_m"], tol_m, ""


def ranges_vs_reports(plan: Plan, tracks: list[_Track], loitering: dict[int, float], reports_truth: bool,
                      w: _Window) -> tuple[dict | None, dict | None, RangeVerdict]:
    """Over the final window: each range error |rho - rho_d| with rho measured from the target's
    reports (interpolated at the sample's time), the estimate's distance from them, and the
    series the verdict uses (the reports if they cover any sample, else the estimate)."""
    t = w.column("t")
    if t is None:
        return None, None, VERDICT_ESTIMATE
    ids, est_parts = plan.ids, []
    per_vehicle: dict[int, dict[str, float | None]] = {}
    wx, wy, orbit, wtx, wty = (w.column(key) for key in ("x", "y", "orbit", "tx", "ty"))  # once, not per target
    for k, tr in enumerate(tracks):
        cols = np.nonzero(plan.target_of == k)[0]
        if not len(cols) or not tr.t or k in loitering:
            continue
        rx, ry, covered = interpolate_track(t, np.array(tr.t), np.array(tr.x), np.array(tr.y), tr.period_s)
        if not covered.any():
            continue
        rx, ry = rx[covered], ry[covered]
        x, y = wx[covered][:, cols], wy[covered][:, cols]
        err = np.abs(np.hypot(x - rx[:, None], y - ry[:, None]) - orbit[covered][:, cols])
        # the estimate of target k, as its first vehicle flew by it
        est_parts.append(np.hypot(wtx[covered][:, cols[0]] - rx, wty[covered][:, cols[0]] - ry))
        per_vehicle.update(zip(cols.tolist(), nan_stats_columns(err)))
    if not est_parts:
        return None, None, VERDICT_ESTIMATE
    est = np.concatenate(est_parts)
    ranges = {str(vid): per_vehicle.get(k, {"max": None, "mean": None}) for k, vid in enumerate(ids)}
    return ranges, {"max": _round(est.max()), "mean": _round(est.mean())}, (
        VERDICT_TRUTH if reports_truth else VERDICT_REPORTS)


def link_rows(plan: Plan, w: _Window) -> list[dict]:
    """Each link's angle and distance over the window, beside its set-points, and the worst
    live value of each: the largest |wrap(angle - intended)| and |distance - intended| of a tick."""
    win_angle = w.column("angle", np.zeros((1, len(plan.links))))
    win_dist = w.column("dist", np.zeros((1, len(plan.links))))
    nan_if_none = lambda v: np.nan if v is None else float(v)
    intended_angle_deg = np.array([nan_if_none(link.intended_angle_deg) for link in plan.links], dtype=float)
    intended_dist = np.array([nan_if_none(link.intended_distance_m) for link in plan.links], dtype=float)
    off_deg = np.degrees(np.abs(wrap_pi(win_angle - np.radians(intended_angle_deg))).max(axis=0, initial=0.0))
    off_m = np.abs(win_dist - intended_dist).max(axis=0, initial=0.0)
    # None where a link intends nothing (NaN here), as _round(None) gives
    columns = zip(plan.links, _circular_columns_deg(win_angle), _stats_columns(win_dist), _rounded(off_deg),
                  _rounded(off_m), _rounded(intended_angle_deg), _rounded(intended_dist))
    return [{"from": link.seeker_id, "to": link.sought_id, "layer": link.layer, "law": link.law,
             "angle_deg": angle, "distance_m": dist,
             "intended_angle_deg": angle_set, "intended_distance_m": dist_set,
             "worst_off_deg": worst_deg, "worst_off_m": worst_m,
             "check": link.check}
            for link, angle, dist, worst_deg, worst_m, angle_set, dist_set in columns]


def layer_rows(plan: Plan, w: _Window) -> list[dict]:
    """Each balanced layer's mean shape over the window (members in bearing order, gaps), and
    its live gaps: each tick's members sorted by bearing, the gaps between them, their extremes
    and their worst error off 360/n over the window's ticks."""
    layers = []
    for k, chk in enumerate(plan.balanced):
        n = len(chk.members)
        rel = w.column(f"rel{k}", np.zeros((1, n)))  # bearings from the first member's, [0, 2 pi)
        mean_rel = np.angle(np.mean(np.exp(1j * rel), axis=0)) % TWO_PI  # the mean shape
        order = np.argsort(mean_rel)
        gaps = np.diff(np.append(mean_rel[order], TWO_PI))
        live = np.sort(rel, axis=1)  # per tick: the first member at 0, the others around from it
        live_gaps = np.diff(np.concatenate((live, np.full((len(live), 1), TWO_PI)), axis=1), axis=1)
        layers.append({"name": chk.layer, "members": [plan.ids[m] for m in chk.members[order]],
                       "gaps_deg": [_round(np.degrees(g)) for g in gaps],
                       "gap_error_deg": _round(np.degrees(np.abs(gaps - TWO_PI / n).max())),
                       "live_gap_error_deg": _round(np.degrees(np.abs(live_gaps - TWO_PI / n).max())),
                       "live_gaps_deg": {"min": _round(np.degrees(live_gaps.min())),
                                         "max": _round(np.degrees(live_gaps.max()))}})
    return layers


def final_block(ids: tuple[int, ...], final: tuple) -> dict:
    """Where the target and every vehicle were at the last tick."""
    _, x, y, psi, tx, ty, rng, bearing = final
    columns = zip(ids, _rounded(x), _rounded(y), _rounded(np.degrees(psi) % 360.0), _rounded(rng),
                  _rounded(np.degrees(bearing) % 360.0))
    return {
        "target": {"x_m": _round(tx), "y_m": _round(ty)},
        "vehicles": [{"id": vid, "x_m": xk, "y_m": yk, "heading_deg": hk, "range_m": rk, "bearing_deg": bk}
                     for vid, xk, yk, hk, rk, bk in columns],
    }
