"""The report as a file: its version and modes, the ``initial`` block (the state at the first
tick) built and read back (``simulate --starts-from``), and the atomic write.

Imports the mission's types only.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, SupportsFloat

import numpy as np

from ..mission import Mission

REPORT_VERSION = 2  # 2: initial, range_error_vs_reports_m, target_estimate_vs_reports_m, range_verdict
ReportMode = Literal["simulate", "sitl", "companion", "replay"]  # who flew it: a report's "mode"


@dataclass(frozen=True)
class VehicleState:
    """One vehicle as it was at the first tick (x east, y north, compass heading)."""
    id: int
    x_m: float
    y_m: float
    heading_deg: float
    airspeed_mps: float | None
    alt_m: float | None


@dataclass(frozen=True)
class InitialState:
    """A report's ``initial`` block: the state when the controller (or simulate) took over."""
    vehicles: tuple[VehicleState, ...]
    target_x_m: float  # the target estimate at that tick
    target_y_m: float
    target_motion_t_s: float | None  # how far into the mission's target motion; None if unknown

    def to_json(self) -> dict:
        return {"t_s": 0.0, "vehicles": [dict(v.__dict__) for v in self.vehicles],
                "target": {"x_m": self.target_x_m, "y_m": self.target_y_m},
                "target_motion_t_s": self.target_motion_t_s}


def initial_state(ids: Sequence[int], x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                  airspeed_mps: np.ndarray, alt_m: np.ndarray, target_x_m: float, target_y_m: float,
                  target_motion_t_s: float | None = None) -> dict:
    """The report's ``initial`` block from the first tick's arrays (indexed like ``ids``).

    Unrounded, so that ``simulate --starts-from`` starts where the report says; only
    headings are rounded, to 1e-9 deg, so that a start given in degrees reads back as given.
    """
    vehicles = tuple(VehicleState(int(vid), float(x_m[k]), float(y_m[k]),
                                  round(float(np.degrees(heading_rad[k]) % 360.0), 9) % 360.0,
                                  _finite_or_none(airspeed_mps[k]), _finite_or_none(alt_m[k]))
                     for k, vid in enumerate(ids))
    motion_t = None if target_motion_t_s is None else float(target_motion_t_s)
    return InitialState(vehicles, float(target_x_m), float(target_y_m), motion_t).to_json()


def _finite_or_none(value: SupportsFloat) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


class ReportError(ValueError):
    """A report file problem: ``file: field: what was expected``."""

    def __init__(self, source: str, field_path: str, message: str):
        where = f"{field_path}: " if field_path else ""
        super().__init__(f"{source}: {where}{message}")


def load_initial(path: str | Path, mission: Mission) -> InitialState:
    """The ``initial`` block of the report at ``path``, checked against ``mission``'s vehicles.

    Raises :class:`ReportError` naming the file, the field and what was expected.
    """
    source = str(path)
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ReportError(source, "", f"cannot read the file ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(source, "", f"not valid JSON ({exc}); expected a report written by "
                          "simulate or run --report") from None
    if not isinstance(data, dict):
        raise ReportError(source, "", f"expected a report (a JSON object), got {type(data).__name__}")
    block = data.get("initial")
    if not isinstance(block, dict):
        raise ReportError(source, "initial", "missing; expected the state at the first tick "
                          f"(reports of version {REPORT_VERSION} or later record it)" if block is None
                          else f"expected an object, got {type(block).__name__}")
    return _parse_initial(source, block, mission)


def _parse_initial(source: str, block: dict, mission: Mission) -> InitialState:
    rows = block.get("vehicles")
    if not isinstance(rows, list) or not rows:
        raise ReportError(source, "initial.vehicles", "expected a non-empty list of vehicles")
    specs = {v.id: v for v in mission.vehicles}
    vehicles: list[VehicleState] = []
    for i, row in enumerate(rows):
        where = f"initial.vehicles[{i}]"
        if not isinstance(row, dict):
            raise ReportError(source, where, f"expected an object, got {type(row).__name__}")
        vid = row.get("id")
        if isinstance(vid, bool) or not isinstance(vid, int) or vid not in specs:
            raise ReportError(source, f"{where}.id", f"{vid!r} is not a vehicle id of mission {mission.name} "
                              f"(vehicles: {', '.join(map(str, specs))})")
        if any(v.id == vid for v in vehicles):
            raise ReportError(source, f"{where}.id", f"vehicle {vid} is listed twice")
        spec = specs[vid]
        vehicles.append(VehicleState(
            vid, _number(source, row, where, "x_m"), _number(source, row, where, "y_m"),
            _number(source, row, where, "heading_deg"),
            _number(source, row, where, "airspeed_mps", spec.airspeed_mps),
            _number(source, row, where, "alt_m", spec.altitude_m)))
    missing = [vid for vid in specs if all(v.id != vid for v in vehicles)]
    if missing:
        raise ReportError(source, "initial.vehicles", f"no state for vehicle(s) {', '.join(map(str, missing))} "
                          f"of mission {mission.name}; expected one entry per vehicle")
    target = block.get("target")
    if not isinstance(target, dict):
        raise ReportError(source, "initial.target", "missing; expected {x_m, y_m}, the target estimate "
                          "at the first tick")
    motion_t = _number(source, block, "initial", "target_motion_t_s", None)
    if motion_t is not None and motion_t < 0:
        raise ReportError(source, "initial.target_motion_t_s", f"expected a number >= 0 or null, got {motion_t:g}")
    order = {vid: k for k, vid in enumerate(specs)}  # the mission's order
    return InitialState(tuple(sorted(vehicles, key=lambda v: order[v.id])),
                        _number(source, target, "initial.target", "x_m"),
                        _number(source, target, "initial.target", "y_m"), motion_t)


def _number(source: str, row: dict, where: str, key: str, default: Any = ...) -> Any:
    """``row[key]`` as a finite float; ``default`` when absent or null, if one is given."""
    value = row.get(key)
    if value is None and default is not ...:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ReportError(source, f"{where}.{key}", f"expected a number, got {value!r}")
    return float(value)


def write_report(report: dict, path: str | Path) -> None:
    """Write atomically: a failed run never leaves half a report."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(path)
