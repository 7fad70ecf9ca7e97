"""The shim's world on the wire: messages in (each plane's autopilot answers, the targets
answer as rovers) and out (heartbeats, each plane's telemetry when due, the targets'
reports, the shim's counters), on the simulated clock.

Builds on :class:`sitl_shim.physics.WorldPhysics` (the state it reads); imports the
autopilot's tables, the telemetry packers and the wire's packers.
"""
from __future__ import annotations

import math
from typing import Any

from mavformation.laws.geometry import wrap_pi

from .autopilot import (BACKGROUND, STATS, WIND, WIND_COV, Plane, as_int, background_message,
                        timesync_tc1_ns)
from .flight import body_rates
from .mavlink import mav
from .network import Endpoint
from . import telemetry
from .physics import WorldPhysics
from .rover import Rover
from .telemetry import FleetState
from .wire import Constant, Packer, payload_of

MOTION_T_NAME = b"MOTION_T"  # NAMED_VALUE_FLOAT: the target's seconds into its motion (shim only)
# what _telemetry sends the same, whatever the plane and its state: packed once
CONSTANT_TELEMETRY = frozenset(BACKGROUND) | {mav.MAVLINK_MSG_ID_SYS_STATUS}
SENSORS_ALL = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
               | mav.MAV_SYS_STATUS_SENSOR_GPS | mav.MAV_SYS_STATUS_GEOFENCE)


class WorldWire(WorldPhysics):
    """The world on the wire: what each system answers (planes through their autopilot, the
    targets as rovers), and what is due out at the current simulated time."""

    def handle(self, endpoint: Endpoint, msgs: list) -> None:
        self._velocity = None   # a command may move a plane's state before the next step
        if endpoint.muted:
            return  # the radio is out: what was sent never arrived
        self._handle_now(endpoint, endpoint.admit(msgs, None if self._clock is None else self._clock.now_s()))

    @property
    def rover(self) -> Rover | None:
        """The first target (the one target of most missions)."""
        return self.rovers[0] if self.rovers else None

    def _rover_of(self, endpoint: Endpoint) -> Rover | None:
        return next((rv for rv in self.rovers if endpoint is rv.ep), None)

    def _handle_now(self, endpoint: Endpoint, msgs: list) -> None:
        rv = self._rover_of(endpoint)
        if rv is not None:
            for msg in msgs:
                self._handle_rover(rv, msg)
            return
        k = self._index[endpoint.name]
        plane = self.planes[k]
        for msg in msgs:
            for reply in plane.handle(msg, self.t_s, self.fleet.x_m[k], self.fleet.y_m[k], endpoint.link):
                if not isinstance(reply, int):
                    endpoint.send(reply)
                elif reply == mav.MAVLINK_MSG_ID_HOME_POSITION:
                    endpoint.send(self._home(plane, endpoint.link))
                elif reply == STATS:
                    self._stats(endpoint, plane.boot_s(self.t_s))
                else:  # REQUEST_MESSAGE for a telemetry message
                    endpoint.send(self._telemetry(k, reply, endpoint.link))

    def _handle_rover(self, rv: Rover, msg: Any) -> None:
        ep = rv.ep
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" or kind == "PARAM_REQUEST_READ":
            # clients such as MAVProxy keep asking until a system has a parameter
            ep.send(ep.link.param_value_encode(b"SYSID_THISMAV", float(ep.sysid), mav.MAV_PARAM_TYPE_REAL32, 1, 0))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            result, stats_now = mav.MAV_RESULT_UNSUPPORTED, False
            if msg.command == mav.MAV_CMD_GET_HOME_POSITION:
                result = mav.MAV_RESULT_ACCEPTED
            elif msg.command == mav.MAV_CMD_REQUEST_MESSAGE:
                result, stats_now = mav.MAV_RESULT_ACCEPTED, as_int(msg.param1) == STATS
            elif msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL and as_int(msg.param1) == STATS:
                rv.stats_interval_s = msg.param2 / 1e6 if msg.param2 > 0 else None
                result = mav.MAV_RESULT_ACCEPTED
            ep.send(ep.link.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
            if stats_now:
                self._stats(ep, rv.boot_s(self.t_s))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            ep.send(ep.link.timesync_encode(timesync_tc1_ns(rv.boot_s(self.t_s)), msg.ts1))

    def emit(self) -> None:
        """Send what is due at the current simulated time."""
        t = self.t_s
        for ep in self._all_eps:  # the impairment's held messages, both ways
            held = ep.due(t)
            if held:
                self._handle_now(ep, held)
        for sysid, start, end in self.link_losses:
            ep = self._endpoint_of(sysid)
            ep.muted = start <= t < end
        beat = t >= self._next_heartbeat
        if beat:
            self._next_heartbeat = t + 1.0
            for rover in self.rovers:
                ep = rover.ep
                ep.send(ep.link.heartbeat_encode(mav.MAV_TYPE_GROUND_ROVER, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                 mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mav.MAV_STATE_ACTIVE))
                # the shim's own word (no real target says it): how far into the mission's motion
                # the target is, so a flight can be simulated again from the same moment
                ep.send(ep.link.named_value_float_encode(int(rover.boot_s(t) * 1000) & 0xFFFFFFFF,
                                                         MOTION_T_NAME, float(t)))
        state: list[FleetState] = []  # the fleet read once, at the first telemetry message due
        for k, plane in enumerate(self.planes):
            ep = self.endpoints[k]
            if beat or plane.heartbeat_now:  # a mode change is announced at once
                plane.heartbeat_now = False
                ep.send(plane.heartbeat(ep.link))
            # most ticks nothing of a plane's is due: skip its 30-odd intervals unless one may be,
            # or a client changed them (a raised rate applies at once)
            if t >= self._next_due[k] or plane.intervals_s != self._intervals_seen[k]:
                self._emit_due(k, plane, ep, t, state)
            while plane.notes:
                severity, text = plane.notes.pop(0)
                ep.send(ep.link.statustext_encode(severity, text.encode()[:50]))
        for rv in self.rovers:
            while t >= rv.next_s - 1e-9:  # every report due, on its own time
                self._rover_report(rv)
            if rv.stats_interval_s is not None and t - rv.stats_last_s >= rv.stats_interval_s - 1e-9:
                rv.stats_last_s = t
                self._stats(rv.ep, rv.boot_s(t))

    def _emit_due(self, k: int, plane: Plane, ep: Endpoint, t: float, state: list[FleetState]) -> None:
        """Plane ``k``'s messages due at ``t``; then when the next may be."""
        last = self._last_sent[k]
        batch: list[tuple[Packer, bytes]] = []  # sent together (Endpoint.send_payloads)
        for msg_id, interval in plane.intervals_s.items():
            if interval is not None and t - last[msg_id] >= interval - 1e-9:
                # keep the cadence (no drift), unless far behind it
                last[msg_id] = last[msg_id] + interval if t - last[msg_id] < 2 * interval else t
                packed = None if msg_id == STATS else self._packed(k, plane, msg_id, ep, state)
                if packed is not None:
                    batch.append(packed)
                    continue
                ep.send_payloads(batch)  # what was due before it goes first
                batch = []
                if msg_id == STATS:
                    self._stats(ep, plane.boot_s(t))
                else:
                    ep.send(self._telemetry(k, msg_id, ep.link))
        ep.send_payloads(batch)
        # a bound 1 us early, well beyond the rounding of t - last: the exact test above decides
        due = [last[msg_id] + interval for msg_id, interval in plane.intervals_s.items() if interval is not None]
        self._next_due[k] = min(due) - 1e-6 if due else math.inf
        self._intervals_seen[k] = dict(plane.intervals_s)

    def _packed(self, k: int, plane: Plane, msg_id: int, ep: Endpoint,
                state: list[FleetState]) -> tuple[Packer, bytes] | None:
        """``self._telemetry(k, msg_id, ep.link)`` as its packer and payload, packed from the fleet's
        values (:mod:`sitl_shim.telemetry`) without a pymavlink message; None: not packed here."""
        constant = self._constant_payloads.get(msg_id)
        if constant is None and msg_id in CONSTANT_TELEMETRY:  # the same content from every plane, always
            msg = self._telemetry(k, msg_id, ep.link)
            constant = self._constant_payloads[msg_id] = Constant(Packer(type(msg)), payload_of(msg))
        if constant is not None:
            return constant
        if msg_id == WIND or msg_id == WIND_COV:
            return telemetry.PACKERS[msg_id], telemetry.PACKERS[msg_id].payload(*self._wind_fields(k, plane, msg_id))
        if msg_id not in telemetry.PACKERS:
            return None
        if not state:
            state.append(FleetState(self, self._fleet_velocity()))
        s, boot_s = state[0], plane.boot_s(self.t_s)
        boot_ms = int(boot_s * 1000)
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            payload = telemetry.global_position_int(s, k, boot_ms)
        elif msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            payload = telemetry.attitude(s, k, boot_ms)
        elif msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            payload = telemetry.vfr_hud(s, k, plane.params["TRIM_THROTTLE"])
        elif msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            payload = telemetry.gps_raw_int(s, k, plane.gps_time_usec(boot_s, self.utc_s()))
        else:
            payload = telemetry.system_time(self.utc_s(), boot_ms)
        return telemetry.PACKERS[msg_id], payload

    def _endpoint_of(self, sysid: int) -> Endpoint:
        """A system by the mission's id (its sysid unless it gives one)."""
        if sysid in self._index:
            return self.endpoints[self._index[sysid]]
        for rv in self.rovers:
            if sysid == rv.ep.name:
                return rv.ep
        raise ValueError(f"no system with sysid {sysid}")

    def _rover_report(self, rv: Rover) -> None:
        t = rv.next_s  # the measurement's own time: physics ticks need not fall on it
        rv.reports += 1
        rv.next_s = rv.reports * rv.period_s
        meas = rv.target.measurement
        sched = rv.schedule
        k = None if sched is None or rv.step_s is None else int(round(t / rv.step_s))
        if sched is not None and k is not None and k < len(sched[1]):
            keep, (nx, ny) = bool(sched[1][k]), sched[0][k]
        else:
            keep = rv.reports == 1 or rv.rng.random() >= meas.dropout
            nx, ny = (rv.rng.normal(0, meas.noise_m, 2) if meas.noise_m > 0 else (0.0, 0.0))
        if not keep:
            return
        x, y = rv.position(t)
        x, y = x + nx, y + ny
        lat, lon = self.frame.to_global(x, y)
        alt_mm = int(self.frame.alt_m * 1000)
        rv.last_report = rv.ep.link.global_position_int_encode(int(round(rv.boot_s(t) * 1000)), int(round(lat * 1e7)),
                                                               int(round(lon * 1e7)), alt_mm, 0, 0, 0, 0, 65535)
        rv.ep.send(rv.last_report)
        rv.sent += 1
        rv.last_sent_xy = (x, y)

    def _telemetry(self, k: int, msg_id: int, link):
        if msg_id in BACKGROUND:
            return background_message(msg_id)
        f, plane = self.fleet, self.planes[k]
        boot_s = plane.boot_s(self.t_s)
        if msg_id == mav.MAVLINK_MSG_ID_TIMESYNC:  # PX4's own request: tc1 0, ts1 its boot time in ns
            return link.timesync_encode(0, timesync_tc1_ns(boot_s))
        boot_ms = int(boot_s * 1000)
        lat, lon = self.frame.to_global(f.x_m[k], f.y_m[k])
        lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))
        alt_amsl_mm = int((self.frame.alt_m + f.alt_m[k]) * 1000)
        ve, vn, vu = self.ground_velocity_of(k)
        heading_deg = math.degrees(f.heading_rad[k]) % 360.0
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return link.global_position_int_encode(boot_ms, lat_e7, lon_e7, alt_amsl_mm, int(f.alt_m[k] * 1000),
                                                   int(vn * 100), int(ve * 100), int(-vu * 100),
                                                   int(heading_deg * 100) % 36000)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch = float(f.bank_rad[k]), float(f.pitch_rad[k])
            p, q, r = body_rates(roll, pitch, float(f.bank_rate_rps[k]), float(f.pitch_rate_rps[k]),
                                 float(f.yaw_rate_rps[k]))
            return link.attitude_encode(boot_ms, roll, pitch, float(wrap_pi(f.heading_rad[k])),
                                        float(p), float(q), float(r))
        if msg_id == mav.MAVLINK_MSG_ID_VFR_HUD:
            ground = math.hypot(ve, vn)
            throttle = int(100 * (f.throttle[k] if f.throttle_direct[k] else plane.params["TRIM_THROTTLE"] / 100))
            return link.vfr_hud_encode(float(f.airspeed_mps[k]), ground, int(heading_deg), throttle,
                                       float(self.frame.alt_m + f.alt_m[k]), vu)
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = SENSORS_ALL
            return link.sys_status_encode(sensors, sensors, sensors, 200, 12600, 500, 90, 0, 0, 0, 0, 0, 0)
        if msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            cog = int(math.degrees(math.atan2(ve, vn)) % 360 * 100)
            return link.gps_raw_int_encode(plane.gps_time_usec(boot_s, self.utc_s()), mav.GPS_FIX_TYPE_3D_FIX,
                                           lat_e7, lon_e7, alt_amsl_mm, 80, 120, int(math.hypot(ve, vn) * 100), cog, 14)
        if msg_id == mav.MAVLINK_MSG_ID_SYSTEM_TIME:
            # GCS_MAVLINK::send_system_time(): UTC from the RTC, and millis() since boot
            return link.system_time_encode(int(self.utc_s() * 1e6), boot_ms)
        if msg_id == WIND:
            return link.wind_encode(*self._wind_fields(k, plane, msg_id))
        if msg_id == WIND_COV:
            return link.wind_cov_encode(*self._wind_fields(k, plane, msg_id))
        raise ValueError(msg_id)

    def _wind_fields(self, k: int, plane: Plane, msg_id: int) -> tuple:
        """WIND's or WIND_COV's fields (encode order, which is also their wire order) from the
        autopilot's estimate of the air (air.py): the shim's air has no vertical motion."""
        east, north = self.air.estimate
        if msg_id == WIND:
            # GCS_MAVLINK_Plane::send_wind(): wind is AP_AHRS::wind_estimate(), NED; the direction
            # it comes from, degrees(atan2f(-wind.y, -wind.x)): -180..180, not wrapped to 0..360;
            # the speed is the vector's length; speed_z its down component
            return math.degrees(math.atan2(-east, -north)), math.sqrt(east * east + north * north + 0.0), 0.0
        # PX4 streams/WIND_COV.hpp: time_usec the estimate's timestamp (hrt, since boot); wind_x
        # north, wind_y east, wind_z 0; var_horiz variance_north + variance_east; var_vert 0;
        # wind_alt the vehicle's AMSL altitude; both accuracies 0
        var = self.air.estimate_variance_m2s2()
        return (int(plane.boot_s(self.t_s) * 1e6), north, east, 0.0, 2.0 * var, 0.0,
                float(self.frame.alt_m + self.fleet.alt_m[k]), 0.0, 0.0)

    def utc_s(self) -> float:
        """The simulated UTC every system shares, in seconds since 1970."""
        return self.utc_start_s + self.t_s

    def _home(self, plane: Plane, link):
        lat, lon = self.frame.to_global(*plane.home)
        # GCS_MAVLINK::send_home_position(): time_usec is micros64(), time since boot
        return link.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(self.frame.alt_m * 1000),
                                         0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                         int(plane.boot_s(self.t_s) * 1e6))

    def _stats(self, ep: Endpoint, boot_s: float) -> None:
        """The shim's receive counters as NAMED_VALUE_INT, and a STATUSTEXT for each that grew.
        Sent only when a client asks (SET_MESSAGE_INTERVAL or REQUEST_MESSAGE of NAMED_VALUE_INT):
        a real radio budget has no room for them."""
        c = ep.counters
        for name, value in (("rx_bad", c.bad_data), ("rx_other", c.other_sysid),
                            ("rx_unsign", c.unsigned), ("rx_badsig", c.bad_signature),
                            ("rx_msgs", c.messages)):
            ep.send(ep.link.named_value_int_encode(int(boot_s * 1000), name.encode(), value))
            key = (ep.name, name)
            if name != "rx_msgs" and value > self._reported.get(key, 0):
                self._reported[key] = value
                ep.send(ep.link.statustext_encode(mav.MAV_SEVERITY_WARNING, f"shim: {name} {value}".encode()))

    # ----- every system by sysid, and a frozen world's greeting -----------------------
    def bind(self) -> None:
        self._index = {ep.name: k for k, ep in enumerate(self.endpoints)}   # the mission's ids
        self._all_eps = self.endpoints + [rv.ep for rv in self.rovers]

    def _greet(self, ep: Endpoint) -> None:
        """A frozen world's first words to a new peer: heartbeat, and one of everything it streams."""
        rv = self._rover_of(ep)
        if rv is not None:
            if rv.reports == 0:
                self._rover_report(rv)
            elif rv.last_report is not None:
                ep.send(rv.last_report)
            return
        k = self._index[ep.name]
        plane = self.planes[k]
        ep.send(plane.heartbeat(ep.link))
        for msg_id, interval in plane.intervals_s.items():
            if interval is not None and msg_id != STATS:
                ep.send(self._telemetry(k, msg_id, ep.link))
