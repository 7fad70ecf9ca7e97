"""One driver per autopilot: what the flight does differently on ArduPlane and on PX4.

A vehicle's driver is chosen by the autopilot type of its HEARTBEAT (:func:`driver_for`),
as skybrush-server's MAVLink extension picks one driver class per autopilot; the flight
asks the driver, never ``if px4``. The SITL shim speaks as ArduPlane or as PX4 (its
heartbeat says which) and is flown by the same two drivers: a driver of its own would keep
the real ones out of every shim test. What the shim does differently, lock-step time, is
the clock's (``mav.clock.LockstepClock``), not an autopilot's. The wire's mode numbers and
parameter names are the driver's ``flavour`` (``mav.autopilots``).
"""
from __future__ import annotations

from ..mav import mav
from ..mav.autopilots import ARDUPILOT, PX4, Flavour
from ..mav.vehicle import Vehicle
from ..mission import Profile, Vehicle as VehicleSpec
from .errors import not_accepted

PREFLIGHT_RETRIES = 9       # a command or parameter read is tried this often before "no answer"


class AutopilotDriver:
    """What the flight needs of one kind of autopilot; subclassed once per kind."""

    flavour: Flavour
    profiles: frozenset[Profile] = frozenset({"attitude"})  # the setpoint profiles it flies
    # setpoints must flow before the control mode is entered, and on until the tick's take over
    streams_before_control = False
    wind_message: int | None = None   # the message of its own wind estimate, asked for the standoff law

    @property
    def name(self) -> str:
        return self.flavour.name

    @property
    def control_mode(self) -> str:
        """The mode in which it takes our setpoints."""
        return self.flavour.control_mode

    def param_name(self, meaning: str) -> str:
        """Its own name of a parameter read by meaning (``mav.autopilots.LIMITS``)."""
        return self.flavour.params[meaning][0]

    def engage(self, v: Vehicle, spec: VehicleSpec) -> None:
        """Into the control mode; RuntimeError if it is not accepted."""
        result = v.set_mode("CONTROL", retries=PREFLIGHT_RETRIES)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"vehicle {v.sysid}: {self.control_mode} {not_accepted(result)}")


class ArduPlaneDriver(AutopilotDriver):
    """ArduPlane in GUIDED: attitude or heading setpoints, the airspeed commanded once engaged."""

    flavour = ARDUPILOT
    profiles = frozenset({"attitude", "heading"})
    wind_message = mav.MAVLINK_MSG_ID_WIND   # ardupilotmega's WIND

    def engage(self, v: Vehicle, spec: VehicleSpec) -> None:
        """GUIDED first (ArduPlane refuses DO_CHANGE_SPEED outside GUIDED and AUTO), then the
        airspeed, which it also holds when it loiters; the heading profile's altitude last."""
        super().engage(v, spec)
        result = v.command(mav.MAV_CMD_DO_CHANGE_SPEED, 0, spec.airspeed_mps, -1, retries=PREFLIGHT_RETRIES)
        if result != mav.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"vehicle {v.sysid}: airspeed {spec.airspeed_mps:g} m/s in GUIDED "
                               + not_accepted(result))
        if spec.profile == "heading":  # the autopilot holds the altitude on this path
            v.send_altitude(spec.altitude_m)


class PX4Driver(AutopilotDriver):
    """PX4 in OFFBOARD: it flies our thrust, so no airspeed command; it enters OFFBOARD only once
    setpoints have been flowing, and leaves it when they stop."""

    flavour = PX4
    streams_before_control = True
    wind_message = mav.MAVLINK_MSG_ID_WIND_COV   # not streamed unless asked


# by HEARTBEAT.autopilot
DRIVERS: dict[int, AutopilotDriver] = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: ArduPlaneDriver(),
                                       mav.MAV_AUTOPILOT_PX4: PX4Driver()}


def driver_for(v: Vehicle) -> AutopilotDriver | None:
    """The driver for a vehicle's autopilot, by its heartbeat; None for one we do not fly."""
    return DRIVERS.get(v.autopilot) if v.autopilot is not None else None
