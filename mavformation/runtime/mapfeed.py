"""Frames for the map page (``run --map``, ``view``): one JSON-ready dict per moment.

A frame is what the page draws: each vehicle (position, heading, orbit, range error,
mode), the target's last report and its estimate, the formation's links with their
errors, the formation's state, warnings and lost vehicles (docs/map.md). The live
frame is made from a :class:`LiveMoment`, what the controller's tick already holds (this
module knows nothing of the controller); the replay frames from a report's history (or a
.tlog's), by the same functions, so both pages read alike.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..mission import Tolerances
from ..plan import Link

if TYPE_CHECKING:
    from ..plot import PlotSpec

MAP_PERIOD_S = 0.2          # a live frame at most every 0.2 s of wall time (5 Hz)
REPLAY_PERIOD_S = 0.2       # replay frames 0.2 s of mission time apart
WARNINGS_SHOWN = 8          # the newest warnings a frame carries
ENGAGED, TRACKING = "engaged", "tracking (formation not engaged yet)"


class MapSink(Protocol):
    """Where the controller hands its frames: asked first whether one is due (cheap)."""

    def due(self) -> bool: ...

    def publish(self, frame: dict[str, Any]) -> None: ...


@dataclass(frozen=True)
class Scene:
    """One moment of a flight in the local frame (x east, y north, metres)."""
    t_s: float
    ids: tuple[int, ...]
    x_m: np.ndarray
    y_m: np.ndarray
    heading_deg: np.ndarray
    orbit_m: np.ndarray
    centre: tuple[float, float]          # what the orbits are flown about: the estimate
    estimate: tuple[float, float] | None
    reported: tuple[float, float] | None  # the target's newest own report
    modes: list[str]
    links: tuple[Link, ...]
    active: np.ndarray
    target_velocity: tuple[float, float] | None = None  # the estimate's, east/north m/s
    wind: tuple[float, float, str] | None = None  # what the law flies by: east/north m/s (to), its source


def _r(value: float, digits: int = 1) -> float:
    return round(float(value), digits)


def vehicle_rows(s: Scene, lost: dict[int, float]) -> list[dict[str, Any]]:
    cx, cy = s.centre
    range_err = np.hypot(s.x_m - cx, s.y_m - cy) - s.orbit_m
    return [{"id": vid, "x_m": _r(s.x_m[k]), "y_m": _r(s.y_m[k]), "heading_deg": _r(s.heading_deg[k] % 360.0),
             "orbit_m": _r(s.orbit_m[k]), "range_error_m": _r(range_err[k], 2), "mode": s.modes[k],
             "active": bool(s.active[k]), "lost_at_s": lost.get(vid)}
            for k, vid in enumerate(s.ids)]


def link_rows(s: Scene) -> list[dict[str, Any]]:
    """Each link, seeker to sought, and how far off its set-point it is (angle at the centre,
    in the direction of travel, or distance), None where the link is not judged."""
    cx, cy = s.centre
    bearing_deg = np.degrees(np.arctan2(s.x_m - cx, s.y_m - cy))
    rows = []
    for link in s.links:
        i, j = s.ids.index(link.seeker_id), s.ids.index(link.sought_id)
        error: float | None = None
        if link.check == "angle" and link.intended_angle_deg is not None:
            angle = (bearing_deg[j] - bearing_deg[i]) % 360.0
            error = (angle - link.intended_angle_deg + 180.0) % 360.0 - 180.0
        elif link.check == "distance" and link.intended_distance_m is not None:
            error = float(np.hypot(s.x_m[j] - s.x_m[i], s.y_m[j] - s.y_m[i])) - link.intended_distance_m
        rows.append({"from": link.seeker_id, "to": link.sought_id, "layer": link.layer, "check": link.check,
                     "error": None if error is None else _r(error, 2),
                     "unit": {"angle": "deg", "distance": "m"}.get(link.check, ""),
                     "active": bool(s.active[i] and s.active[j])})
    return rows


def frame(s: Scene, mission: str, state: str, tolerances: Tolerances, warnings: list[str],
          lost: dict[int, float]) -> dict[str, Any]:
    """The frame the page draws (its fields: docs/map.md)."""
    def point(p: tuple[float, float] | None) -> dict[str, float] | None:
        return None if p is None else {"x_m": _r(p[0]), "y_m": _r(p[1])}

    def velocity(v: tuple[float, ...] | None) -> dict[str, float] | None:
        if v is None or not (np.isfinite(v[0]) and np.isfinite(v[1])):  # none yet: JSON has no NaN
            return None
        return {"east_mps": _r(v[0], 2), "north_mps": _r(v[1], 2)}
    air = None if s.wind is None else velocity(s.wind[:2])
    wind = None if s.wind is None or air is None else {**air, "source": s.wind[2]}
    return {"t_s": _r(s.t_s, 2), "mission": mission, "formation": state,
            "tolerances": {"range_m": tolerances.range_m, "angle_deg": tolerances.angle_deg,
                           "distance_m": tolerances.distance_m},
            "target": {"estimate": point(s.estimate), "reported": point(s.reported),
                       "velocity": velocity(s.target_velocity)},
            "wind": wind,
            "vehicles": vehicle_rows(s, lost), "links": link_rows(s),
            "warnings": warnings[-WARNINGS_SHOWN:], "lost": {str(k): v for k, v in sorted(lost.items())}}


@dataclass(frozen=True)
class LiveMoment:
    """What the map draws of one tick of a flight, as the tick flew it (nothing recomputed)."""
    t_s: float                       # mission time
    ids: tuple[int, ...]
    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray              # course, from north
    orbit_m: np.ndarray
    estimate: tuple[float, float]    # the first target's estimate (several: docs/phases.md)
    reported: tuple[float, float] | None  # its newest own report
    modes: list[str]                 # as the live view shows them (LOST (mode), TAKEN (mode))
    links: tuple[Link, ...]
    active: np.ndarray
    phase_label: str                 # the phase flying, "" for none
    engaged: bool
    lost: dict[int, float]           # vehicle -> mission time it was lost
    mission: str
    tolerances: Tolerances
    warnings: list[str]
    target_velocity: tuple[float, float]  # the first target's estimated velocity, east/north m/s
    wind: tuple[float, float, str] | None  # the wind the standoff law flies by and its source; None: (5)


def live_frame(moment: LiveMoment) -> dict[str, Any]:
    """The frame of one tick."""
    m = moment
    scene = Scene(m.t_s, m.ids, m.x_m, m.y_m, np.degrees(m.psi_rad), m.orbit_m, m.estimate, m.estimate,
                  m.reported, m.modes, m.links, m.active, m.target_velocity, m.wind)
    state = ENGAGED if m.engaged else TRACKING
    if m.phase_label:
        state = f"{m.phase_label}: {state}"
    if m.lost:
        state += f", {len(m.lost)} lost"
    lost = {vid: round(t, 2) for vid, t in m.lost.items()}
    return frame(scene, m.mission, state, m.tolerances, m.warnings, lost)


def _headings_deg(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Course over the ground (compass degrees) from the positions alone: a history keeps no heading."""
    if len(t_s) < 2:
        return np.zeros_like(x_m)
    dx, dy = np.gradient(x_m, t_s, axis=0), np.gradient(y_m, t_s, axis=0)
    return np.degrees(np.arctan2(dx, dy))


def replay_frames(h: dict[str, np.ndarray], spec: PlotSpec, report: dict[str, Any], tolerances: Tolerances,
                  target_reported: bool = False) -> list[dict[str, Any]]:
    """Frames every REPLAY_PERIOD_S of a history (see report.History). ``target_reported``: the
    history's target is what the target reported (a .tlog), not the controller's estimate."""
    t = np.asarray(h["t_s"], dtype=float)
    n = len(spec.ids)
    x, y = h["x_m"].reshape(-1, n), h["y_m"].reshape(-1, n)
    heading = _headings_deg(t, x, y)
    target_v = _target_velocity(t, np.asarray(h["target_x_m"], float), np.asarray(h["target_y_m"], float))
    wind = _flown_wind(report)
    lost = {int(k): float(v) for k, v in (report.get("lost") or {}).items()}
    engaged_at = report.get("engaged_at_s")
    stride = max(1, int(round(REPLAY_PERIOD_S / float(np.median(np.diff(t)))))) if len(t) > 1 else 1
    out = []
    for k in [*range(0, len(t), stride), *([len(t) - 1] if (len(t) - 1) % stride else [])]:
        now, centre = float(t[k]), (float(h["target_x_m"][k]), float(h["target_y_m"][k]))
        gone = {vid: at for vid, at in lost.items() if at <= now}
        modes = ["LOST" if vid in gone else "" for vid in spec.ids]
        active = np.array([vid not in gone for vid in spec.ids])
        scene = Scene(now, spec.ids, x[k], y[k], heading[k], spec.orbit_m, centre,
                      None if target_reported else centre, centre if target_reported else None,
                      modes, spec.links, active, (float(target_v[k, 0]), float(target_v[k, 1])), wind)
        state = "replay" if engaged_at is None else (ENGAGED if now >= engaged_at else TRACKING)
        out.append(frame(scene, str(report.get("mission", "")), state, tolerances,
                         list(report.get("warnings") or []), gone))
    return out


def _target_velocity(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, span_s: float = 2.0) -> np.ndarray:
    """(samples, 2): the history's target velocity, east/north, over ``span_s`` either side (a
    history keeps the estimate's track, not its velocity; a report's noise is smoothed out)."""
    out = np.zeros((len(t_s), 2))
    if len(t_s) < 2:
        return out
    lo = np.searchsorted(t_s, t_s - span_s)
    hi = np.minimum(np.searchsorted(t_s, t_s + span_s, side="right") - 1, len(t_s) - 1)
    dt = np.maximum(t_s[hi] - t_s[lo], 1e-9)
    out[:, 0], out[:, 1] = (x_m[hi] - x_m[lo]) / dt, (y_m[hi] - y_m[lo]) / dt
    return out


def _flown_wind(report: dict[str, Any]) -> tuple[float, float, str] | None:
    """The wind the flight's law flew by, on average (the report's ``wind_estimate``), or None."""
    w = report.get("wind_estimate")
    if not isinstance(w, dict) or "mean_east_mps" not in w:
        return None
    return float(w["mean_east_mps"]), float(w["mean_north_mps"]), "the flight's mean (report)"
