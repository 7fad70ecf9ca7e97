"""The shim's world: every plane and the target, their telemetry, the run loop.

:class:`World` is the physics (:mod:`sitl_shim.physics`) and the wire
(:mod:`sitl_shim.world_wire`) run in real time or in lock-step, and cut into parts for a
split shim; :func:`build_world` makes one from a mission (or a ring of planes).
"""
from __future__ import annotations

import contextlib
import math
import selectors
import signal
import socket
import struct
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from mavformation.geo import LocalFrame
from mavformation.mission import Airframe, Measurement, Mission, Target, Wind
from mavformation.model import G_MPS2
from mavformation.spawn import initial_poses
from mavformation.target import per_agent, target_seed

from .air import Air
from .autopilot import Plane
from .px4 import Px4Plane
from .flight import Fleet
from .lockstep import StepBarrier, serve_asks
from .network import Clock, Endpoint, make_selector
from .physics import PHYSICS_DT_S as PHYSICS_DT_S  # benchmarks/bench_shim.py
from .rover import TARGET_BOOT_AGE_S as TARGET_BOOT_AGE_S
from .rover import VEHICLE_BOOT_AGE_S, VEHICLE_BOOT_STEP_S, Rover
from .world_wire import MOTION_T_NAME as MOTION_T_NAME
from .world_wire import WorldWire

GCS_COMPID = 1        # autopilots are component 1 (MAV_COMP_ID_AUTOPILOT1)
MAX_BOOT_AGE_S = 4_000_000.0  # time_boot_ms is a uint32: about 49.7 days


def default_boot_age_s(index: int) -> float:
    """How long before the shim started vehicle ``index`` (mission order, from 0) booted."""
    return VEHICLE_BOOT_AGE_S + VEHICLE_BOOT_STEP_S * index


def loiter_radius_m(airspeed_mps: float, roll_limit_deg: float, orbit_m: float) -> float:
    """A loiter the plane can fly inside its roll limit, at least 60 m (ArduPlane's default)."""
    flyable = 1.3 * airspeed_mps ** 2 / (G_MPS2 * math.tan(math.radians(roll_limit_deg)))
    return round(max(60.0, flyable, orbit_m), 1)


class _Orphaned(Exception):
    """The process that steps this part of a split shim is gone."""


class World(WorldWire):
    """The whole shim: the world's physics and wire (:class:`WorldWire`), run in real time or in
    lock-step, and cut into parts for a split shim."""

    @contextlib.contextmanager
    def _serving(self):
        """Until SIGINT/SIGTERM: yields (stop flag, a selector over every endpoint, the endpoints);
        on the way out the signal handlers are restored and every socket closed."""
        self.bind()
        stop = {"now": False}

        def request_stop(*_):
            stop["now"] = True
        old = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
        all_eps = self.endpoints + [rv.ep for rv in self.rovers]
        sel = make_selector(all_eps)
        try:
            yield stop, sel, all_eps
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
            sel.close()
            for ep in all_eps:
                ep.close()

    def run(self, speedup: float = 1.0, duration_s: float | None = None, wall0: float | None = None,
            orphaned: Callable[[], bool] = lambda: False) -> None:
        """Run until SIGINT/SIGTERM (or ``duration_s`` of simulated time, or ``orphaned()``:
        the process that started this part of a split shim is gone)."""
        clock = self._clock = Clock(speedup, wall0)
        with self._serving() as (stop, sel, _):
            while not stop["now"] and (duration_s is None or self.t_s < duration_s) and not orphaned():
                now = clock.now_s()
                if now - self.t_s > 1.0:  # far behind the wall: skip ahead rather than spiral
                    self.late_ticks += int((now - self.t_s) / self.dt_s)
                    self.t_s = now
                while self.t_s + self.dt_s <= now:
                    self.step()
                    self.emit()
                for key, _ in sel.select(clock.wall_until(self.t_s + self.dt_s)):
                    self._receive(key.data)

    # ----- lock-step ------------------------------------------------------------
    def run_lockstep(self, control: "socket.socket", duration_s: float | None = None, clients: int = 1) -> None:
        """Simulated time moves only when the controller says: ``STEP T`` (ASCII, seconds)
        on ``control`` steps the world to T and answers ``AT T``. Until the first STEP the
        world is frozen at 0 and greets each new peer with its system's heartbeat and
        telemetry, so a controller's preflight runs without time passing. ArduPilot's SITL
        lock-steps with its physics back end the same way; this makes a flight over real
        UDP deterministic and as fast as the two processes allow. With ``clients`` > 1 (a
        companion per vehicle) it moves only as far as all of them have asked."""
        self.barrier = StepBarrier(clients)
        self._lockstep(control, lambda all_eps: self._step_request(control, all_eps), duration_s)

    def serve_steps(self, pipe: "socket.socket", duration_s: float | None = None) -> None:
        """Lock-step for one part of a split shim (:mod:`sitl_shim.split`): the times to step to
        come over ``pipe`` from the process that holds the STEP port (one float64 each), and
        the time reached goes back the same way. An empty read: that process is gone."""
        def step_asked(all_eps: list[Endpoint]) -> bool:
            data = pipe.recv(8)
            if not data:
                raise _Orphaned
            self._advance_to(struct.unpack("<d", data)[0], all_eps)
            pipe.send(struct.pack("<d", self.t_s))
            return True
        with contextlib.suppress(_Orphaned):
            self._lockstep(pipe, step_asked, duration_s)

    def _lockstep(self, control: "socket.socket", step_asked: Callable[[list[Endpoint]], bool],
                  duration_s: float | None) -> None:
        """The lock-step loop over every endpoint and ``control``: ``step_asked(all_eps)`` when
        ``control`` is readable (True once it stepped the world)."""
        stepping = False
        next_greeting = 0.0
        with self._serving() as (stop, sel, all_eps):
            sel.register(control, selectors.EVENT_READ, None)
            while not stop["now"] and (duration_s is None or self.t_s < duration_s):
                for key, _ in sel.select(0.2):
                    if key.data is None:
                        stepping = step_asked(all_eps) or stepping
                    else:
                        self._receive(key.data)
                if not stepping and (any(ep.new_peer for ep in all_eps) or time.monotonic() >= next_greeting):
                    # frozen: greet new peers, and every peer again each wall second, so that a
                    # lossy link still delivers one heartbeat and position (stamped alike: the
                    # repeats are refused as not new)
                    next_greeting = time.monotonic() + 1.0
                    for ep in all_eps:
                        ep.new_peer = False
                        if ep.peers:
                            self._greet(ep)

    def _receive(self, ep: Endpoint) -> None:
        msgs = ep.receive()
        if msgs:
            self.handle(ep, msgs)

    def _step_request(self, control: "socket.socket", all_eps: list[Endpoint]) -> bool:
        """``STEP T`` asks: what the controllers sent before them is handled first, then the
        world steps as far as every client has asked (see StepBarrier) and answers those it
        reached. True if a step request was served."""
        def advance(until_s: float) -> float:
            self._advance_to(until_s, all_eps)
            return self.t_s
        _, served = serve_asks(control, self.barrier, self.t_s, advance)
        return served

    def _advance_to(self, until_s: float, all_eps: list[Endpoint]) -> None:
        for ep in all_eps:  # the setpoints of the ticks that asked for this step
            self._receive(ep)
        while self.t_s < until_s - 1e-9:  # land on the time asked: a last, shorter step if need be
            self.step(min(self.dt_s, until_s - self.t_s))
            self.emit()

    # ----- a world in parts (sitl_shim.split) ------------------------------------
    def part(self, index: np.ndarray, with_rovers: bool) -> "World":
        """The planes at ``index`` (and the targets, if ``with_rovers``) as a world of their own,
        before it has flown: its own planes fly as they would in the whole world, for nothing
        of one plane depends on another's (each has its socket, its state and its draws). The
        step, the UTC and the wind are the whole world's."""
        assert self.ticks == 0, "a world is cut into parts before it flies"
        planes = [self.planes[k] for k in index]
        endpoints = [self.endpoints[k] for k in index]
        part = World(planes, self.fleet.take(index), self.frame, endpoints, self.rovers if with_rovers else [],
                     self.air.spec, self.utc_start_s)
        part.dt_s = self.dt_s
        part.air = Air(self.air.spec, self.dt_s)   # the whole's series: the same seed on the same grid
        sysids = {ep.name for ep in endpoints + [rv.ep for rv in part.rovers]}
        part.link_losses = [loss for loss in self.link_losses if loss[0] in sysids]
        part.bind()
        return part


class PlaneSpec(NamedTuple):
    """One plane to build: where it starts and what it is."""
    sysid: int
    x_m: float
    y_m: float
    heading_rad: float
    alt_m: float
    airspeed_mps: float
    roll_limit_deg: float
    orbit_m: float
    airframe: Airframe
    wire: int | None = None   # its system id where it is not sysid (the mission's id: links, boot ages)

    @property
    def system_id(self) -> int:
        """What its autopilot calls itself on its port."""
        return self.sysid if self.wire is None else self.wire


def build_world(mission: Mission | None, vehicles: int = 0, home: Sequence[float] | None = None,
                base_port: int = 14560, key: bytes | None = None, target_only: bool = False,
                wind: Wind | tuple[float, float] | None = None, seed: int = 0,
                boot_ages_s: dict[int, float] | None = None, utc_start_s: float | None = None) -> World:
    """Planes at the mission's starts (or ``vehicles`` around ``home``) plus the target rover.

    ``wind``: None flies the mission's (steady and gusts; calm without a mission); (east, north)
    replaces its steady part, the gusts kept (``--wind``); a :class:`Wind` is flown as it is.

    ``boot_ages_s``: sysid -> seconds that system booted before the shim started (the rest
    take their defaults, :func:`default_boot_age_s` and TARGET_BOOT_AGE_S)."""
    frame, specs, targets = _mission_specs(mission) if mission is not None else _ring_specs(vehicles, home)
    if target_only:
        specs = []
    boot_ages_s = _checked_boot_ages(boot_ages_s, specs, targets)
    planes: list[Plane] = []
    endpoints: list[Endpoint] = []
    for k, spec in enumerate(specs):
        planes.append(_plane(spec, frame, default_boot_age_s(k)))
        endpoints.append(Endpoint(spec.system_id, 1, 0 if base_port == 0 else base_port + 1 + k, key,
                                  spec.sysid))
    fleet = Fleet.at([s.x_m for s in specs], [s.y_m for s in specs], [s.alt_m for s in specs],
                     [s.heading_rad for s in specs], [s.airspeed_mps for s in specs])
    rovers = [_rover(t, j, base_port, len(specs), key, seed, mission) for j, t in enumerate(targets)]
    for spec, plane in zip(specs, planes):
        plane.boot_age_s = boot_ages_s.get(spec.sysid, plane.boot_age_s)
    for rover in rovers:
        rover.boot_age_s = boot_ages_s.get(rover.ep.sysid, rover.boot_age_s)
    world = World(planes, fleet, frame, endpoints, rovers, mission_wind(mission, wind), utc_start_s)
    world.bind()
    return world


def mission_wind(mission: Mission | None, wind: Wind | tuple[float, float] | None = None) -> Wind:
    """The wind to fly: the mission's, its steady part replaced by ``wind`` = (east, north) if given."""
    base = mission.wind if mission is not None else Wind()
    if wind is None:
        return base
    if isinstance(wind, Wind):
        return wind
    east, north = wind
    return replace(base, east_mps=float(east), north_mps=float(north))


def _rover(target: Target, j: int, base_port: int, planes: int, key: bytes | None, seed: int,
           mission: Mission | None) -> Rover:
    """Target ``j``: the first on the base port, the others after the planes' ports. Its reports
    draw from simulate's seed for it (:func:`mavformation.target.target_seed`)."""
    port = 0 if base_port == 0 else (base_port if j == 0 else base_port + planes + j)
    return Rover(target, Endpoint(target.sysid, 1, port, key), target_seed(seed, j),
                 mission.step_s if mission else None, mission.duration_s if mission else 0.0)


def _mission_specs(mission: Mission) -> tuple[LocalFrame, list[PlaneSpec], tuple[Target, ...]]:
    """The mission's vehicles at its starts (drawn from its spawn section where it has one)."""
    frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
    targets = mission.all_targets
    x0, y0, psi0 = initial_poses(mission, *per_agent([t.start_x_m for t in targets], [t.start_y_m for t in targets],
                                                     np.array(mission.target_of())))
    specs = [PlaneSpec(v.id, x0[k], y0[k], psi0[k], v.altitude_m, v.airspeed_mps, v.roll_limit_deg, v.orbit_m,
                       v.airframe, v.sysid) for k, v in enumerate(mission.vehicles)]
    for v in mission.vehicles:   # each plane has a port (a link) of its own: ids may repeat across them
        if not 1 <= v.system_id <= 254:
            raise ValueError(f"{mission.source}: vehicle {v.id}: system id {v.system_id} is past MAVLink's 1..254; "
                             "give it a sysid")
    return frame, specs, mission.all_targets


def _ring_specs(vehicles: int, home: Sequence[float] | None
                ) -> tuple[LocalFrame, list[PlaneSpec], tuple[Target, ...]]:
    """Without a mission: ``vehicles`` planes on a 300 m ring around ``home``, a still target."""
    if not 0 <= vehicles <= 250:
        raise ValueError(f"--vehicles {vehicles}: MAVLink system ids run from 1 to 250")
    frame = LocalFrame(*(home or (-35.363262, 149.165237, 584.0)))
    specs = []
    for k in range(vehicles):
        a = 2 * math.pi * k / max(vehicles, 1)
        specs.append(PlaneSpec(k + 1, 300 * math.sin(a), 300 * math.cos(a), a + math.pi / 2, 100.0, 20.0, 35.0,
                               100.0, Airframe()))
    return frame, specs, (Target(200, 0.0, 0.0, (), Measurement(5.0, 0.0, 0.0), 0.5),)


def _checked_boot_ages(boot_ages_s: dict[int, float] | None, specs: list[PlaneSpec],
                       targets: tuple[Target, ...]) -> dict[int, float]:
    boot_ages = dict(boot_ages_s or {})
    known = {spec.sysid for spec in specs} | {t.sysid for t in targets}
    for sysid, age in boot_ages.items():
        if sysid not in known:
            raise ValueError(f"--boot-age {sysid}=...: no system with sysid {sysid} (systems: {sorted(known)})")
        if not 0.0 <= age <= MAX_BOOT_AGE_S:
            raise ValueError(f"--boot-age {sysid}={age:g}: expected 0 to {MAX_BOOT_AGE_S:g} seconds")
    return boot_ages


def _plane(spec: PlaneSpec, frame: LocalFrame, boot_age_s: float) -> Plane:
    """An ArduPlane (or a PX4 plane, as its airframe says) with the airframe's parameters."""
    kind = Px4Plane if spec.airframe.autopilot == "px4" else Plane
    v, roll, af = spec.airspeed_mps, spec.roll_limit_deg, spec.airframe
    plane = kind(spec.system_id, spec.x_m, spec.y_m, spec.alt_m, v, roll, loiter_radius_m(v, roll, spec.orbit_m))
    plane.params["RLL2SRV_TCONST"] = float(af.roll_tau_s)
    plane.params["SHIM_ROLL_RATE"] = float(af.roll_rate_max_dps)
    plane.params["SHIM_TURN_EFF"] = float(af.turn_efficiency)
    plane.params["SHIM_EAS2TAS"] = float(af.eas2tas)
    plane.params["SCHED_LOOP_RATE"] = float(af.loop_rate_hz)
    plane.params["TRIM_THROTTLE"] = float(af.trim_throttle_pct)
    plane.home_alt_amsl_m = frame.alt_m
    plane.boot_age_s = boot_age_s
    return plane


def print_connections(world: World, out=sys.stdout) -> None:
    for ep in world.endpoints:   # by the mission's id, and the system id where that differs
        named = f"vehicle sysid {ep.sysid}" if ep.name == ep.sysid else f"vehicle {ep.name} sysid {ep.sysid}"
        print(f"{named}: {ep.connection_string}", file=out)
    for rover in world.rovers:
        print(f"target sysid {rover.ep.sysid}: {rover.ep.connection_string}", file=out)
    out.flush()
