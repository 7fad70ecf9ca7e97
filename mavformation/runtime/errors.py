"""How a run fails, and how a command's MAV_RESULT is said: shared by every part of the controller."""
from __future__ import annotations

from ..mav import mav


class PreflightError(RuntimeError):
    """The vehicles or the target are not ready; nothing was commanded."""


class TargetLost(RuntimeError):
    """No target report for the mission's ``target.lost_after_s``: the safe action ends the run."""


def not_accepted(result: int | None) -> str:
    """How a command that was not ACCEPTED ended: never answered, or refused with its MAV_RESULT."""
    return "not answered" if result is None else f"refused ({result_name(result)})"


def result_name(result: int) -> str:
    entry = mav.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)
