"""Mission files read: YAML parsed once into the frozen dataclasses of :mod:`.spec`.

Every error is a :class:`MissionError` naming the file, the field and what was expected, e.g.
``missions/x.yaml: formation.layers[1].members[2]: 7 is not a vehicle id``. Sections are
read in a fixed order; the formation's layers and phases by :mod:`.layers`, the feasibility
checks by :mod:`.checks`. Imports those, the YAML node, and the package's connection kinds
(:mod:`mavformation.connections`) and gravity (:mod:`mavformation.model`).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from ..connections import EXPECTED, known_kind
from ..model import G_MPS2
from .checks import (_check_band_flown, _check_drift, _check_orbit_rates, _check_ring_room, _check_system_ids,
                     _check_target_slower)
from .layers import _layers, _phases
from .node import _finite, _Node, _short, _UniqueKeyLoader
from .spec import (AUTOPILOTS, AVOIDANCE_FILTERS, MAX_FILE_BYTES, MAX_TICKS, MAX_VEHICLES, MAX_WIND_MPS,
                   PROFILES, RADIO_TELEMETRY, RADIO_TELEMETRY_STANDOFF, RADIO_TELEMETRY_STANDOFF_PX4,
                   TARGET_LOST_RULES, TARGET_MODELS, TRACKING_LAWS, VARIANTS_AVOIDANCE, Airframe, Avoidance, Gains,
                   Home, Measurement, Mission, MissionError, Pose, Segment, Spawn, Target, Telemetry, Tolerances,
                   Tracking, Vehicle, Wind)


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError`."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise MissionError(source, "", f"cannot read the file ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise MissionError(source, "", f"larger than {MAX_FILE_BYTES // 1024} kB: not a mission file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise MissionError(source, "", f"line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}); "
                           "save the file as UTF-8") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError(source, "", f"{where}not valid YAML ({problem})") from None
    except RecursionError:
        raise MissionError(source, "", "nested too deeply to be a mission") from None
    return parse_mission(data, source)


def parse_mission(data: Any, source: str = "<mission>") -> Mission:
    """Validate an already-loaded YAML document (see :func:`load_mission`).

    Sections are read in a fixed order: of several problems, the first one met is reported.
    """
    root = _Node(source, "", data)
    name = root.string("name", Path(source).stem)
    duration, step, window = _clock(root)
    orbit_rate = root.optional_number("orbit_rate_rps", lo=0, lo_open=True)
    default, px4_default = _default_telemetry(root, step)
    telemetry = _telemetry(root.child("telemetry", {}), default)
    spawn = _spawn(root.optional_child("spawn"))
    band = _band(root, "airspeed_band_mps", None)
    vehicles = _vehicles(root, orbit_rate, spawn is not None, telemetry, band, px4_default)
    targets = _targets(root, duration, vehicles)
    target = targets[0]
    names = tuple(t.name for t in targets)
    gains = _gains(root.child("gains", {}))
    ids = {v.id: v for v in vehicles}
    formation = root.child("formation", {} if root.has("phases") else {"layers": []})
    # Engage on orbit: the pursuit order is read from the vehicles' places then, and
    # vehicles still converging from afar overtake each other (CONVENTIONS.md trap 3).
    engage_within = formation.number("engage_within_m", 2.0, lo=0, lo_open=True)
    engage_separation = formation.number("engage_min_separation_m", 10.0, lo=0)
    predict_neighbours = formation.number("predict_neighbours_s", 10.0, lo=0, hi=60.0)
    may_lose = _id_list(formation, "may_lose", ids)
    phases = _phases(root, ids, names) if root.has("phases") else ()
    if phases and formation.has("layers"):
        raise formation.error("layers", "a mission with phases lists its layers in each phase, not here")
    layers = phases[0].layers if phases else _layers(formation, ids, names)
    if phases:
        formation.done()
    avoidance = _avoidance(root.child("avoidance", {"enabled": False}))
    tolerances = _tolerances(root.child("tolerances", {}))
    # default home: ArduPilot SITL's (CMAC, Canberra)
    home = _home(root.child("home", {"lat_deg": -35.363262, "lon_deg": 149.165237, "alt_m": 584.0}))
    links = _links(root.optional_child("links"), targets, vehicles)
    wind = _wind(root.child("wind", {}))
    tracking = _tracking(root.child("tracking", {}))
    root.done()
    warnings = _check_drift(root, wind, targets, vehicles, tracking) + _check_ring_room(
        layers, vehicles, wind, targets, tracking) + _check_band_flown(vehicles, tracking) + _check_system_ids(
        vehicles, links)
    return Mission(name, source, duration, step, window, vehicles, spawn, target, gains,
                   layers, avoidance, tolerances, engage_within, home, links, may_lose, engage_separation,
                   predict_neighbours, phases, targets if len(targets) > 1 else (), wind, tracking,
                   tuple(warnings))


def _wind(node: _Node) -> Wind:
    w = Wind(node.number("east_mps", 0.0, lo=-MAX_WIND_MPS, hi=MAX_WIND_MPS),
             node.number("north_mps", 0.0, lo=-MAX_WIND_MPS, hi=MAX_WIND_MPS),
             node.number("gust_sd_mps", 0.0, lo=0, hi=MAX_WIND_MPS / 4),
             node.number("gust_tau_s", 5.0, lo=0.1, hi=600.0),
             node.integer("seed", 0, lo=0, hi=2**32 - 1))
    node.done()
    if w.speed_mps > MAX_WIND_MPS:
        raise node.error("east_mps", f"a {w.speed_mps:.3g} m/s wind; at most {MAX_WIND_MPS:g} m/s")
    return w


def _tracking(node: _Node) -> Tracking:
    t = Tracking(node.choice("law", TRACKING_LAWS, "paper"),
                 node.number("phase_gain", 1.0, lo=0, hi=100.0),
                 node.number("airspeed_tau_s", 2.0, lo=0, hi=30.0),
                 node.number("phase_trim_s", 0.0, lo=0, hi=3600.0),
                 node.number("lead_learn_s", 0.0, lo=0, hi=3600.0))
    node.done()
    return t


def _band(node: _Node, key: str, default: tuple[float, float] | None) -> tuple[float, float] | None:
    """An airspeed band ``[min, max]`` in m/s, or ``default`` where it is left out."""
    if not node.has(key):
        node.used.add(key)
        return default
    raw = node.raw(key)
    if (not isinstance(raw, list) or len(raw) != 2
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v) for v in raw)):
        raise node.error(key, f"expected [min, max] in m/s, got {_short(raw)}")
    lo, hi = float(raw[0]), float(raw[1])
    if not 0 < lo < hi <= 200.0:
        raise node.error(key, f"expected 0 < min < max <= 200 m/s, got [{lo:g}, {hi:g}]")
    return lo, hi


def _clock(root: _Node) -> tuple[float, float, float]:
    """(duration_s, step_s, window_s), the step small enough and the ticks few enough to fit."""
    duration = root.number("duration_s", lo=0, lo_open=True)
    step = root.number("step_s", 0.01, lo=0, lo_open=True, hi=1.0)
    if step > duration:
        raise root.error("step_s", f"expected at most duration_s ({duration:g}), got {step:g}")
    if duration / step > MAX_TICKS:
        raise root.error("duration_s", f"{duration:g} s at step_s {step:g} is {duration / step:.3g} ticks; "
                         f"at most {MAX_TICKS:,} fit in memory (a longer step or a shorter mission)")
    window = root.number("window_s", min(10.0, duration), lo=step, hi=duration)
    return duration, step, window


def _spawn(node: _Node | None) -> Spawn | None:
    if node is None:
        return None
    lo_r = node.number("min_range_m", 20.0, lo=0)
    hi_r = node.number("max_range_m", 60.0, lo=lo_r, lo_open=True)
    spacing = node.number("min_spacing_m", 15.0, lo=0)
    spawn = Spawn(node.integer("seed", 0, lo=0, hi=2**32 - 1), lo_r, hi_r, spacing)
    node.done()
    return spawn


def _gains(node: _Node) -> Gains:
    gains = Gains(node.number("k1", 1.0, lo=0, lo_open=True), node.number("k2", 5.0, lo=0, lo_open=True))
    node.done()
    return gains


def _tolerances(node: _Node) -> Tolerances:
    d = Tolerances()
    tolerances = Tolerances(node.number("range_m", d.range_m, lo=0, lo_open=True),
                            node.number("angle_deg", d.angle_deg, lo=0, lo_open=True),
                            node.number("distance_m", d.distance_m, lo=0, lo_open=True))
    node.done()
    return tolerances


def _home(node: _Node) -> Home:
    home = Home(node.number("lat_deg", lo=-89, hi=89), node.number("lon_deg", lo=-180, hi=180),
                node.number("alt_m", 0.0))
    node.done()
    return home


def _links(node: _Node | None, targets: tuple[Target, ...], vehicles: tuple[Vehicle, ...]) -> dict[int, str]:
    """sysid -> connection string, keyed in the file by vehicle id, 'target' (the first) or a target's name."""
    links: dict[int, str] = {}
    if node is None:
        return links
    by_name = {"target": targets[0].sysid, **{t.name: t.sysid for t in targets}}
    for key in list(node.data):
        name = key
        sysid: int = by_name.get(key, 0) if isinstance(key, str) else key
        if not isinstance(key, str) and (isinstance(key, bool) or not isinstance(key, int)
                                         or key not in {v.id for v in vehicles}):
            raise node.error(str(key), "expected a vehicle id, 'target' or a target's name as the key")
        if isinstance(key, str) and key not in by_name:
            raise node.error(key, f"expected a vehicle id, 'target' or a target's name ({', '.join(by_name)})")
        conn = node.string(name)
        if not known_kind(conn):
            raise node.error(str(key), f"expected a connection string ({EXPECTED}), got {conn!r}")
        links[sysid] = conn
    node.done()
    return links


def _id_list(node: _Node, key: str, ids: dict[int, Vehicle]) -> frozenset[int]:
    """An optional list of vehicle ids."""
    raw = node.raw(key, [])
    if not isinstance(raw, list) or any(isinstance(i, bool) or not isinstance(i, int) or i not in ids for i in raw):
        raise node.error(key, f"expected a list of vehicle ids (of {sorted(ids)}), got {raw!r}")
    return frozenset(raw)


def _default_telemetry(root: _Node, step_s: float) -> tuple[Telemetry, Telemetry | None]:
    """The rates a telemetry block starts from, and those of a PX4 vehicle where they differ:
    ``telemetry_hz`` for the three streams, with setpoints at the control rate, as before the radio
    default; without it, the radio default of the mission's range law (none faster than the control
    rate), PX4's only where the mission has no telemetry block of its own. The law is read ahead,
    raw: the tracking section is checked later, in its turn."""
    if root.has("telemetry_hz"):
        hz = root.number("telemetry_hz", 20.0, lo=0.1, hi=200.0)
        return Telemetry(hz, hz, hz, 1.0 / step_s), None
    tracking = root.data.get("tracking")
    standoff = isinstance(tracking, dict) and tracking.get("law") == "standoff"
    fastest = 1.0 / step_s

    def capped(r: Telemetry) -> Telemetry:
        return Telemetry(min(r.position_hz, fastest), min(r.attitude_hz, fastest), min(r.airspeed_hz, fastest),
                         min(r.setpoint_hz, fastest), r.wind_hz)
    if standoff:
        px4 = None if root.has("telemetry") else capped(RADIO_TELEMETRY_STANDOFF_PX4)
        return capped(RADIO_TELEMETRY_STANDOFF), px4
    return capped(RADIO_TELEMETRY), None


def _telemetry(node: _Node, default: Telemetry) -> Telemetry:
    """A telemetry block: each rate in Hz, defaulting to ``default``'s."""
    rates = Telemetry(*(node.number(name, getattr(default, name), lo=0.1, hi=200.0)
                        for name in ("position_hz", "attitude_hz", "airspeed_hz", "setpoint_hz", "wind_hz")))
    node.done()
    return rates


def _vehicles(root: _Node, orbit_rate: float | None, has_spawn: bool, telemetry: Telemetry,
              band: tuple[float, float] | None, px4_telemetry: Telemetry | None = None) -> tuple[Vehicle, ...]:
    out: list[Vehicle] = []
    ids: set[int] = set()
    listed = root.items("vehicles")
    if len(listed) > MAX_VEHICLES:
        raise root.error("vehicles", f"{len(listed)} vehicles; at most {MAX_VEHICLES:,}")
    for path, item in listed:
        node = _Node(root.source, path, item)
        vid = node.integer("id", lo=1, hi=1_000_000)  # `run` needs a system id 1..254: this or sysid
        if vid in ids:
            raise node.error("id", f"{vid} is used by another vehicle; ids must be unique")
        ids.add(vid)
        out.append(_vehicle(node, vid, orbit_rate, has_spawn, telemetry, band, px4_telemetry))
        node.done()
    _check_orbit_rates(root, out, orbit_rate)
    return tuple(out)


def _vehicle(node: _Node, vid: int, orbit_rate: float | None, has_spawn: bool, telemetry: Telemetry,
             band: tuple[float, float] | None, px4_telemetry: Telemetry | None = None) -> Vehicle:
    """One vehicle's fields after its id; its orbit must be flyable inside its roll limit.
    ``px4_telemetry``: the radio default of a vehicle whose airframe says px4, where it differs."""
    orbit = node.number("orbit_m", lo=0, lo_open=True)
    airspeed = _airspeed(node, orbit, orbit_rate)
    roll_limit = node.number("roll_limit_deg", 45.0, lo=1, hi=89.5)
    start = _start(node, has_spawn)
    airframe = _airframe(node.child("airframe", {}))
    needed = math.degrees(math.atan(airspeed**2 / (G_MPS2 * orbit * airframe.turn_efficiency)))
    if needed >= roll_limit:
        raise node.error("orbit_m", f"a {orbit:g} m orbit at {airspeed:g} m/s needs {needed:.1f} deg "
                         f"of bank (turn efficiency {airframe.turn_efficiency:g}), more than "
                         f"roll_limit_deg {roll_limit:g}")
    band = _band(node, "airspeed_band_mps", band)
    if band is not None and not band[0] <= airspeed <= band[1]:
        raise node.error("airspeed_band_mps", f"[{band[0]:g}, {band[1]:g}] m/s does not hold the vehicle's "
                         f"own airspeed {airspeed:g} m/s")
    return Vehicle(vid, orbit, airspeed, roll_limit, node.number("altitude_m", 100.0), start,
                   node.choice("profile", PROFILES, "attitude"), airframe,
                   _telemetry(node.child("telemetry", {}),
                              px4_telemetry if px4_telemetry and airframe.autopilot == "px4" else telemetry), band,
                   node.integer("sysid", None, lo=1, hi=254) if node.has("sysid") else None)


def _airspeed(node: _Node, orbit: float, orbit_rate: float | None) -> float:
    """As given, or from the mission's orbit rate by eq. (10): V = (V/rho) rho."""
    if node.has("airspeed_mps"):
        return node.number("airspeed_mps", lo=0, lo_open=True)
    if orbit_rate is not None:
        node.used.add("airspeed_mps")
        return orbit_rate * orbit
    raise node.error("airspeed_mps", "missing; give it, or orbit_rate_rps at the top "
                     "level to derive every airspeed from eq. (10)")


def _start(node: _Node, has_spawn: bool) -> Pose | None:
    """The given start pose; None (drawn from the spawn section) only if there is one."""
    start_node = node.optional_child("start")
    if start_node is None:
        if not has_spawn:
            raise node.error("start", "missing; give a start {x_m, y_m, heading_deg} or a "
                             "top-level spawn section")
        return None
    start = Pose(start_node.number("x_m"), start_node.number("y_m"),
                 start_node.number("heading_deg", lo=-360, hi=360))
    start_node.done()
    return start


def _airframe(af: _Node) -> Airframe:
    airframe = Airframe(af.number("roll_tau_s", 0.2, lo=0.0, hi=5.0),
                        af.number("roll_rate_max_dps", 120.0, lo=1.0, hi=3600.0),
                        af.number("loop_rate_hz", 50.0, lo=50.0, hi=400.0),
                        af.number("trim_throttle_pct", 45.0, lo=1.0, hi=100.0),
                        af.choice("autopilot", AUTOPILOTS, "ardupilot"),
                        af.number("turn_efficiency", 1.0, lo=0.2, hi=1.0),
                        af.number("eas2tas", 1.0, lo=0.5, hi=2.0),
                        af.number("airspeed_tau_s", 2.0, lo=0.0, hi=30.0))
    af.done()
    return airframe


def _targets(root: _Node, duration: float, vehicles: tuple[Vehicle, ...]) -> tuple[Target, ...]:
    """``target:`` (one) or ``targets:`` (several, each named), every one slower than the vehicles
    and a MAVLink system of its own."""
    if root.has("targets") and root.has("target"):
        raise root.error("targets", "give target (one) or targets (several), not both")
    found: tuple[Target, ...]
    if not root.has("targets"):
        found = (_target(root.child("target"), duration),)
        paths = ["target"]
    else:
        listed = root.items("targets")
        found = tuple(_target(_Node(root.source, path, item), duration, named=True) for path, item in listed)
        paths = [path for path, _ in listed]
    ids = {v.id for v in vehicles}
    seen: dict[int, str] = {}
    for t, path in zip(found, paths):
        _check_target_slower(root.source, path, t, vehicles)
        if t.sysid in ids:
            raise MissionError(root.source, f"{path}.sysid", f"{t.sysid} is also a vehicle id; MAVLink systems need their own ids")
        if t.sysid in seen:
            raise MissionError(root.source, f"{path}.sysid", f"{t.sysid} is also target {seen[t.sysid]}'s; each target is a system of its own")
        seen[t.sysid] = t.name
    if len({t.name for t in found}) != len(found):
        raise root.error("targets", "target names must be unique")
    return found


def _target(node: _Node, duration: float, named: bool = False) -> Target:
    start = node.child("start", {"x_m": 0.0, "y_m": 0.0})
    x0, y0 = start.number("x_m"), start.number("y_m")
    start.done()
    segments = []
    for i, (path, item) in enumerate(node.items("motion")):
        seg = _Node(node.source, path, item)
        heading = seg.optional_number("heading_deg", lo=-360, hi=360)
        if i == 0 and heading is None:
            raise seg.error("heading_deg", "missing; the first segment needs a heading")
        segments.append(Segment(seg.number("duration_s", lo=0, lo_open=True),
                                seg.number("speed_mps", lo=0), heading,
                                seg.number("turn_rate_dps", 0.0, lo=-90, hi=90)))
        seg.done()
    meas = node.child("measurement", {})
    measurement = Measurement(meas.number("rate_hz", 10.0, lo=0.01, hi=1000),
                              meas.number("noise_m", 0.0, lo=0),
                              meas.number("dropout", 0.0, lo=0, hi=0.9))
    meas.done()
    accel = node.number("accel_noise_mps2", 0.5, lo=0, lo_open=True, hi=100.0)
    sysid = node.integer("sysid", 200, lo=1, hi=254)
    lost_after = node.number("lost_after_s", 10.0, lo=0, lo_open=True)
    name = node.string("name") if named else "target"
    on_lost = node.choice("on_lost", TARGET_LOST_RULES, "join") if named else "join"
    model = node.choice("model", TARGET_MODELS, "velocity")
    node.done()
    return Target(sysid, x0, y0, tuple(segments), measurement, accel, lost_after, name, on_lost, model)


def _avoidance(node: _Node) -> Avoidance:
    enabled = node.boolean("enabled", True)
    d_min = node.number("d_min_m", 7.0, lo=0, lo_open=True)
    variant = node.choice("variant", VARIANTS_AVOIDANCE, "paper")
    out = Avoidance(enabled, variant, d_min, node.number("detect_m", 1.5 * d_min, lo=d_min),
                    node.number("gain", 1.0, lo=0, lo_open=True),
                    node.number("max_rps", 3.0, lo=0, lo_open=True),
                    node.choice("filter", AVOIDANCE_FILTERS, "none"),
                    node.number("barrier_rate_ps", 10.0, lo=0, lo_open=True, hi=100.0),
                    node.number("filter_radius_m", 3.0 * d_min, lo=d_min),
                    node.optional_number("vertical_separation_m", lo=0, lo_open=True))
    node.done()
    return out
