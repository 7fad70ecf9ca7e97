"""Mission files: YAML parsed once into frozen, typed dataclasses.

Every later layer works on :class:`Mission`, never on raw dicts. Every error is a
:class:`MissionError` naming the file, the field and what was expected, e.g.
``missions/x.yaml: formation.layers[1].members[2]: 7 is not a vehicle id``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args

import numpy as np
import yaml

from .chain_angle import intended_angle_for_beta0
from .connections import EXPECTED, known_kind
from .model import G_MPS2

# Closed sets of names read from mission files. Literal, not Enum: the values live in frozen
# dataclasses and are compared as plain strings throughout; mypy checks every comparison.
LawName = Literal["all_to_all", "ring", "cyclic", "chain_angle", "chain_distance"]
Variant = Literal["paper", "phase"]             # a chain_angle layer's formation term
Order = Literal["angular", "listed"]            # how a layer's members are put front to back
AvoidanceVariant = Literal["paper", "orbit"]
AvoidanceFilter = Literal["none", "safety"]     # "safety": the barrier filter on (19), laws/safety.py
Profile = Literal["attitude", "heading"]        # how `run` steers a vehicle
Autopilot = Literal["ardupilot", "px4"]         # what the SITL shim emulates on a vehicle (airframe.autopilot)
PhaseStart = Literal["at", "settled"]
TargetLostRule = Literal["join", "loiter"]      # a target gone silent: its group joins the nearest other, or holds
# the range law: the paper's (5), or standoff tracking in the target's frame with wind and
# target motion fed forward (laws/standoff.py)
TrackingLaw = Literal["paper", "standoff"]
TargetModel = Literal["velocity", "acceleration"]  # the target filter: constant velocity, or manoeuvring

LAWS: dict[LawName, str] = {
    "all_to_all": "(13) balanced circular, all-to-all",
    "ring": "(14) balanced circular, ring",
    "cyclic": "(15) balanced circular, cyclic pursuit",
    "chain_angle": "(7)/(17) uniform spacing by separation angle, chain",
    "chain_distance": "(6)/(16) uniform spacing by separation distance, chain",
}
LAW_NAMES: tuple[LawName, ...] = get_args(LawName)
BALANCED_LAWS: tuple[LawName, ...] = ("all_to_all", "ring", "cyclic")
CHAIN_LAWS: tuple[LawName, ...] = ("chain_angle", "chain_distance")
VARIANTS: tuple[Variant, ...] = get_args(Variant)
ORDERS: tuple[Order, ...] = get_args(Order)
VARIANTS_AVOIDANCE: tuple[AvoidanceVariant, ...] = get_args(AvoidanceVariant)
AVOIDANCE_FILTERS: tuple[AvoidanceFilter, ...] = get_args(AvoidanceFilter)
PROFILES: tuple[Profile, ...] = get_args(Profile)
AUTOPILOTS: tuple[Autopilot, ...] = get_args(Autopilot)
TARGET_LOST_RULES: tuple[TargetLostRule, ...] = get_args(TargetLostRule)
TRACKING_LAWS: tuple[TrackingLaw, ...] = get_args(TrackingLaw)
TARGET_MODELS: tuple[TargetModel, ...] = get_args(TargetModel)
MAX_WIND_MPS = 60.0             # no small fixed-wing flies in more; a typo of 800 is caught here
AIRSPEED_MARGIN_MPS = 2.0       # check: less margin than this between drift and slowest airspeed is a warning

# Limits that keep every later step finite and within memory (issue: bad input never ends
# in a traceback, a hang or an out-of-memory)
MAX_FILE_BYTES = 1 << 20        # a mission is a few kB; a 10 MB file is not one
MAX_MAGNITUDE = 1e9             # no quantity here is larger (m, s, Hz, gains): squares stay finite
MAX_TICKS = 2_000_000           # duration_s / step_s: about 200 MB of simulation arrays
MAX_VEHICLES = 10_000           # simulate; `run` allows 250 (MAVLink system ids)


class MissionError(ValueError):
    """A mission file problem: ``file: field: what was expected``."""

    def __init__(self, source: str, field_path: str, message: str):
        self.source, self.field_path, self.message = source, field_path, message
        where = f"{field_path}: " if field_path else ""
        super().__init__(f"{source}: {where}{message}")


@dataclass(frozen=True)
class Pose:
    x_m: float
    y_m: float
    heading_deg: float


@dataclass(frozen=True)
class Airframe:
    """How the SITL shim flies this vehicle (the controller reads the real values as parameters)."""
    roll_tau_s: float = 0.2          # bank lag (RLL2SRV_TCONST)
    roll_rate_max_dps: float = 120.0  # fastest roll (SHIM_ROLL_RATE)
    loop_rate_hz: float = 50.0       # the autopilot's main loop (SCHED_LOOP_RATE): the shim's step
    trim_throttle_pct: float = 45.0  # TRIM_THROTTLE: low for an airframe with thrust to spare in steep turns
    autopilot: Autopilot = "ardupilot"  # what the shim runs on it: ardupilot (GUIDED) or px4 (OFFBOARD)
    # the share of a coordinated turn's rate g tan(phi) / V the airframe achieves at a bank:
    # ArduPilot's SITL `plane` model turns at 0.69 of it (measured: 0.2 rad/s at 20 m/s took
    # 30.7 deg of bank, not 22). The controller banks 1/efficiency harder; the shim flies it.
    turn_efficiency: float = 1.0
    # for the shim only: true over indicated airspeed where it flies (ArduPilot's SITL plane
    # holding 20 m/s indicated at 700 m made 21.4 m/s over still ground: 1.07)
    eas2tas: float = 1.0
    # simulate only: how fast the airspeed follows a command (a first-order lag; TECS is slower)
    airspeed_tau_s: float = 2.0


@dataclass(frozen=True)
class Telemetry:
    """What `run` asks one vehicle to send and how often it sends it setpoints, in Hz.

    Apart from the control step: a shared radio has a budget (a SiK pair carries about
    6-7 kB/s both ways), and ArduPlane refuses a message interval under 1.25 main-loop
    periods (GCS_MAVLINK::set_message_interval).
    """
    position_hz: float = 20.0   # GLOBAL_POSITION_INT: position, velocity, altitude
    attitude_hz: float = 20.0   # ATTITUDE: the turn rate the bank loop feeds back
    airspeed_hz: float = 20.0   # VFR_HUD: the airspeed the thrust loop holds
    setpoint_hz: float = 20.0   # SET_ATTITUDE_TARGET (the heading profile sends at its own 4 Hz)


@dataclass(frozen=True)
class Vehicle:
    id: int
    orbit_m: float
    airspeed_mps: float
    roll_limit_deg: float
    altitude_m: float
    start: Pose | None
    profile: Profile = "attitude"  # how `run` steers it: SET_ATTITUDE_TARGET or GUIDED_CHANGE_HEADING
    airframe: Airframe = Airframe()
    telemetry: Telemetry = Telemetry()
    # the airspeeds the formation may command (m/s, true), None: airspeed held at airspeed_mps
    airspeed_band_mps: tuple[float, float] | None = None

    @property
    def slowest_mps(self) -> float:
        return self.airspeed_band_mps[0] if self.airspeed_band_mps else self.airspeed_mps

    @property
    def fastest_mps(self) -> float:
        return self.airspeed_band_mps[1] if self.airspeed_band_mps else self.airspeed_mps


@dataclass(frozen=True)
class Wind:
    """The air's motion over the ground: steady east/north plus gusts, a first-order
    Gauss-Markov process per axis (standard deviation ``gust_sd_mps``, correlation time
    ``gust_tau_s``) drawn from ``seed``. The direction the air moves *to*: east 5 is a
    westerly wind (ArduPilot's SIM_WIND_DIR 270)."""
    east_mps: float = 0.0
    north_mps: float = 0.0
    gust_sd_mps: float = 0.0
    gust_tau_s: float = 5.0
    seed: int = 0

    @property
    def calm(self) -> bool:
        return self.east_mps == 0.0 and self.north_mps == 0.0 and self.gust_sd_mps == 0.0

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.east_mps, self.north_mps)


@dataclass(frozen=True)
class Tracking:
    """Which range law flies, and how the formation acts on airspeed where a band is given.

    ``phase_gain``: the formation term u_c (rad/s), times this, is added to the vehicle's
    rate around the target when it flies by airspeed (laws/standoff.py)."""
    law: TrackingLaw = "paper"
    phase_gain: float = 1.0
    airspeed_tau_s: float = 2.0  # the autopilot's airspeed response: the command leads by it


@dataclass(frozen=True)
class Spawn:
    """Random starts: uniform in an annulus around the target, random heading,
    no two vehicles closer than ``min_spacing_m``."""
    seed: int
    min_range_m: float
    max_range_m: float
    min_spacing_m: float


@dataclass(frozen=True)
class Segment:
    """Target motion at constant speed and turn rate; a heading restarts it."""
    duration_s: float
    speed_mps: float
    heading_deg: float | None
    turn_rate_dps: float


@dataclass(frozen=True)
class Measurement:
    rate_hz: float
    noise_m: float
    dropout: float


@dataclass(frozen=True)
class Home:
    """Where the local frame's origin is on Earth (x east, y north from here)."""
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Target:
    sysid: int  # the MAVLink system that reports the target's position
    start_x_m: float
    start_y_m: float
    segments: tuple[Segment, ...]
    measurement: Measurement
    accel_noise_mps2: float  # estimator's process noise: how hard the target may manoeuvre
    lost_after_s: float = 10.0  # `run`: how long the estimate is flown on without a report; then the safe action
    name: str = "target"
    # with several targets, what its group does once it is lost: "join" the nearest target
    # still reporting (same orbits), or "loiter" about its last estimate, held still
    on_lost: TargetLostRule = "join"
    model: TargetModel = "velocity"  # the estimator: constant velocity (the paper's), or with acceleration


@dataclass(frozen=True)
class Gains:
    k1: float
    k2: float


@dataclass(frozen=True)
class Layer:
    name: str
    law: LawName
    members: tuple[int, ...]
    order: Order
    virtual_agents: bool
    variant: Variant
    kappa: float
    kv: float
    cv: float
    separation_m: float | None
    separation_deg: float | None
    beta0_deg: float | None
    target: int = 0  # index into Mission.targets: the target this layer's members track


@dataclass(frozen=True)
class Phase:
    """One formation of a mission that changes in flight: its layers and orbits, and when it starts.

    ``start`` "at": at ``at_s`` of mission time; "settled": once the phase before has held
    every tolerance for ``settled_for_s`` (or, if it never does, ``timeout_s`` after it began).
    The switch is blended over ``transition_s`` (see lifecycle.py).
    """
    name: str
    layers: tuple[Layer, ...]
    orbits_m: tuple[tuple[int, float], ...]  # (vehicle id, orbit) changed by this phase
    start: PhaseStart = "at"
    at_s: float = 0.0
    settled_for_s: float = 10.0
    timeout_s: float | None = None
    transition_s: float = 5.0


@dataclass(frozen=True)
class Avoidance:
    enabled: bool
    variant: AvoidanceVariant  # "paper": eq. (18); "orbit": (18) plus an along-track part
    d_min_m: float
    detect_m: float
    gain: float
    max_rps: float
    filter: AvoidanceFilter = "none"  # "safety": a barrier on every close pair's distance (laws/safety.py)
    barrier_rate_ps: float = 10.0     # the barrier's rate a: h'' + 2 a h' + a^2 h >= 0
    filter_radius_m: float = 21.0     # pairs closer than this get a barrier row
    vertical_separation_m: float | None = None  # altitude layering: bands more than this apart never conflict


@dataclass(frozen=True)
class Tolerances:
    range_m: float = 1.0      # the defaults of a mission without `tolerances:`
    angle_deg: float = 5.0
    distance_m: float = 1.0


@dataclass(frozen=True)
class Mission:
    name: str
    source: str
    duration_s: float
    step_s: float
    window_s: float
    vehicles: tuple[Vehicle, ...]
    spawn: Spawn | None
    target: Target
    gains: Gains
    layers: tuple[Layer, ...]
    avoidance: Avoidance
    tolerances: Tolerances
    engage_within_m: float  # formation engages once every range error is this small
    home: Home
    links: dict[int, str] = field(default_factory=dict)  # sysid -> connection string, for `run` without --connect
    may_lose: frozenset[int] = frozenset()  # vehicles whose loss does not fail the verdict
    engage_min_separation_m: float = 10.0   # `run` refuses to engage vehicles closer than this (3D)
    # a neighbour whose reports stopped is carried along its orbit this long, then dropped
    # from its seekers' terms (0: dropped after 1.5 s, carried along its arc till then)
    predict_neighbours_s: float = 10.0
    phases: tuple[Phase, ...] = ()  # empty: one formation, ``layers``, from start to end
    targets: tuple[Target, ...] = ()  # every target, ``target`` first (parse_mission fills it)
    wind: Wind = Wind()
    tracking: Tracking = Tracking()
    warnings: tuple[str, ...] = ()  # what `check` says of a mission that is flyable but thin on margin

    @property
    def all_targets(self) -> tuple[Target, ...]:
        return self.targets or (self.target,)

    def target_of(self) -> tuple[int, ...]:
        """Each vehicle's target (an index into ``all_targets``) as the layers flown now say:
        a vehicle in no layer tracks the first."""
        of = {m: layer.target for layer in self.layers for m in layer.members}
        return tuple(of.get(vid, 0) for vid in self.vehicle_ids)

    @property
    def vehicle_ids(self) -> tuple[int, ...]:
        return tuple(v.id for v in self.vehicles)

    def with_still_target(self) -> "Mission":
        """The same mission with the target parked at its start (for exact checks)."""
        still = tuple(replace(s, speed_mps=0.0, turn_rate_dps=0.0) for s in self.target.segments)
        return replace(self, target=replace(self.target, segments=still))

    def in_phase(self, k: int) -> "Mission":
        """The mission as phase ``k`` flies it: its layers, and its vehicles on its orbits."""
        if not self.phases:
            return self
        ph = self.phases[k]
        orbits = dict(ph.orbits_m)
        vehicles = tuple(replace(v, orbit_m=orbits.get(v.id, v.orbit_m)) for v in self.vehicles)
        return replace(self, layers=ph.layers, vehicles=vehicles)

    def with_seed(self, seed: int) -> "Mission":
        """Random starts for every vehicle from ``seed`` (needs a spawn section)."""
        spawn = self.spawn or Spawn(seed, 20.0, 60.0, 15.0)
        vehicles = tuple(replace(v, start=None) for v in self.vehicles)
        return replace(self, spawn=replace(spawn, seed=seed), vehicles=vehicles)


_Name = TypeVar("_Name", bound=str)


class _Node:
    """A view of one mapping in the YAML, knowing its path for error messages."""

    def __init__(self, source: str, path: str, data: Any):
        self.source, self.path = source, path
        if not isinstance(data, dict):
            raise MissionError(source, path, f"expected a mapping, got {_kind(data)}")
        self.data = data
        self.used: set[str] = set()

    def _field(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, message: str) -> MissionError:
        return MissionError(self.source, self._field(key), message)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            if default is ...:
                raise self.error(key, "missing; this field is required")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
        value = self.raw(key, default)
        if isinstance(value, str) and _EXPONENT.match(value):
            value = float(value)  # YAML 1.1 reads 3e6 as text; YAML 1.2 and people read a number
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
            raise self.error(key, f"expected a number, got {_short(value)}")
        if abs(value) > MAX_MAGNITUDE:
            raise self.error(key, f"expected a number of at most {MAX_MAGNITUDE:g} in size, got {_short(value)}")
        if lo is not None and (value < lo or (lo_open and value == lo)):
            raise self.error(key, f"expected a number {'>' if lo_open else '>='} {lo:g}, got {_short(value)}")
        if hi is not None and value > hi:
            raise self.error(key, f"expected a number <= {hi:g}, got {_short(value)}")
        return float(value)

    def optional_number(self, key: str, *, lo: float | None = None, hi: float | None = None,
                        lo_open: bool = False) -> float | None:
        """A number that may be left out (None), checked like :meth:`number` when given."""
        if not self.has(key):
            self.used.add(key)
            return None
        return self.number(key, lo=lo, hi=hi, lo_open=lo_open)

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None, hi: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected a whole number, got {_short(value)}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(key, f"expected a whole number from {lo} to {hi}, got {value}")
        return value

    def choice(self, key: str, choices: tuple[_Name, ...], default: Any = ...) -> _Name:
        """One of ``choices``, returned as the choice itself (typed as the Literal it comes from)."""
        value = self.raw(key, default)
        for name in choices:
            if isinstance(value, str) and value == name:
                return name
        raise self.error(key, f"expected one of {', '.join(choices)}, got {_short(value)}")

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_short(value)}")
        return value

    def string(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str) or not value or len(value) > 200 or "\n" in value:
            raise self.error(key, f"expected a non-empty string on one line, got {_short(value)}")
        return value

    def child(self, key: str, default: Any = ...) -> "_Node":
        """A section: required, or ``default`` (a mapping) when left out."""
        return _Node(self.source, self._field(key), self.raw(key, default))

    def optional_child(self, key: str) -> "_Node | None":
        """A section that may be left out (None)."""
        value = self.raw(key, None)
        return None if value is None else _Node(self.source, self._field(key), value)

    def items(self, key: str, default: Any = ...) -> list[tuple[str, Any]]:
        value = self.raw(key, default)
        if not isinstance(value, list) or not value:
            raise self.error(key, f"expected a non-empty list, got {_kind(value)}")
        return [(f"{self._field(key)}[{i}]", item) for i, item in enumerate(value)]

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise self.error(unknown[0], f"unknown field; expected one of {', '.join(sorted(self.used))}")


def _kind(value: Any) -> str:
    return {dict: "a mapping", list: "a list", str: "a string", type(None): "nothing"}.get(
        type(value), _short(value))


def _short(value: Any, limit: int = 40) -> str:
    """``repr`` on one line, cut short: a 400-digit number or a 1 MB string fits an error line."""
    text = repr(value)
    text = text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"
    return text.replace("\n", "\\n")


_EXPONENT = re.compile(r"^[-+]?[0-9]+[eE][-+]?[0-9]+$")


def _finite(value: float) -> bool:
    """Finite as a float: a 400-digit integer is not (float() overflows)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


class _UniqueKeyLoader(yaml.SafeLoader):
    """safe_load, but a key given twice in one mapping is an error, not the last one winning."""


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode,
                                deep: bool = False) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:  # a list or mapping as a key
            raise yaml.constructor.ConstructorError(None, None, f"unhashable key {_short(key)}",
                                                    key_node.start_mark) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(None, None, f"key {_short(key)} given twice",
                                                    key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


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
    telemetry = _telemetry(root.child("telemetry", {}), Telemetry(*(
        [root.number("telemetry_hz", min(1.0 / step, 40.0), lo=0.1, hi=200.0)] * 3 + [1.0 / step])))
    spawn = _spawn(root.optional_child("spawn"))
    band = _band(root, "airspeed_band_mps", None)
    vehicles = _vehicles(root, orbit_rate, spawn is not None, telemetry, band)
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
    warnings = _check_drift(root, wind, targets, vehicles, tracking)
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
                 node.number("airspeed_tau_s", 2.0, lo=0, hi=30.0))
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


def worst_drift_mps(wind: Wind, targets: tuple[Target, ...]) -> float:
    """The largest drift |w - v_t| the mission can meet: wind (with 3 sd of gusts) plus the fastest target."""
    fastest = max(seg.speed_mps for t in targets for seg in t.segments)
    return wind.speed_mps + 3.0 * wind.gust_sd_mps + fastest


def _check_drift(root: _Node, wind: Wind, targets: tuple[Target, ...], vehicles: tuple[Vehicle, ...],
                 tracking: Tracking) -> list[str]:
    """Feasibility up front: every vehicle's slowest airspeed above the worst drift, and its orbit
    flyable inside its roll limit at the worst ground speed; warnings where the margin is thin."""
    drift = worst_drift_mps(wind, targets)
    warnings: list[str] = []
    for i, v in enumerate(vehicles):
        where = f"vehicles[{i}].airspeed_band_mps" if v.airspeed_band_mps else f"vehicles[{i}].airspeed_mps"
        if drift >= v.slowest_mps:
            raise MissionError(root.source, "wind" if not wind.calm else where,
                               f"wind plus target speed reach {drift:.3g} m/s, not less than vehicle {v.id}'s "
                               f"slowest airspeed {v.slowest_mps:g} m/s: no heading holds an orbit")
        if drift > v.slowest_mps - AIRSPEED_MARGIN_MPS:
            warnings.append(f"vehicle {v.id}: wind plus target speed {drift:.3g} m/s leave less than "
                            f"{AIRSPEED_MARGIN_MPS:g} m/s under its slowest airspeed {v.slowest_mps:g} m/s")
        if drift == 0.0:
            continue
        bank = worst_bank_deg(v, drift, fixed=tracking.law == "paper" or v.airspeed_band_mps is None)
        if bank >= v.roll_limit_deg:
            raise MissionError(root.source, f"vehicles[{i}].roll_limit_deg",
                               f"the {v.orbit_m:g} m orbit needs {bank:.1f} deg of bank at the worst ground speed "
                               f"(drift {drift:.3g} m/s), more than roll_limit_deg {v.roll_limit_deg:g}")
        if bank > v.roll_limit_deg - 5.0:
            warnings.append(f"vehicle {v.id}: the orbit needs {bank:.1f} deg of bank at the worst ground speed, "
                            f"within 5 deg of roll_limit_deg {v.roll_limit_deg:g}")
    return warnings


def worst_bank_deg(v: Vehicle, drift_mps: float, fixed: bool) -> float:
    """The steepest bank a circle of ``v.orbit_m`` about the target needs in a drift of ``drift_mps``.

    On the circle the relative velocity s n must equal V e(psi) + d, and the heading turns at
    psi' = s^2 (s - d.n) / (rho V^2) (the field's turn, WIND.md); the bank is atan(V psi' / (g eff)).
    ``fixed``: airspeed held (s varies with the drift); else s held at V_nominal with V from the band.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, 361)
    along = drift_mps * np.cos(angles)  # d.n over every direction of the circle
    across2 = drift_mps ** 2 - along ** 2
    if fixed:
        airspeed = np.full_like(angles, v.airspeed_mps)
        s = along + np.sqrt(np.maximum(airspeed ** 2 - across2, 0.0))
    else:
        s = np.full_like(angles, v.airspeed_mps)
        lo, hi = v.airspeed_band_mps or (v.airspeed_mps, v.airspeed_mps)
        airspeed = np.clip(np.sqrt(s ** 2 - 2 * s * along + drift_mps ** 2), lo, hi)
        s = along + np.sqrt(np.maximum(airspeed ** 2 - across2, 0.0))
    turn = s ** 2 * (s - along) / (v.orbit_m * airspeed ** 2)
    return float(np.degrees(np.arctan(airspeed * turn / (G_MPS2 * v.airframe.turn_efficiency))).max())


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


def _check_target_slower(source: str, path: str, target: Target, vehicles: tuple[Vehicle, ...]) -> None:
    """The laws assume V >> Vt: every segment slower than the slowest vehicle."""
    slowest = min(vehicles, key=lambda v: v.airspeed_mps)
    for i, seg in enumerate(target.segments):
        if seg.speed_mps >= slowest.airspeed_mps:
            raise MissionError(source, f"{path}.motion[{i}].speed_mps",
                               f"{seg.speed_mps:g} m/s: the target must be slower than every vehicle "
                               f"(vehicle {slowest.id} flies {slowest.airspeed_mps:g} m/s; the laws assume V >> Vt)")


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


def _telemetry(node: _Node, default: Telemetry) -> Telemetry:
    """A telemetry block: each rate in Hz, defaulting to ``default``'s."""
    rates = Telemetry(*(node.number(name, getattr(default, name), lo=0.1, hi=200.0)
                        for name in ("position_hz", "attitude_hz", "airspeed_hz", "setpoint_hz")))
    node.done()
    return rates


def _vehicles(root: _Node, orbit_rate: float | None, has_spawn: bool,
              telemetry: Telemetry, band: tuple[float, float] | None) -> tuple[Vehicle, ...]:
    out: list[Vehicle] = []
    ids: set[int] = set()
    listed = root.items("vehicles")
    if len(listed) > MAX_VEHICLES:
        raise root.error("vehicles", f"{len(listed)} vehicles; at most {MAX_VEHICLES:,}")
    for path, item in listed:
        node = _Node(root.source, path, item)
        vid = node.integer("id", lo=1, hi=1_000_000)  # MAVLink flights need 1..250 (checked there)
        if vid in ids:
            raise node.error("id", f"{vid} is used by another vehicle; ids must be unique")
        ids.add(vid)
        out.append(_vehicle(node, vid, orbit_rate, has_spawn, telemetry, band))
        node.done()
    _check_orbit_rates(root, out, orbit_rate)
    return tuple(out)


def _vehicle(node: _Node, vid: int, orbit_rate: float | None, has_spawn: bool, telemetry: Telemetry,
             band: tuple[float, float] | None) -> Vehicle:
    """One vehicle's fields after its id; its orbit must be flyable inside its roll limit."""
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
                   _telemetry(node.child("telemetry", {}), telemetry), band)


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


def _check_orbit_rates(root: _Node, vehicles: list[Vehicle], orbit_rate: float | None) -> None:
    """Eq. (10): every vehicle at the same V/rho (and at orbit_rate_rps, if given)."""
    rates = [v.airspeed_mps / v.orbit_m for v in vehicles]
    for i, (v, rate) in enumerate(zip(vehicles, rates)):
        if abs(rate - rates[0]) > 1e-6 * rates[0]:
            raise MissionError(root.source, f"vehicles[{i}].airspeed_mps",
                               f"breaks eq. (10) V_i/rho_i = V_j/rho_j: {v.airspeed_mps:g}/{v.orbit_m:g} = "
                               f"{rate:.4f} rad/s but vehicle {vehicles[0].id} has {rates[0]:.4f} rad/s "
                               f"(use {rates[0] * v.orbit_m:.4g} m/s, or omit airspeeds and set orbit_rate_rps)")
    if orbit_rate is not None and abs(rates[0] - orbit_rate) > 1e-6 * orbit_rate:
        raise root.error("orbit_rate_rps", f"is {orbit_rate:g} but the vehicles' V/rho is {rates[0]:.4f}")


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


def _layers(node: _Node, vehicles: dict[int, Vehicle], targets: tuple[str, ...] = ("target",)) -> tuple[Layer, ...]:
    layers: list[Layer] = []
    seeks_in: dict[int, str] = {}  # vehicle id -> the one layer it seeks others in
    tracks: dict[int, tuple[int, str]] = {}  # vehicle id -> (its target, the layer that says so)
    raw = node.raw("layers", [])
    if not isinstance(raw, list):
        raise node.error("layers", f"expected a list, got {_kind(raw)}")
    for i, item in enumerate(raw):
        path = f"{node.path}.layers[{i}]" if node.path else f"layers[{i}]"
        ln = _Node(node.source, path, item)
        layer = _layer(ln, f"layer{i + 1}", layers, seeks_in, vehicles)
        if ln.has("target"):
            layer = replace(layer, target=_target_index(ln, targets))
        _check_one_target(ln, layer, tracks, targets)
        layers.append(layer)
        ln.done()
    if len({l.name for l in layers}) != len(layers):
        raise node.error("layers", "layer names must be unique")
    node.done()
    return tuple(layers)


def _layer(ln: _Node, default_name: str, earlier: list[Layer], seeks_in: dict[int, str],
           vehicles: dict[int, Vehicle]) -> Layer:
    """One layer, checked against the layers before it (a vehicle seeks in one layer only)."""
    lname = ln.string("name", default_name)
    law = ln.choice("law", LAW_NAMES)
    members = _members(ln, vehicles)
    seekers = members if law in BALANCED_LAWS else members[1:]
    for m in seekers:
        if m in seeks_in:
            raise ln.error(f"members[{members.index(m)}]",
                           f"vehicle {m} already follows layer '{seeks_in[m]}'; a vehicle seeks "
                           "others in one layer only (it may lead a chain in another)")
        seeks_in[m] = lname
    if law == "ring" and len(members) < 3:
        raise ln.error("members", "a ring needs at least three members")
    default_order: Order = "angular"
    if law in CHAIN_LAWS and any(members[0] in l.members for l in earlier):
        default_order = "listed"  # a subgroup keeps its leader at its head
    order = ln.choice("order", ORDERS, default_order)
    variant = ln.choice("variant", VARIANTS, "paper")
    sep_m, sep_deg, beta0_deg = _setpoints(ln, law, variant, seekers, vehicles)
    virtual = ln.boolean("virtual_agents", True)
    if law == "chain_angle" and beta0_deg is not None and not virtual:
        _check_beta0_reachable(ln, beta0_deg, sorted({vehicles[m].orbit_m for m in members}))
    return Layer(lname, law, members, order, virtual, variant,
                 ln.number("kappa", 1.0, lo=0, lo_open=True),
                 ln.number("kv", 1.0, lo=0, lo_open=True),
                 ln.number("cv", 2.0, lo=1, lo_open=True),
                 sep_m, sep_deg, beta0_deg)


def _target_index(ln: _Node, targets: tuple[str, ...]) -> int:
    name = ln.string("target")
    if name not in targets:
        raise ln.error("target", f"{name!r} is not a target (targets: {', '.join(targets)})")
    return targets.index(name)


def _check_one_target(ln: _Node, layer: Layer, tracks: dict[int, tuple[int, str]], targets: tuple[str, ...]) -> None:
    """A vehicle tracks one target: every layer it is in names the same one."""
    ln.used.add("target")
    for m in layer.members:
        k, where = tracks.setdefault(m, (layer.target, layer.name))
        if k != layer.target:
            raise ln.error("target", f"vehicle {m} tracks {targets[k]} in layer '{where}'; a vehicle tracks "
                           "one target, so its layers must name the same one")


def _members(ln: _Node, vehicles: dict[int, Vehicle]) -> tuple[int, ...]:
    """At least two distinct vehicle ids, front to back."""
    members_raw = ln.raw("members")
    if not isinstance(members_raw, list) or len(members_raw) < 2:
        raise ln.error("members", f"expected a list of at least two vehicle ids, got {_short(members_raw)}")
    listed: set[int] = set()
    for k, m in enumerate(members_raw):
        if isinstance(m, bool) or not isinstance(m, int) or m not in vehicles:
            raise ln.error(f"members[{k}]", f"{_short(m)} is not a vehicle id "
                           f"(vehicles: {', '.join(map(str, vehicles))})")
        if m in listed:
            raise ln.error(f"members[{k}]", f"vehicle {m} is listed twice")
        listed.add(m)
    return tuple(members_raw)


def _setpoints(ln: _Node, law: LawName, variant: Variant, seekers: tuple[int, ...],
               vehicles: dict[int, Vehicle]) -> tuple[float | None, float | None, float | None]:
    """(separation_m, separation_deg, beta0_deg): the ones this law takes, each in its range."""
    sep_m, sep_deg, beta0_deg = (ln.optional_number(k) for k in ("separation_m", "separation_deg", "beta0_deg"))
    given = [k for k, v in (("separation_m", sep_m), ("separation_deg", sep_deg), ("beta0_deg", beta0_deg))
             if v is not None]
    if law in BALANCED_LAWS and given:
        raise ln.error(given[0], f"law {law} spreads members evenly and takes no set-point")
    if law == "chain_distance" and given != ["separation_m"]:
        raise ln.error("separation_m" if not given else given[0],
                       "law chain_distance takes exactly one set-point, separation_m")
    if law == "chain_angle" and len(given) != 1:
        raise ln.error("separation_deg", "law chain_angle takes exactly one of separation_deg, "
                       f"separation_m, beta0_deg (got {', '.join(given) or 'none'})")
    if variant == "phase" and law != "chain_angle":
        raise ln.error("variant", "variant phase exists for law chain_angle only")
    if sep_m is not None:
        if sep_m <= 0:
            raise ln.error("separation_m", f"expected a distance > 0, got {sep_m:g}")
        if law == "chain_angle":
            for m in seekers:
                if sep_m > 2 * vehicles[m].orbit_m:
                    raise ln.error("separation_m", f"{sep_m:g} m is more than the "
                                   f"diameter of vehicle {m}'s {vehicles[m].orbit_m:g} m orbit (eq. (8))")
    if sep_deg is not None and not 0 < sep_deg < 360:
        raise ln.error("separation_deg", f"expected an angle in (0, 360), got {sep_deg:g}: "
                       "0 would put the seeker on its leader")
    if beta0_deg is not None and not 0 <= beta0_deg <= 180:
        raise ln.error("beta0_deg", f"expected an angle in [0, 180], got {beta0_deg:g}")
    return sep_m, sep_deg, beta0_deg


def _check_beta0_reachable(ln: _Node, beta0_deg: float, orbits: list[float]) -> None:
    """Without virtual agents a seeker on another orbit sees its leader at beta0 only for some
    beta0: every pair of orbits the chain may link must have a separation angle for it."""
    for a in orbits:
        for b in orbits:
            if a == b:
                continue
            try:
                intended_angle_for_beta0(math.radians(beta0_deg), a, b)
            except ValueError:
                raise ln.error("beta0_deg", f"{beta0_deg:g} deg cannot be held between the {a:g} m and {b:g} m "
                               "orbits without virtual agents; set virtual_agents: true or another "
                               "beta0_deg") from None


def _phases(root: _Node, vehicles: dict[int, Vehicle], targets: tuple[str, ...]) -> tuple[Phase, ...]:
    """The ``phases`` list: the first flies from the start, each later one starts when it says."""
    out: list[Phase] = []
    for k, (path, item) in enumerate(root.items("phases")):
        out.append(_phase(_Node(root.source, path, item), k, out, vehicles, targets))
    if len({p.name for p in out}) != len(out):
        raise root.error("phases", "phase names must be unique")
    return tuple(out)


def _phase(node: _Node, k: int, earlier: list[Phase], vehicles: dict[int, Vehicle], targets: tuple[str, ...]) -> Phase:
    name = node.string("name", f"phase{k + 1}")
    transition = node.number("transition_s", 5.0, lo=0)
    start_node = node.optional_child("start")
    if k == 0 and start_node is not None:
        raise node.error("start", "the first phase starts with the mission; only later phases take a start")
    start: PhaseStart = "at"
    at_s, settled_for, timeout = 0.0, 10.0, None
    if k > 0:
        if start_node is None:
            raise node.error("start", "missing; expected {at_s: T} or {settled_for_s: S[, timeout_s: T]}")
        start, at_s, settled_for, timeout = _phase_start(start_node, earlier[-1])
    orbits = _phase_orbits(node, k, vehicles)
    own = {vid: replace(v, orbit_m=dict(orbits).get(vid, v.orbit_m)) for vid, v in vehicles.items()}
    _check_phase_rates(node, list(own.values()))
    layers = _layers(node, own, targets)  # checks (and closes) the node
    return Phase(name, layers, orbits, start, at_s, settled_for, timeout, transition)


def _phase_start(node: _Node, before: Phase) -> tuple[PhaseStart, float, float, float | None]:
    """(start, at_s, settled_for_s, timeout_s) of a later phase's ``start`` block."""
    if node.has("at_s") == node.has("settled_for_s"):
        raise node.error("at_s", "expected exactly one of at_s (a time) or settled_for_s (once the "
                         "phase before has held its tolerances this long)")
    if node.has("at_s"):
        at = node.number("at_s", lo=0, lo_open=True)
        if before.start == "at" and at <= before.at_s:
            raise node.error("at_s", f"expected a time after the phase before starts ({before.at_s:g} s), got {at:g}")
        node.done()
        return "at", at, 10.0, None
    settled_for = node.number("settled_for_s", lo=0, lo_open=True)
    timeout = node.optional_number("timeout_s", lo=0, lo_open=True)
    node.done()
    return "settled", 0.0, settled_for, timeout


def _phase_orbits(node: _Node, k: int, vehicles: dict[int, Vehicle]) -> tuple[tuple[int, float], ...]:
    """A phase's changed orbits, ``orbits_m: {id: metres}``, each flyable inside its vehicle's roll limit."""
    raw = node.raw("orbits_m", {})
    if not isinstance(raw, dict):
        raise node.error("orbits_m", f"expected a mapping of vehicle id to orbit radius, got {_kind(raw)}")
    if raw and k == 0:
        raise node.error("orbits_m", "the first phase flies the vehicles' own orbit_m; change orbits in later phases")
    out = []
    for vid, orbit in raw.items():
        if isinstance(vid, bool) or vid not in vehicles:
            raise node.error(f"orbits_m.{vid}", f"{_short(vid)} is not a vehicle id")
        if isinstance(orbit, bool) or not isinstance(orbit, (int, float)) or not _finite(orbit) or orbit <= 0:
            raise node.error(f"orbits_m.{vid}", f"expected an orbit radius > 0 in metres, got {_short(orbit)}")
        v = vehicles[vid]
        needed = math.degrees(math.atan(v.airspeed_mps**2 / (G_MPS2 * orbit * v.airframe.turn_efficiency)))
        if needed >= v.roll_limit_deg:
            raise node.error(f"orbits_m.{vid}", f"a {orbit:g} m orbit at {v.airspeed_mps:g} m/s needs "
                             f"{needed:.1f} deg of bank, more than roll_limit_deg {v.roll_limit_deg:g}")
        out.append((vid, float(orbit)))
    return tuple(out)


def _check_phase_rates(node: _Node, vehicles: list[Vehicle]) -> None:
    """Eq. (10) in a phase: its orbits keep every vehicle's V/rho equal (airspeeds do not change)."""
    rates = [v.airspeed_mps / v.orbit_m for v in vehicles]
    for v, rate in zip(vehicles, rates):
        if abs(rate - rates[0]) > 1e-6 * rates[0]:
            raise node.error(f"orbits_m.{v.id}", f"breaks eq. (10): V/rho {v.airspeed_mps:g}/{v.orbit_m:g} = "
                             f"{rate:.4f} rad/s but vehicle {vehicles[0].id} has {rates[0]:.4f} rad/s (airspeeds "
                             f"stay; use {v.airspeed_mps / rates[0]:.4g} m)")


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
