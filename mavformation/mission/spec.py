"""A mission as typed values: the closed sets of names a file may use (Literals), the limits
every later step relies on, :class:`MissionError`, and the frozen dataclasses every later
layer works on (:class:`Mission` and its parts).

Imports nothing of the package: the reader, the checks and every consumer build on it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal, get_args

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
MAX_VEHICLES = 10_000           # simulate; `run` flies system ids 1..254, one of each on a link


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
    wind_hz: float = 1.0        # WIND / WIND_COV, asked by the standoff law: the EKF's wind moves slowly


# a mission without telemetry rates: a vehicle's share of a telemetry radio, under 500 B/s each way
# (mission/budget.py; PX4 adds about 50 B/s of its own). Each is a block measured on ArduPlane's SITL
# (docs/radio.md): cyclic-three flew the paper's law at 4/4/1/4 Hz (378 B/s down), and flies the
# standoff law at 4/2/6/4 with the wind at 1 Hz (473 B/s down): its thrust loop reads VFR_HUD, at
# 4 Hz the ring missed its 8 m by 0.6 m. Setpoints at 2 Hz are both autopilots' floor
RADIO_TELEMETRY = Telemetry(position_hz=4.0, attitude_hz=4.0, airspeed_hz=1.0, setpoint_hz=4.0, wind_hz=1.0)
RADIO_TELEMETRY_STANDOFF = Telemetry(position_hz=4.0, attitude_hz=2.0, airspeed_hz=6.0, setpoint_hz=4.0, wind_hz=1.0)
# on PX4 (a vehicle whose airframe says px4) the same law at 5 Hz of airspeed and its WIND_COV at 0.5 Hz:
# WIND_COV is 52 B where WIND is 20, and PX4 sends about 51 B/s of its own (budget.py): 499 B/s down
RADIO_TELEMETRY_STANDOFF_PX4 = Telemetry(position_hz=4.0, attitude_hz=2.0, airspeed_hz=5.0, setpoint_hz=4.0,
                                         wind_hz=0.5)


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
    # its MAVLink system id where it is not its id: past 254 vehicles, or two radios (links) each
    # with its own numbering; None: the id is the system id
    sysid: int | None = None

    @property
    def system_id(self) -> int:
        """The system id its autopilot sends and is addressed by (SYSID_THISMAV, MAV_SYS_ID)."""
        return self.id if self.sysid is None else self.sysid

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
    rate around the target when it flies by airspeed (laws/standoff.py). ``phase_trim_s``: u_c
    integrated over this many seconds into a trim of that rate, per vehicle (0: none), so a
    vehicle that flies a little faster or slower than asked leaves no steady spacing error.
    ``lead_learn_s``: over MAVLink, each vehicle's lead (``airspeed_tau_s`` to start with) is
    learned from its airspeed reports at this time constant (0: fixed; runtime/lead.py)."""
    law: TrackingLaw = "paper"
    phase_gain: float = 1.0
    airspeed_tau_s: float = 2.0  # the autopilot's airspeed response: the command leads by it
    phase_trim_s: float = 0.0
    lead_learn_s: float = 0.0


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
