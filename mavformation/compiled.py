"""``simulate --engine compiled``: the offline loop compiled by numba, for 1000x real time.

The numpy engine pays about a microsecond per numpy call on arrays of ten agents, tens of
calls a step: 60-220 us a step on the paper missions. Here the whole loop between two
events of the formation's life runs as machine code, and the laws are the very functions
of ``mavformation.laws`` and ``model.advance``, compiled from their own source
(:func:`jitted`), not rewritten. What is compiled anew is only the orchestration that
step.py does for a single run (which law on which links) and the loop itself, which runs on
a thread of its own without the GIL while the recorder judges the ticks flown before.

The life stays in Python, written once (lifecycle.py): the loop returns at the tick where
every vehicle is on its orbit, ``FormationLife.try_engage`` reads the pursuit order there,
and the loop goes on with the engaged plan. The target filter does not depend on the
vehicles, so its estimates are made before the loop by the one filter (estimation.py).
The recorder takes the ticks in blocks (``Recorder.observe_ticks``).

Deterministic per seed, bit for bit, like the numpy engine; not bit-equal to it: numpy's
vectorised atan2, hypot, asin and log (SIMD on AVX-512 machines) differ from the C
library's in the last bit, which numba calls. The two engines' reports are compared in
tests/test_compiled.py. Wind (steady and gusts) is flown as the numpy engine flies it, the same
truth each tick (wind.py), under the paper's law. Not flown here (an error says so): radio
outages, several targets, phases, the standoff range law and the acceleration target filter.
"""
from __future__ import annotations

import functools
import hashlib
import inspect
import math
import os
import sys
import types
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeGuard

import numpy as np

from .estimation import TargetEstimate, TargetEstimator
from .laws.avoidance import avoidance_yaw_rate_rps, orbit_avoidance_yaw_rate_rps
from .laws.safety import safety_filter_rps
from .laws.formation import (all_to_all_rps, cosine_coupling_rps, distance_coupling_rps,
                             phase_coupling_rps, sum_per_agent)
from .laws.geometry import eta_rad, relative_bearing_rad, separation_angle_rad
from .laws.tracking import tracking_yaw_rate_rps
from .lifecycle import FormationLife, on_orbits
from .mission import Mission
from .model import advance
from .pairs import pairs_within
from .plan import FamilyKind, Plan

_COSINE, _DISTANCE, _PHASE = 0, 1, 2  # a family's formula in the compiled step (numba: constants)
KIND_CODE = {FamilyKind.COSINE: _COSINE, FamilyKind.DISTANCE: _DISTANCE, FamilyKind.PHASE: _PHASE}


def unsupported(mission: Mission, outages: bool) -> str | None:
    """Why the compiled engine cannot fly ``mission``, or None if it can."""
    if outages:
        return "radio outages"
    if len(mission.all_targets) > 1:
        return "several targets"
    if mission.phases:
        return "phases"
    if mission.tracking.law != "paper":
        return f"the {mission.tracking.law} range law"
    if mission.target.model != "velocity":
        return f"a target filter with {mission.target.model}"
    return None


CHUNK_TICKS = 1024  # ticks flown at a go, at most; the recorder's block, so that each chunk flushes it once
# The recorder takes the last chunk alone, after the loop is done. A chunk of about 64k vehicle-ticks
# keeps that tail short for a large team and the handoffs few for a small one: 250 vehicles went
# 180-205x at 1024 ticks, 285-340x at 256, 225-245x at 128; Fig. 6 (4) 1230x at 256, 1460x at 1024
CHUNK_VEHICLE_TICKS = 65536


def chunk_ticks(vehicles: int) -> int:
    """Ticks a chunk flies for a team of ``vehicles``: a power of two from 256 to CHUNK_TICKS."""
    fit = CHUNK_VEHICLE_TICKS // max(vehicles, 1)
    return max(256, min(CHUNK_TICKS, 1 << max(fit, 1).bit_length() - 1))


# LLVM's optimisation level for the loop: numba's default, 3. Level 1 compiled in 32 s of CPU
# instead of 44 and flew the paper missions as fast while libm's calls were the loop; with
# vecmath's loops, level 3 flew the 250-agent chain 309x where 1 flew 266x (medians of nine,
# alternating), the small missions no slower. No fast-math, so no level may reorder arithmetic:
# fifteen missions' reports and trajectories were the same at both, bit for bit
LLVM_OPT_LEVEL = 3
_compiled: dict[Callable[..., Any], Any] = {}


def jitted(fn: Callable[..., Any]) -> Any:
    """``fn`` compiled by numba from its own source, with every mavformation function it
    calls compiled the same way (its globals rebound to the compiled copies)."""
    if fn in _compiled:
        return _compiled[fn]
    if "numba" not in sys.modules:  # read once, when numba is imported; $NUMBA_OPT wins
        os.environ.setdefault("NUMBA_OPT", str(LLVM_OPT_LEVEL))
    import numba  # the optional extra "fast"; asked for only by this engine

    if not _compiled:
        numba.config.CACHE_DIR = _loop_cache_dir()  # type: ignore[attr-defined]  # read when caching starts
    from . import vecmath  # imports numba too

    scope = dict(fn.__globals__)  # type: ignore[attr-defined]
    copy = types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__, fn.__closure__)  # type: ignore[attr-defined]
    # error_model "numpy": a division by zero gives inf or nan, as in the numpy engine, not an exception
    _compiled[fn] = compiled = numba.njit(cache=True, nogil=True, error_model="numpy")(copy)
    twins = vecmath.twins()
    for name in fn.__code__.co_names:  # type: ignore[attr-defined]
        callee = scope.get(name)
        if id(callee) in twins:  # numpy, wrap_pi: their vectorised twins (vecmath.py)
            scope[name] = twins[id(callee)]
        elif _ours(callee):
            scope[name] = jitted(callee)
    return compiled


def cold() -> bool:
    """True if the loop has not been compiled here for this source: the next flight compiles it
    (numba also compiles again, unannounced, when compiled.py is newer than its cache)."""
    folder = _loop_cache_dir()   # the recorder's compiled sweep (separation_rows) is cached there too
    return not (os.path.isdir(folder) and any(name.startswith("compiled._fly-") and name.endswith(".nbi")
                                              for _, _, names in os.walk(folder) for name in names))


def _ours(obj: Any) -> TypeGuard[types.FunctionType]:
    return isinstance(obj, types.FunctionType) and obj.__module__.startswith("mavformation")


def _callees(fn: Callable[..., Any]) -> list[Callable[..., Any]]:
    """``fn`` and every mavformation function it calls, directly or not."""
    found: list[Callable[..., Any]] = []
    todo = [fn]
    while todo:
        f = todo.pop()
        if f not in found:
            found.append(f)
            named = [f.__globals__.get(name) for name in f.__code__.co_names]  # type: ignore[attr-defined]
            todo += [g for g in named if _ours(g)]
    return found


@functools.cache
def _loop_cache_dir() -> str:
    """The compiled loop's cache folder (reading the sources takes 20 ms: once a process)."""
    return _cache_dir(_callees(_fly))


def _cache_dir(functions: list[Callable[..., Any]]) -> str:
    """Where numba keeps the compiled loop: a folder named by the source of every function in it.
    numba's own cache checks only the compiled function's file, so a changed law (another file)
    would be flown from the old machine code; a new source is a new folder. Under
    $NUMBA_CACHE_DIR if set, else ~/.cache/mavformation."""
    from . import vecmath

    digest = hashlib.sha256()
    for f in sorted(functions, key=lambda f: (f.__module__, f.__qualname__)):
        digest.update(f"{f.__module__}.{f.__qualname__}\n{inspect.getsource(f)}".encode())
    digest.update(inspect.getsource(vecmath).encode())  # the twins the laws' numpy calls become
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "mavformation")
    return os.path.join(base, "compiled-" + digest.hexdigest()[:16])


@dataclass(frozen=True)
class Flat:
    """A plan as the compiled step reads it: links of all families end to end (``fam_at``
    where each starts), all-to-all members likewise (``grp_at``)."""
    orbit_m: np.ndarray
    airspeed_mps: np.ndarray
    max_yaw_rate_rps: np.ndarray
    active: np.ndarray
    band: np.ndarray
    k1: float
    k2: float
    fam_kind: np.ndarray
    fam_at: np.ndarray
    fam_scaled: np.ndarray
    seeker: np.ndarray
    sought: np.ndarray
    gain: np.ndarray
    setpoint: np.ndarray
    cv: np.ndarray
    scale: np.ndarray
    grp_at: np.ndarray
    members: np.ndarray
    kappa: np.ndarray
    grp_virtual: np.ndarray

    @classmethod
    def of(cls, plan: Plan) -> "Flat":
        fams = plan.families

        def links(field: str, dtype: Any) -> np.ndarray:  # every family's, end to end
            return np.concatenate([np.asarray(getattr(f, field), dtype=dtype) for f in fams] + [np.zeros(0, dtype)])
        scale = np.concatenate([np.ones(len(f.seeker)) if f.virtual_scale is None else f.virtual_scale
                                for f in fams] + [np.zeros(0)])
        grps = plan.all_to_all
        return cls(plan.orbit_m.astype(float), plan.airspeed_mps.astype(float), plan.max_yaw_rate_rps.astype(float),
                   plan.active.astype(np.bool_), plan.band.astype(np.int64), float(plan.k1), float(plan.k2),
                   np.array([KIND_CODE[f.kind] for f in fams], dtype=np.int64),
                   np.cumsum([0] + [len(f.seeker) for f in fams]).astype(np.int64),
                   np.array([f.virtual_scale is not None for f in fams], dtype=np.bool_),
                   links("seeker", np.int64), links("sought", np.int64), links("gain", float),
                   links("setpoint", float), links("cv", float), scale.astype(float),
                   np.cumsum([0] + [len(g.members) for g in grps]).astype(np.int64),
                   np.concatenate([g.members.astype(np.int64) for g in grps] + [np.zeros(0, np.int64)]),
                   np.array([g.kappa for g in grps], dtype=float),
                   np.array([g.virtual for g in grps], dtype=np.bool_))

    def args(self) -> tuple[Any, ...]:
        return tuple(getattr(self, f) for f in self.__dataclass_fields__)


def _step_rates(x: np.ndarray, y: np.ndarray, psi: np.ndarray, tx: float, ty: float, tvx: float, tvy: float,
                orbit: np.ndarray, airspeed: np.ndarray, max_rate: np.ndarray,
                band: np.ndarray, k1: float, k2: float, fam_kind: np.ndarray, fam_at: np.ndarray,
                fam_scaled: np.ndarray, seeker: np.ndarray, sought: np.ndarray, gain: np.ndarray,
                setpoint: np.ndarray, cv: np.ndarray, scale: np.ndarray, grp_at: np.ndarray,
                members: np.ndarray, kappa: np.ndarray, grp_virtual: np.ndarray,
                avoid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """step.py's ``step`` for one run, everything fresh: (u_c, u_a, the sum (19) as filtered), what
    the recorder keeps.

    ``avoid``: (enabled, orbit variant, detect_m, d_min_m, gain, max_rps, banded, safety filter,
    filter_radius_m, barrier_rate_ps), as :func:`_avoid_row` packs the mission's.
    """
    n = len(x)
    dx, dy = x - tx, y - ty
    range_m = np.maximum(np.hypot(dx, dy), 1e-6)
    bearing = np.arctan2(dx, dy)
    vt, psi_t = math.hypot(tvx, tvy), math.atan2(tvx, tvy)  # eq. (3), as geometry.target_speed_heading
    u_t = tracking_yaw_rate_rps(range_m, eta_rad(psi, bearing), psi, airspeed, orbit, vt, psi_t, k1, k2)
    u_c = np.zeros(n)
    for f in range(len(fam_kind)):
        a, b = fam_at[f], fam_at[f + 1]
        i, j = seeker[a:b], sought[a:b]
        if fam_kind[f] == _PHASE:
            terms = phase_coupling_rps(separation_angle_rad(bearing[i], bearing[j]), setpoint[a:b], gain[a:b])
        else:
            xi, yi, xj, yj = x[i], y[i], x[j], y[j]
            sx, sy = xj, yj
            if fam_scaled[f]:  # eq. (11): j projected onto i's orbit
                sx, sy = tx + scale[a:b] * (xj - tx), ty + scale[a:b] * (yj - ty)
            beta = relative_bearing_rad(xi, yi, psi[i], sx, sy)
            if fam_kind[f] == _COSINE:
                terms = cosine_coupling_rps(beta, setpoint[a:b], gain[a:b])
            else:
                terms = distance_coupling_rps(beta, np.hypot(xj - xi, yj - yi), setpoint[a:b], gain[a:b], cv[a:b])
        u_c += sum_per_agent(i, terms, n)
    for g in range(len(kappa)):
        m = members[grp_at[g]:grp_at[g + 1]]
        u_c[m] += all_to_all_rps(x[m], y[m], psi[m], orbit[m], tx, ty, kappa[g], grp_virtual[g])
    u_a = np.zeros(n)
    if avoid[0] > 0:
        u_a = _avoidance(x, y, psi, band, avoid)
    nominal = u_t + u_c + u_a
    if avoid[7] > 0:
        return u_c, u_a, _filtered(nominal, x, y, psi, airspeed, max_rate, band, avoid)
    return u_c, u_a, nominal


def _avoidance(x: np.ndarray, y: np.ndarray, psi: np.ndarray, band: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """Eq. (18) (or its orbit variant) over the ordered pairs closer than detect_m."""
    i, j = pairs_within(x, y, band, avoid[2], False, avoid[6] > 0)
    beta = relative_bearing_rad(x[i], y[i], psi[i], x[j], y[j])
    dist = np.hypot(x[j] - x[i], y[j] - y[i])
    if avoid[1] > 0:
        return orbit_avoidance_yaw_rate_rps(i, beta, dist, avoid[3], avoid[4], avoid[5], len(x))
    return avoidance_yaw_rate_rps(i, beta, dist, avoid[3], avoid[4], avoid[5], len(x))


def _filtered(nominal: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray, airspeed: np.ndarray,
              max_rate: np.ndarray, band: np.ndarray, avoid: np.ndarray) -> np.ndarray:
    """The sum through the safety filter, pairs i < j within filter_radius_m (step.py)."""
    i, j = pairs_within(x, y, band, avoid[8], True, avoid[6] > 0)
    return safety_filter_rps(nominal, i, j, x, y, psi, airspeed, avoid[3], avoid[9], max_rate)


def _fly(k0: int, k_end: int, check_from: int, engaged: bool, within_m: float, dt: float,
         x: np.ndarray, y: np.ndarray, psi: np.ndarray, est: np.ndarray, avoid: np.ndarray,
         wind_e: np.ndarray, wind_n: np.ndarray,
         out_x: np.ndarray, out_y: np.ndarray, out_psi: np.ndarray, out_c: np.ndarray, out_a: np.ndarray,
         out_total: np.ndarray, out_sat: np.ndarray,
         orbit: np.ndarray, airspeed: np.ndarray, max_rate: np.ndarray, active: np.ndarray,
         band: np.ndarray, k1: float, k2: float, fam_kind: np.ndarray, fam_at: np.ndarray,
         fam_scaled: np.ndarray, seeker: np.ndarray, sought: np.ndarray, gain: np.ndarray,
         setpoint: np.ndarray, cv: np.ndarray, scale: np.ndarray, grp_at: np.ndarray,
         members: np.ndarray, kappa: np.ndarray, grp_virtual: np.ndarray) -> int:
    """Ticks ``k0`` to ``k_end`` as simulate's loop flies them; the tick to stop at: ``k_end``, or
    the first (from ``check_from``, not engaged) where every vehicle is on its orbit. The state
    (x, y, psi) is moved in place; tick k's record goes to row k - k0 of the ``out_`` rows. ``wind_e``,
    ``wind_n``: the wind's truth on every tick, m/s (zeros in calm air: x + 0.0 is x, so a calm
    flight moves as it did when ``advance`` was called without wind)."""
    for k in range(k0, k_end):
        tx, ty, tvx, tvy = est[k, 0], est[k, 1], est[k, 2], est[k, 3]
        if not engaged and k >= check_from and on_orbits(x, y, tx, ty, orbit, within_m, active):
            return k
        u_c, u_a, total = _step_rates(x, y, psi, tx, ty, tvx, tvy, orbit, airspeed, max_rate, band,
                                     k1, k2, fam_kind, fam_at, fam_scaled, seeker, sought, gain, setpoint,
                                     cv, scale, grp_at, members, kappa, grp_virtual, avoid)
        command = np.minimum(np.maximum(total, -max_rate), max_rate)
        row = k - k0
        out_x[row], out_y[row], out_psi[row] = x, y, psi
        out_c[row], out_a[row], out_total[row], out_sat[row] = u_c, u_a, total, command != total
        nx, ny, npsi = advance(x, y, psi, airspeed, command, dt, wind_e[k], wind_n[k])
        x[:], y[:], psi[:] = nx, ny, npsi
    return k_end


def _avoid_row(mission: Mission) -> np.ndarray:
    av = mission.avoidance
    return np.array([float(av.enabled), float(av.variant == "orbit"), av.detect_m, av.d_min_m, av.gain, av.max_rps,
                     float(av.vertical_separation_m is not None), float(av.filter == "safety"), av.filter_radius_m,
                     av.barrier_rate_ps])


class Estimates:
    """The filter's estimate on every tick, (ticks, 4): x, y, vx, vy, as simulate's loop makes them
    (a report, then the estimate of that tick), the filter run only on the ticks with a report. Made
    a chunk ahead (:meth:`upto`): the filter is Python, 5-10 ms of a paper mission, run while the
    loop (holding no GIL) flies the chunk before."""

    def __init__(self, track: Any, estimator: TargetEstimator):
        self._track, self._estimator = track, estimator
        self.t = np.asarray(track.t)
        self._reported = np.asarray(track.reported)
        if len(self.t) and not self._reported[0]:
            raise ValueError("no target report on the first tick")  # measurement: rate_hz > 0, the first sent
        self.rows = np.empty((len(self.t), 4))
        self.made = 0
        self._state = np.empty(5)  # the filter's state after the last report before ``made``

    def upto(self, k_end: int) -> np.ndarray:
        """Every row before ``k_end`` made (the rows, all of them, returned)."""
        a, b = self.made, min(k_end, len(self.t))
        if b <= a:
            return self.rows
        track = self._track
        sent = a + np.nonzero(self._reported[a:b])[0]
        state = np.empty((len(sent) + 1, 5))
        state[0] = self._state
        for r, k in enumerate(sent.tolist(), 1):
            self._estimator.report(track.t[k], track.x[k] + track.noise_x[k], track.y[k] + track.noise_y[k])
            state[r] = self._estimator.state()
        s = state[np.searchsorted(sent, np.arange(a, b), side="right")]  # row 0: the report before a
        dt = np.maximum(self.t[a:b] - s[:, 4], 0.0)
        self.rows[a:b] = np.column_stack((s[:, 0] + s[:, 1] * dt, s[:, 2] + s[:, 3] * dt, s[:, 1], s[:, 3]))
        self._state = state[-1]
        self.made = b
        return self.rows


def fly(mission: Mission, life: FormationLife, x: np.ndarray, y: np.ndarray, psi: np.ndarray,
        times: np.ndarray, estimates: Estimates, truth_x: np.ndarray, truth_y: np.ndarray,
        progress: Callable[[int], None] | None = None,
        wind: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Fly every tick, the loop compiled between the formation's events, in chunks on a thread of
    its own (it holds no GIL): the recorder takes each chunk, and the filter makes the next one's
    target estimates, while this one flies. ``wind``: (east, north) m/s on every tick, the truth
    the numpy engine flies (simulate's ``_Air``); None: calm."""
    fly_ticks = jitted(_fly)
    ticks, n = len(times), len(x)
    wind_e, wind_n = (np.zeros(ticks), np.zeros(ticks)) if wind is None else (
        np.ascontiguousarray(w, dtype=np.float64) for w in wind)
    if len(wind_e) != ticks or len(wind_n) != ticks:
        raise ValueError(f"wind for {len(wind_e)}/{len(wind_n)} ticks, not {ticks}")
    avoid = _avoid_row(mission)
    x, y, psi = (np.array(a, dtype=float) for a in (x, y, psi))
    life.recorder.separation_rows = separation_rows
    flat, chunk = Flat.of(life.active), chunk_ticks(n)
    # two chunks' rows in turn, the loop writing one while the recorder takes (and copies) the other:
    # a whole flight's were 24 MB at 250 agents and 20 s, paged in by the loop as it wrote them
    rows = np.empty((2, 6, chunk, n))  # x, y, psi, u_c, u_a, the sum (19)
    sat = np.empty((2, chunk, n), dtype=np.bool_)

    def feed(slot: int, a: int, b: int) -> None:
        """Ticks a to b into the recorder, from the slot whose chunk began at tick a."""
        r, m = rows[slot], b - a
        life.recorder.observe_ticks(times[a:b], r[0, :m], r[1, :m], r[2, :m], truth_x[a:b], truth_y[a:b],
                                    r[3, :m], r[4, :m], r[5, :m], sat[slot, :m])
    k, check_from, slot = 0, 0, 0
    flown: tuple[int, int, int] | None = None  # (slot, first tick, end): rows not yet fed
    with ThreadPoolExecutor(1, thread_name_prefix="compiled-loop") as loop:
        while k < ticks:
            end = min(k + chunk, ticks)
            est = estimates.upto(end)
            out = rows[slot]
            flying = loop.submit(fly_ticks, k, end, check_from, life.engaged, mission.engage_within_m,
                                 mission.step_s, x, y, psi, est, avoid, wind_e, wind_n, out[0], out[1], out[2],
                                 out[3], out[4], out[5], sat[slot], *flat.args())
            if flown is not None:  # the other slot's ticks, while the loop writes this one
                feed(*flown)
            estimates.upto(end + chunk)  # rows the loop does not read yet
            start, k = k, flying.result()
            flown, slot = (slot, start, k), 1 - slot
            if progress is not None:
                progress(k)
            if k < end:  # on their orbits: the life decides (numpy's hypot may see it a tick later)
                feed(*flown)
                flown, e = None, est[k]
                if life.try_engage(x, y, TargetEstimate(float(e[0]), float(e[1]), float(e[2]), float(e[3])),
                                   float(times[k])):
                    flat = Flat.of(life.active)
                else:
                    check_from = k + 1
    if flown is not None:
        feed(*flown)


def separation_rows(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """The recorder's closest pair of each row (:func:`report.metrics._min_separation_rows`), the
    sweep compiled above SEPARATION_TREE_FROM vehicles: the same distances to the bit, in about a
    fifth of the time for a 250-agent flight's blocks (the numpy sweep was a fifth of the flight;
    docs/speed.md). Rows the sweep leaves open go to the same k-d tree; a block with anything not
    finite, to the numpy sweep."""
    from .report import metrics

    ticks, n = x_m.shape
    if n <= metrics.SEPARATION_TREE_FROM or not (np.isfinite(x_m).all() and np.isfinite(y_m).all()):
        return metrics._min_separation_rows(x_m, y_m)
    x_m, y_m = np.ascontiguousarray(x_m, dtype=np.float64), np.ascontiguousarray(y_m, dtype=np.float64)
    best2, left = np.empty(ticks), np.empty(ticks, dtype=np.bool_)
    jitted(_swept_rows_loops)(x_m, y_m, metrics.SWEEP_MAX_OFFSET, best2, left)
    for r in np.nonzero(left)[0]:
        best2[r] = metrics._nearest_pair2(x_m[r], y_m[r])
    return np.sqrt(best2)


# the compiled sweep sorts a row by insertion from the row before's order while that moves each
# vehicle this many places on average; past it (rows far apart), by a fresh sort
SORT_SHIFTS_PER_VEHICLE = 4


def _swept_rows_loops(x_m: np.ndarray, y_m: np.ndarray, max_offset: int, best2: np.ndarray,
                      left: np.ndarray) -> None:
    """metrics._swept_rows as loops: each row sorted along its wider axis (by insertion from the
    row before's order, nearly sorted a tick later, or anew), then the pairs k apart for k = 1, 2, ... until
    all of them are at least the best distance apart along that axis. ``best2``: each row's
    closest squared distance; ``left``: rows still open after ``max_offset`` offsets."""
    ticks, n = x_m.shape
    order = np.arange(n)
    us, vs = np.empty(n), np.empty(n)
    axis_before = -1
    budget = SORT_SHIFTS_PER_VEHICLE * n
    for r in range(ticks):
        x, y = x_m[r], y_m[r]
        wide_y = (y.max() - y.min()) > (x.max() - x.min())
        u, v = (y, x) if wide_y else (x, y)
        shifts = 0 if int(wide_y) == axis_before else budget
        for i in range(1, n):
            if shifts >= budget:
                break
            moved, key = order[i], u[order[i]]
            j = i
            while j > 0 and u[order[j - 1]] > key:
                order[j] = order[j - 1]
                j -= 1
            order[j] = moved
            shifts += i - j
        if shifts >= budget:   # another axis, or far from the last order: sorted anew
            order = np.argsort(u)
        axis_before = int(wide_y)
        for i in range(n):
            us[i], vs[i] = u[order[i]], v[order[i]]
        best, done, k = math.inf, False, 0
        for k in range(1, n):
            for i in range(n - k):
                du, dv = us[i + k] - us[i], vs[i + k] - vs[i]
                d2 = du * du + dv * dv
                if d2 < best:
                    best = d2
            done = True
            for i in range(n - k):
                du = us[i + k] - us[i]
                if not du * du >= best:
                    done = False
                    break
            if done or k == max_offset:
                break
        best2[r] = best
        left[r] = not done and k == max_offset
