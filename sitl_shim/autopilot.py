"""ArduPlane as a ground station and a controller see it: modes, commands, params.

Each :class:`Plane` takes decoded MAVLink messages and answers with messages, as
ArduPlane 4.7 does for the parts a controller relies on (see README, "SITL shim").
The source read is ArduPilot's ArduPlane/ and libraries/GCS_MAVLink/; each rule below
names the function it mirrors. Its steering intent each tick (orbit a point, hold a
bank, turn to a heading) is read by the world, which flies every plane at once
(:mod:`sitl_shim.flight`).

By job: :mod:`sitl_shim.streams` what it streams and at what rates, :mod:`sitl_shim.guided`
its modes and guidance (:class:`GuidedPlane`), this module its MAVLink face
(:class:`Plane`: messages, commands, message rates, parameters, version, heartbeat). The
names of the first two are re-exported here for the PX4 personality, the world and tests.
"""
from __future__ import annotations

import math
from typing import Any

from .guided import (ACCEPTED, ALT_RATE_MAX_MPS, ARDUPLANE_MODE_NUMBERS, AUTO, CIRCLE, DENIED, FAILED,
                     GUIDED, GUIDED_OVERRIDE_S, INFO, LOITER, MANUAL, MODE_NAMES, RTL, SPEED_ACCEL_MAX_MPS2, TAKEOFF,
                     TEMP_REJECTED, UNSUPPORTED, WARNING, Forced, GuidedPlane, GuidedSpeed, HeadingTarget, Steering,
                     SteeringKind, _euler)
from .mavlink import mav
from .streams import (BACKGROUND, BACKGROUND_BY_STREAM, DEFAULT_INTERVALS_S, REQUESTABLE, SCHEDULABLE, STATS,
                      STREAMS, TELEMETRY, WIND, WIND_COV, as_int, background_message, timesync_tc1_ns)

__all__ = [  # re-exported: the PX4 personality, the world, the telemetry packers and tests import them from here
    "ACCEPTED", "ALT_RATE_MAX_MPS", "ARDUPLANE_MODE_NUMBERS", "AUTO", "BACKGROUND", "BACKGROUND_BY_STREAM", "CIRCLE",
    "DEFAULT_INTERVALS_S", "DENIED", "FAILED", "FORCE_ARM_DISARM", "GUIDED", "GUIDED_OVERRIDE_S", "INFO", "LOITER",
    "MANUAL", "MODE_NAMES", "REQUESTABLE", "RTL", "SCHEDULABLE", "SPEED_ACCEL_MAX_MPS2", "STATS", "STREAMS", "TAKEOFF",
    "TELEMETRY", "TEMP_REJECTED", "UNSUPPORTED", "WARNING", "WIND", "WIND_COV", "Forced", "GuidedPlane", "GuidedSpeed",
    "HeadingTarget", "Plane", "Steering", "SteeringKind", "_euler", "as_int", "background_message", "timesync_tc1_ns",
]

FORCE_ARM_DISARM = 21196  # param2 of MAV_CMD_COMPONENT_ARM_DISARM that overrides checks


class Plane(GuidedPlane):
    """One ArduPlane, airborne and armed in LOITER around its start point."""

    SCHEDULABLE = SCHEDULABLE    # what SET_MESSAGE_INTERVAL may schedule
    REQUESTABLE = REQUESTABLE    # what REQUEST_MESSAGE may ask for
    PARAM_INDEX_BY_NAME = False  # ArduPilot answers a read by name, and a set, with param_index -1

    # ----- messages -------------------------------------------------------
    def handle(self, msg, t_s: float, x_m: float, y_m: float, link) -> list:
        """Answer one message addressed to this plane; returns messages to send, and the ids
        (ints) of messages the world must build."""
        kind = msg.get_type()
        self._requester = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            # GCS_MAVLINK::try_command_long_as_command_int(): handled as COMMAND_INT, frame relative
            return self._command(msg.command, p, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, t_s, x_m, y_m, link)
        if kind == "COMMAND_INT":
            self.commands += 1
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return self._command(msg.command, p, msg.frame, t_s, x_m, y_m, link)
        if kind == "SET_MODE":
            self._do_set_mode(msg.base_mode, msg.custom_mode, x_m, y_m)  # GCS_MAVLINK::handle_set_mode(): no ACK
            return []
        if kind == "SET_ATTITUDE_TARGET":
            self._set_attitude_target(msg, t_s)
            return []
        if kind == "PARAM_REQUEST_LIST":
            names = self.param_names()
            return [self._param_value(n, i, len(names), link) for i, n in enumerate(names)]
        if kind == "PARAM_REQUEST_READ":
            return self._param_request_read(msg, link)
        if kind == "PARAM_SET":
            return self._param_set(msg, link)
        if kind == "REQUEST_DATA_STREAM":
            # GCS_MAVLINK::handle_request_data_stream(): start_stop 0 stops, 1 sets the rate
            if msg.start_stop in (0, 1):
                for msg_id in (m for m in STREAMS.get(msg.req_stream_id, ()) if m in self.intervals_s):
                    self.intervals_s[msg_id] = (1.0 / msg.req_message_rate
                                                if msg.start_stop and msg.req_message_rate > 0 else None)
            return []
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with our clock, echoing theirs
                return [link.timesync_encode(timesync_tc1_ns(self.boot_s(t_s)), msg.ts1)]
            return []
        return []

    def _ack(self, link, command: int, result: int):
        # GCS_MAVLINK::handle_command_long(): the ACK is addressed to the requester
        return link.command_ack_encode(command, result, 0, 0, *self._requester)

    def _command(self, command: int, p, frame: int, t_s, x_m, y_m, link) -> list:
        before: list[Any] = []  # messages sent before the ACK, and after it
        after: list[Any] = []
        result = UNSUPPORTED
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p)
        elif command == mav.MAV_CMD_DO_SET_MODE:
            result = self._do_set_mode(p[0], p[1], x_m, y_m)
        elif command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._set_mode(RTL, x_m, y_m)
            result = ACCEPTED  # GCS_MAVLINK_Plane::handle_command_int_packet(): set_mode's result is ignored
        elif command == mav.MAV_CMD_NAV_LOITER_UNLIM:
            self._set_mode(LOITER, x_m, y_m)
            result = ACCEPTED
        elif command == mav.MAV_CMD_DO_CHANGE_SPEED:
            result = self._do_change_speed(p)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_SPEED:
            result = self._guided_change_speed(p, t_s)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            result = self._guided_change_altitude(p, frame)
        elif command == mav.MAV_CMD_GUIDED_CHANGE_HEADING:
            result = self._guided_change_heading(p, t_s)
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_message_interval(p)
        elif command == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            before, result = self._get_message_interval(as_int(p[0]), link)
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            before, result, after = self._request_message(as_int(p[0]), as_int(p[1]), link)
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            # GCS_MAVLINK::handle_command_request_autopilot_capabilities(): param1 must be 1
            result, after = (ACCEPTED, [self._version(link)]) if p[0] == 1 else (FAILED, [])
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            result, after = ACCEPTED, [mav.MAVLINK_MSG_ID_HOME_POSITION]
        return before + [self._ack(link, command, result)] + after

    # ----- commands, each as ArduPlane answers it --------------------------
    def _arm_disarm(self, p) -> int:
        """GCS_MAVLINK::handle_command_component_arm_disarm(); AP_Arming_Plane::disarm() refuses
        a GCS disarm while flying unless forced."""
        if p[0] == 1:
            self.armed = True
            return ACCEPTED
        if p[0] == 0:
            if self.armed and p[1] != FORCE_ARM_DISARM:
                return self._disarm_refused()
            self.armed = False
            return ACCEPTED
        return UNSUPPORTED

    def _disarm_refused(self) -> int:
        return FAILED

    def _do_set_mode(self, base_mode: float, custom_mode: float, x_m: float, y_m: float) -> int:
        """GCS_MAVLINK::_set_mode_common(): only custom modes; a refused one is FAILED."""
        base = as_int(base_mode) & 0xFF
        if base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # Plane::set_mode(const uint8_t): the number is taken as a byte
            return ACCEPTED if self._set_mode(as_int(custom_mode) & 0xFF, x_m, y_m) else FAILED
        if base == mav.MAV_MODE_FLAG_DECODE_POSITION_SAFETY:  # the safety switch
            return ACCEPTED if as_int(custom_mode) in (0, 1) else DENIED
        return DENIED

    # ----- message rates -----------------------------------------------------
    def loop_period_us(self) -> int:
        """AP_Scheduler: SCHED_LOOP_RATE, held within 50..2000 Hz, as a period in whole us."""
        rate = min(max(int(self.params["SCHED_LOOP_RATE"]), 50), 2000)
        return 1_000_000 // rate

    def _set_message_interval(self, p) -> int:
        """GCS_MAVLINK::handle_command_set_message_interval() and set_message_interval()."""
        if p[2] != 0:
            return DENIED
        msg_id, interval_us = as_int(p[0]), as_int(p[1])
        if msg_id not in self.SCHEDULABLE:
            return DENIED  # "No ap_message for mavlink id"
        if interval_us == 0:
            default = self.DEFAULT_INTERVALS_S[msg_id]
            interval_ms = 0 if default is None else int(round(default * 1000))
        elif interval_us == -1:
            interval_ms = 0
        elif interval_us < 0:
            return DENIED
        else:
            interval_ms = 1 if interval_us < 1000 else min(interval_us, 60_000_000) // 1000
        # cap_message_interval(): faster than 1.25 main-loop periods is refused, not capped
        if interval_ms != 0 and interval_ms * 800 < self.loop_period_us():
            self.notes.append((INFO, f"Requested rate for message ID {msg_id} too fast. Increase SCHED_LOOP_RATE"))
            return DENIED
        self.intervals_s[msg_id] = interval_ms / 1000 if interval_ms else None
        return ACCEPTED

    def _get_message_interval(self, msg_id: int, link) -> tuple[list, int]:
        """GCS_MAVLINK::handle_command_get_message_interval(): MESSAGE_INTERVAL, then the ACK."""
        if msg_id not in self.SCHEDULABLE:
            return [link.message_interval_encode(msg_id, 0)], FAILED  # not available
        interval = self.intervals_s.get(msg_id)
        return [link.message_interval_encode(msg_id, -1 if interval is None else int(round(interval * 1e6)))], ACCEPTED

    def _request_message(self, msg_id: int, param2: int, link) -> tuple[list, int, list]:
        """GCS_MAVLINK::handle_command_request_message(): the ACK, then the message."""
        if msg_id == mav.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            before, result = self._get_message_interval(param2, link)
            return before, result, []
        if msg_id not in self.REQUESTABLE:
            return [], self._request_refused(), []
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [], ACCEPTED, [self._version(link)]
        return [], ACCEPTED, [msg_id]

    def _request_refused(self) -> int:
        return FAILED

    # ----- parameters: the world reads ``params`` by ArduPlane's names; a vehicle publishes its own
    ALIASES: dict[str, tuple[str, float]] = {}  # published name -> (name in params, scale)

    def param_names(self) -> list[str]:
        return sorted(self.params) if not self.ALIASES else sorted(
            set(self.ALIASES) | {n for n in self.params if n.startswith("SHIM_")})

    def get_param(self, name: str) -> float:
        inner, scale = self.ALIASES.get(name, (name, 1.0))
        return self.params[inner] * scale

    def set_param(self, name: str, value: float) -> None:
        inner, scale = self.ALIASES.get(name, (name, 1.0))
        self.params[inner] = value / scale  # SYSID_THISMAV too: stored, used after a reboot

    def _param_request_read(self, msg, link) -> list:
        """GCS_MAVLINK::param_io_timer(): index -1 reads by name, else by index; an unknown name
        or index gets no answer. The reply carries the request's index (-1 for a name)."""
        names = self.param_names()
        if msg.param_index == -1:
            name = msg.param_id
            if name not in names:
                return []
            index = names.index(name) if self.PARAM_INDEX_BY_NAME else -1
        elif 0 <= msg.param_index < len(names):
            name, index = names[msg.param_index], msg.param_index
        else:
            return []
        return [self._param_value(name, index, len(names), link)]

    def _param_set(self, msg, link) -> list:
        """GCS_MAVLINK::handle_param_set(): unknown names and NaN/inf are dropped silently; a
        set is echoed by GCS::send_parameter_value() with param_index -1."""
        names = self.param_names()
        name = msg.param_id
        if name not in names or not math.isfinite(msg.param_value):
            return []
        self.set_param(name, float(msg.param_value))
        index = names.index(name) if self.PARAM_INDEX_BY_NAME else -1
        return [self._param_value(name, index, len(names), link)]

    def _param_value(self, name: str, index: int, count: int, link):
        return link.param_value_encode(name.encode(), self.get_param(name), mav.MAV_PARAM_TYPE_REAL32,
                                       count, index & 0xFFFF)

    FIRMWARE = ((4, 7, 0), 0x1209, 0x5740)  # version, USB vendor and product ids (the source read)
    FIRMWARE_TYPE = mav.FIRMWARE_VERSION_TYPE_DEV  # ArduPlane/version.h: 4.7.0-dev

    def _version(self, link):
        caps = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
        (major, minor, patch), vendor, product = self.FIRMWARE
        version = (major << 24) | (minor << 16) | (patch << 8) | self.FIRMWARE_TYPE
        return link.autopilot_version_encode(caps, version, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                             vendor, product, self.sysid, bytes(18))

    def heartbeat(self, link):
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode in (GUIDED, LOITER, CIRCLE, RTL, AUTO, TAKEOFF):
            base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED | mav.MAV_MODE_FLAG_AUTO_ENABLED
        state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        return link.heartbeat_encode(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, state)
