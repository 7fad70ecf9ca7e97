"""The verdict of a flight over MAVLink, and the exit code that says it.

A flight is a success only when the formation was reached with every vehicle of
the mission (a lost vehicle fails it, unless the mission's ``formation.may_lose``
names it), the target was followed to the end, and every vehicle this process
commanded was confirmed in a safe mode at the end.
"""
from __future__ import annotations

from enum import IntEnum

from .mission import Mission
from .report import formation_problems


class ExitCode(IntEnum):
    OK = 0                # formation reached, every vehicle handed back
    BAD_INPUT = 2         # a mission file, key file or option is wrong; nothing flown
    PREFLIGHT = 3         # a vehicle or the target not ready; nothing commanded
    ABORTED = 4           # the run ended early (target lost, every vehicle lost, a link error)
    NOT_REACHED = 5       # flown to the end, formation not reached
    NOT_HANDED_BACK = 6   # a vehicle's safe mode at the end was not confirmed
    INTERRUPTED = 130     # Ctrl+C or SIGTERM


SAFE_OUTCOMES = ("ok",)   # a disengage outcome that confirms the exit mode by its ACK
# outcomes whose mode the vehicle's own heartbeat confirms, left as they are: a lost vehicle back in
# another mode, and one a pilot (or its failsafe) took out of the control mode
LEFT_AS_FOUND = ("lost, left in ", "taken, left in ")


INTERRUPTED_PROBLEM = "interrupted before the mission's end"


def verdict_problems(report: dict, mission: Mission) -> list[str]:
    """Why the flight is not a success; empty when the formation was reached with everyone."""
    problems = formation_problems(report, mission)
    lost = sorted(int(vid) for vid in report.get("lost", {}) if int(vid) not in mission.may_lose)
    if lost:
        taken = sorted(int(vid) for vid in report.get("taken", {}) if int(vid) in lost)
        why = f"; {', '.join(map(str, taken))} taken by a pilot or its failsafe" if taken else ""
        problems.append(f"vehicle(s) {', '.join(map(str, lost))} lost during the run "
                        f"(formation.may_lose does not name them{why})")
    if report.get("target_lost_at_s") is not None:
        problems.append(f"target lost at {report['target_lost_at_s']:g} s")
    if report.get("aborted"):
        problems.append(f"aborted: {report['aborted']}")
    if report.get("interrupted"):
        problems.append(INTERRUPTED_PROBLEM)
    return problems


def not_handed_back(report: dict) -> dict[str, str]:
    """Vehicles whose safe mode at the end was not confirmed, with what happened instead."""
    return {vid: outcome for vid, outcome in report.get("disengage", {}).items() if outcome not in SAFE_OUTCOMES
            and not outcome.startswith(LEFT_AS_FOUND)}


def exit_code(report: dict) -> ExitCode:
    """The code for a flown report (after ``formation_reached`` and ``disengage`` are set)."""
    if report.get("interrupted"):
        return ExitCode.INTERRUPTED
    if not_handed_back(report):
        return ExitCode.NOT_HANDED_BACK
    if report.get("aborted") or report.get("target_lost_at_s") is not None:
        return ExitCode.ABORTED
    return ExitCode.OK if report.get("formation_reached") else ExitCode.NOT_REACHED
