"""The hand-over: each commanded vehicle taken into its control mode (engage, with the lead-in
of setpoints an autopilot may need first), and given back in the exit mode at the end
(disengage), each command's ACK checked, whatever ended the run."""
from __future__ import annotations

import threading
import time

import numpy as np

from ..mav import mav
from ..mav.clock import ControllerClock, LockstepClock
from ..mav.vehicle import Vehicle, send_attitudes
from .errors import result_name
from .health import Health
from .preflight import Preflight
from .station import Station, side_by_side

OFFBOARD_LEAD_S = 1.2       # PX4 enters OFFBOARD only after setpoints have flowed for a second
HOLD_PERIOD_S = 0.05        # the hold stream's period (vehicle time): well above PX4's 2 Hz floor
# the hand-back is the last word, and tried longer: at 30 % loss each way a try goes unanswered
# half the time, and ten tries left about one vehicle in 800 unconfirmed (seen once in CI); thirty
# leave one in 600 million
HANDBACK_RETRIES = 29
HANDBACK_HEARD_S = 2.0      # vehicle seconds to hear each handed-back vehicle say its exit mode (heartbeats: 1 Hz)


class HoldStream:
    """Wings-level setpoints at trim thrust, sent from a thread while the vehicles are engaged.

    PX4 enters OFFBOARD only once setpoints have been flowing, and leaves it when they
    stop, so they must flow before the mode change and until the control loop's own
    take over; sent every ``HOLD_PERIOD_S`` of vehicle time.
    """

    def __init__(self, vehicles: list[Vehicle], trim_throttle: list[float], clock: ControllerClock | LockstepClock):
        self.vehicles, self.clock = vehicles, clock
        self._level, self._trim = np.zeros(len(vehicles)), np.array(trim_throttle)  # wings level at trim
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hold-stream", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            send_attitudes(self.vehicles[0].router, self.vehicles, self._level, self._level, self._trim,
                           int(self.clock.now_s() * 1000))
            self._stop.wait(self.clock.wall_wait_s(HOLD_PERIOD_S))


class HandOver:
    """Engage and disengage; the hold stream between the two, until the tick's setpoints take over."""

    def __init__(self, station: Station, preflight: Preflight, health: Health):
        self.st, self.preflight, self.health = station, preflight, health
        self.keepalive: HoldStream | None = None

    def engage(self) -> None:
        """The lead-in first for the autopilots whose driver needs setpoints flowing, then each
        vehicle into its control mode by its driver (ArduPlane's airspeed with it)."""
        st = self.st
        streamed = [vid for vid in sorted(st.own) if st.driver(vid).streams_before_control]
        if streamed and st.clock.lockstep:
            self._lead_in([st.vehicles[vid] for vid in streamed])
        elif streamed:
            self.keepalive = HoldStream([st.vehicles[vid] for vid in streamed],
                                        [self.preflight.limits[vid]["trim_throttle"] for vid in streamed], st.clock)
            self.keepalive.start()
            time.sleep(st.clock.wall_wait_s(OFFBOARD_LEAD_S))
        for vid in sorted(st.own):
            st.driver(vid).engage(st.vehicles[vid], st.specs[vid])
        modes = sorted({st.driver(vid).control_mode for vid in st.own})
        st.log(f"engaged: vehicle(s) {sorted(st.own)} in {'/'.join(modes)} at the mission airspeed")

    def _lead_in(self, vehicles: list[Vehicle]) -> None:
        """Lock-step: the hold stream's setpoints sent tick by tick as the world steps."""
        st = self.st
        t = st.clock.now_s()
        level = np.zeros(len(vehicles))
        trim = np.array([self.preflight.limits[v.sysid]["trim_throttle"] for v in vehicles])
        for k in range(int(round(OFFBOARD_LEAD_S / HOLD_PERIOD_S))):
            send_attitudes(st.router, vehicles, level, level, trim, int(st.clock.now_s() * 1000))
            st.pass_until(t + (k + 1) * HOLD_PERIOD_S)

    def stop_keepalive(self) -> None:
        """The hold stream stopped, if it runs: the tick's setpoints take over, or the run ends."""
        if self.keepalive is not None:
            self.keepalive.stop()
            self.keepalive = None

    def disengage(self) -> dict[int, str]:
        """Every vehicle to the exit mode, side by side (at most ``CONFIGURE_AT_ONCE`` at a time:
        one after another, a lossy radio's unanswered tries added up vehicle by vehicle); returns
        each one's outcome (retried, ACK checked), in vehicle order."""
        st = self.st
        vids = [vid for vid in st.vehicles if vid in st.own]
        commanded: list[int] = []  # sent the exit mode: their streams go back as they were, last
        outcome = dict(zip(vids, side_by_side(lambda vid: self._hand_back(vid, commanded), vids)))
        # heard at the radio's budget: the streams put back first made the wait cost the radio
        # (cyclic-three's whole .tlog then went 500.3 B/s down, over its 500)
        self._hear_exit_modes([vid for vid, o in outcome.items() if o == "ok"])
        side_by_side(self.preflight.restore_streams, sorted(commanded))
        st.log("disengaged to " + st.opt.exit_mode + ": " +
               ", ".join(f"vehicle {vid} {o}" for vid, o in outcome.items()))
        return outcome

    def _hear_exit_modes(self, vids: list[int]) -> None:
        """After the ACKs, each vehicle's next heartbeat, in its exit mode (``HANDBACK_HEARD_S`` of
        vehicle time at most): the ground stations on ``--out`` are relayed it before the run
        closes them, and so see the mode each vehicle was left in (lock-step: the world steps)."""
        st = self.st
        end = st.now_s() + HANDBACK_HEARD_S
        while any(st.vehicles[vid].in_control_mode() for vid in vids) and st.now_s() < end:
            st.pass_until(min(st.now_s() + 0.1, end))

    def _hand_back(self, vid: int, commanded: list[int]) -> str:
        """One vehicle to the exit mode, unless a pilot has it or it is lost and not in our mode
        (``commanded``: it is added there when the exit mode is sent)."""
        v = self.st.vehicles[vid]
        if vid in self.health.taken:  # the pilot's now: no mode command, nothing at all
            return f"taken, left in {v.mode_name}"
        if vid in self.health.lost_at_s:
            # a lost vehicle is left to its own failsafe unless it is back and still waits in its control mode
            if not self.st.heard(v):
                return "lost, not heard"
            if not v.in_control_mode():
                return f"lost, left in {v.mode_name}"
        commanded.append(vid)  # list.append: one at a time under the GIL, from side_by_side's threads
        result = v.set_mode(self.st.opt.exit_mode, retries=HANDBACK_RETRIES)
        return "ok" if result == mav.MAV_RESULT_ACCEPTED else (
            "no answer" if result is None else f"refused ({result_name(result)})")
