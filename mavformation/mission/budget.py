"""What a mission will cost each vehicle's radio link, in bytes a second, before it flies.

Counted from the mission's own rates and the frames `run` sends and asks for (docs/radio.md):
each message's MAVLink 2 frame, unsigned, as it crosses the link (pymavlink trims a payload's
zero tail, so the fields that are zero in flight are not counted: SET_ATTITUDE_TARGET's
``thrust_body`` extension). ``tests/test_budget.py`` checks the sizes against frames packed by
pymavlink, and the whole figure against what the report counts in a flight over the shim.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from .spec import Mission, Vehicle

# MAVLink 2 frame bytes, unsigned: 10 header + payload + 2 CRC; signing adds SIGNATURE_B a frame
# with the fields a flying vehicle sends (VFR_HUD's throttle under 256, WIND's vertical speed 0 and
# COMMAND_LONG's confirmation 0 lose their zero top bytes; TIMESYNC's stamps may lose more)
FRAME_B: Final = {"GLOBAL_POSITION_INT": 40, "ATTITUDE": 40, "VFR_HUD": 31, "HEARTBEAT": 21,
                  "SET_ATTITUDE_TARGET": 51, "COMMAND_LONG": 44, "TIMESYNC": 28, "WIND": 20, "WIND_COV": 52,
                  # as PX4 sends them, with fields this pymavlink's dialect lacks (counted in its .tlog)
                  "MISSION_CURRENT": 18, "HOME_POSITION": 66}
SIGNATURE_B: Final = 13
RADIO_BUDGET_BPS: Final = 500.0     # a vehicle's share each way of a 57.6 kbit/s radio, several vehicles to it
HEARTBEAT_HZ: Final = 1.0           # both ways: the autopilot's and the ground station's
TIMESYNC_EVERY_S: Final = 5.0       # the controller's round-trip request, and its answer
HEADING_HZ: Final = 4.0             # the heading profile's GUIDED_CHANGE_HEADING (runtime/flight.py)


@dataclass(frozen=True)
class LinkBudget:
    """One vehicle's link: B/s down (vehicle to ground) and up, by message."""
    down_by_message: dict[str, float]
    up_by_message: dict[str, float]

    @property
    def down_Bps(self) -> float:
        return sum(self.down_by_message.values())

    @property
    def up_Bps(self) -> float:
        return sum(self.up_by_message.values())

    def signed(self) -> "LinkBudget":
        """The same frames, each carrying a signature."""
        def more(rates: dict[str, float]) -> dict[str, float]:
            return {k: v * (FRAME_B[k] + SIGNATURE_B) / FRAME_B[k] for k, v in rates.items()}
        return LinkBudget(more(self.down_by_message), more(self.up_by_message))


# what PX4 sends on its onboard link whatever its streams, B/s, as its SIH's .tlog counted them
# (docs/radio.md): MISSION_CURRENT at 1 Hz, still sent after its stop; HOME_POSITION at 0.5 Hz, kept
# (an event to the controller)
PX4_OWN_BPS: Final = {"MISSION_CURRENT": 1.0 * FRAME_B["MISSION_CURRENT"],
                      "HOME_POSITION": 0.5 * FRAME_B["HOME_POSITION"]}


def link_budget(mission: Mission, vehicle: Vehicle) -> LinkBudget:
    """What `run` asks of ``vehicle`` and sends it while flying, B/s, unsigned.

    The wind estimate, asked only by the standoff law, is ArduPilot's WIND or PX4's larger
    WIND_COV, by the vehicle's ``airframe.autopilot``; on PX4, PX4_OWN_BPS too. Not counted:
    commands (engage, hand-back), ArduPilot's own TIMESYNC every 10 s (3 B/s)."""
    t, px4 = vehicle.telemetry, vehicle.airframe.autopilot == "px4"
    down = {"GLOBAL_POSITION_INT": t.position_hz * FRAME_B["GLOBAL_POSITION_INT"],
            "ATTITUDE": t.attitude_hz * FRAME_B["ATTITUDE"],
            "VFR_HUD": t.airspeed_hz * FRAME_B["VFR_HUD"],
            "HEARTBEAT": HEARTBEAT_HZ * FRAME_B["HEARTBEAT"],
            "TIMESYNC": FRAME_B["TIMESYNC"] / TIMESYNC_EVERY_S}
    if mission.tracking.law == "standoff":
        wind = "WIND_COV" if px4 else "WIND"
        down[wind] = t.wind_hz * FRAME_B[wind]
    if px4:
        down.update(PX4_OWN_BPS)
    setpoints = (("COMMAND_LONG", HEADING_HZ) if vehicle.profile == "heading"
                 else ("SET_ATTITUDE_TARGET", min(t.setpoint_hz, 1.0 / mission.step_s)))
    up = {setpoints[0]: setpoints[1] * FRAME_B[setpoints[0]],
          "HEARTBEAT": HEARTBEAT_HZ * FRAME_B["HEARTBEAT"],
          "TIMESYNC": FRAME_B["TIMESYNC"] / TIMESYNC_EVERY_S}
    return LinkBudget(down, up)


def _costliest(mission: Mission) -> tuple[LinkBudget, str]:
    """The costliest vehicle's link, and who it is: "each vehicle" if they all cost the same."""
    budgets = [(link_budget(mission, v), v.id) for v in mission.vehicles]
    b, vid = max(budgets, key=lambda bv: (max(bv[0].down_Bps, bv[0].up_Bps), -bv[1]))
    same = len({(round(x.down_Bps), round(x.up_Bps)) for x, _ in budgets}) == 1
    return b, "each vehicle" if same else f"vehicle {vid}, the costliest,"


def budget_line(mission: Mission) -> str:
    """check's line: the costliest vehicle's link, unsigned and signed."""
    b, who = _costliest(mission)
    s = b.signed()
    return (f"radio: {who} {b.down_Bps:.0f} B/s down, {b.up_Bps:.0f} B/s up "
            f"({s.down_Bps:.0f} / {s.up_Bps:.0f} signed)")


def over_budget(mission: Mission) -> str | None:
    """A warning if a vehicle's link, unsigned, needs more than RADIO_BUDGET_BPS either way."""
    b, who = _costliest(mission)
    need = max(b.down_Bps, b.up_Bps)
    if need <= RADIO_BUDGET_BPS:
        return None
    return (f"telemetry: {who.rstrip(',')} needs {need:.0f} B/s on its link, over the "
            f"{RADIO_BUDGET_BPS:.0f} B/s a shared telemetry radio gives a vehicle: fine on a network, "
            "too much for a SiK radio (lower the telemetry block's rates: docs/radio.md)")
