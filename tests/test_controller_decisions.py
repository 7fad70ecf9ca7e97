"""The controller's decisions one at a time, against scripted systems over real UDP in
lock-step (tests/scripted.py): when a vehicle is lost and why, when the target is said
stale and then lost, what engage does with a refusal, and what disengage hands back.
Every time below is counted from the scripts' own periods (heartbeat 1 s, position 0.25 s)."""
from __future__ import annotations

import math

import pytest

from mission_files import MISSIONS
from mavformation.mission import load_mission
from mavformation.runtime.controller import (HANDBACK_RETRIES, PREFLIGHT_RETRIES, Controller, RunOptions,
                                             TargetLost)
from scripted import GUIDED, LOITER, Scripted, ScriptedWorld
from pymavlink.dialects.v20 import ardupilotmega as mav

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"   # vehicles 1, 2, 3; target 200


@pytest.fixture
def fly():
    """``fly(**scripts)`` -> (controller, world, log); scripts by sysid (v1, v2, v3, target)."""
    made = []

    def make(companion: int | None = None, answer_timeout_s: float = 1.0, **scripts):
        mission = load_mission(CYCLIC)
        systems = [scripts.get(f"v{v}") or Scripted(v) for v in mission.vehicle_ids]
        systems.append(scripts.get("target") or Scripted(mission.target.sysid))
        world = ScriptedWorld(systems)
        links = world.links()
        log: list[str] = []
        c = Controller(mission, {v: links[v] for v in mission.vehicle_ids}, links[mission.target.sysid],
                       RunOptions(lockstep=world.step_address, view="quiet", companion=companion,
                                  answer_timeout_s=answer_timeout_s), log=log.append)
        c.router.start()
        made.append((c, world))
        return c, world, log
    yield make
    for c, world in made:
        c.router.close()
        c.clock.close()
        world.close()


def until(c: Controller, t_s: float) -> None:
    """Step the world in the scripts' position period, so every message is received when sent."""
    while c.now_s() < t_s - 1e-9:
        c._pass_until(min(t_s, round(c.now_s() + 0.25, 6)))


def check_links(c: Controller) -> dict[int, float]:
    c._check_links([c.vehicles[v] for v in sorted(c.vehicles)], c.now_s(), c.now_s())
    return dict(c.lost_at_s)


def test_a_silent_vehicle_is_lost_three_seconds_after_it_last_said_anything(fly):
    """Alive while its autopilot says anything (at 30 % loss three heartbeats in a row do go
    missing): the last heartbeat at 9.0 s, the last position at 9.25 s."""
    c, world, log = fly(v2=Scripted(2, silent_from_s=9.5))
    until(c, 12.25)
    assert check_links(c) == {}
    until(c, 12.5)
    assert check_links(c) == {2: 12.5}
    assert any("vehicle 2: nothing heard for 3 s: lost at 12.5 s" in w for w in c.warnings), c.warnings


def test_heartbeats_without_positions_are_lost_too(fly):
    """Heard, but no position to steer by (forged, refused, or none sent) for 3 s."""
    c, world, log = fly(v3=Scripted(3, positions_until_s=5.0))   # last position 4.75 s
    until(c, 7.5)
    assert check_links(c) == {}
    until(c, 8.0)
    assert check_links(c) == {3: 8.0}
    assert any("vehicle 3: no position believed for 3.2 s" in w for w in c.warnings), c.warnings


def test_a_companion_waits_out_its_neighbours_prediction_before_dropping_it(fly):
    """Vehicle 1's companion: silent neighbour 2 is predicted for predict_neighbours_s (10 s), its own
    vehicle is lost after 3 s as from a ground station."""
    c, world, log = fly(companion=1, v2=Scripted(2, silent_from_s=9.5))
    assert c.m.predict_neighbours_s == 10.0
    until(c, 19.25)
    assert check_links(c) == {}
    until(c, 19.5)
    assert check_links(c) == {2: 19.5}


def test_the_target_is_said_stale_at_two_seconds_and_lost_at_its_limit(fly):
    c, world, log = fly(target=Scripted(200, silent_from_s=20.1))  # last report 20.0 s
    until(c, 21.75)
    c._check_target(c.now_s(), 0.0)
    assert not c.warnings
    until(c, 22.0)
    c._check_target(c.now_s(), 0.0)
    assert c.warnings == [c.warnings[0]] and "no report for 2.0 s at 22.0 s" in c.warnings[0]
    until(c, 29.75)
    c._check_target(c.now_s(), 0.0)  # warned once, not again
    assert len(c.warnings) == 1 and c.m.target.lost_after_s == 10.0
    until(c, 30.0)
    with pytest.raises(TargetLost, match="no report for 10.0 s"):
        c._check_target(c.now_s(), 0.0)
    assert c.target_lost_at_s == 30.0


def _mode_commands(s: Scripted) -> list[int]:
    return [int(p[1]) for cmd, p in s.commands if cmd == mav.MAV_CMD_DO_SET_MODE]


def test_engage_stops_at_the_first_refusal_and_names_it(fly):
    v2 = Scripted(2, refuse_modes={GUIDED})
    c, world, log = fly(v2=v2)
    until(c, 1.0)
    with pytest.raises(RuntimeError, match="vehicle 2: GUIDED refused"):
        c.engage()
    v1, v3 = world.systems[1], world.systems[3]
    assert _mode_commands(v1) == [GUIDED] and v1.mode == GUIDED
    speeds = [p[1] for cmd, p in v1.commands if cmd == mav.MAV_CMD_DO_CHANGE_SPEED]
    assert speeds == [c.specs[1].airspeed_mps]          # the airspeed only once in GUIDED
    assert _mode_commands(v2) == [GUIDED] and not any(cmd == mav.MAV_CMD_DO_CHANGE_SPEED for cmd, _ in v2.commands)
    assert v3.commands == []                             # nothing after the refusal


def test_disengage_hands_back_what_it_can_and_says_why_not(fly):
    """1 refuses LOITER; 2 is lost and silent (left to its failsafe, not commanded); 3 is lost for
    want of positions but still heard in GUIDED: handed back."""
    c, world, log = fly(v1=Scripted(1, mode=GUIDED, refuse_modes={LOITER}),
                        v2=Scripted(2, mode=GUIDED, silent_from_s=4.5),
                        v3=Scripted(3, mode=GUIDED, positions_until_s=2.0))
    until(c, 8.0)
    assert check_links(c) == {2: 8.0, 3: 8.0}   # silent since 4.0 s; no position since 1.75 s
    outcome = c.disengage()
    assert outcome == {1: "refused (MAV_RESULT_DENIED)", 2: "lost, not heard", 3: "ok"}
    assert _mode_commands(world.systems[1]) == [LOITER] and _mode_commands(world.systems[2]) == []
    assert world.systems[3].mode == LOITER


def test_the_hand_back_outlasts_a_lossy_radio_and_runs_side_by_side(fly):
    """1 never answers: "no answer" after exactly HANDBACK_RETRIES + 1 tries; 2's first twelve mode
    commands are lost (more than preflight's ten tries): still handed back; 3 answers at once. The
    three are commanded side by side: 2 and 3 hear their first command before 1 its second."""
    # a try waits 0.1 s (--answer-timeout): what is counted is tries
    c, world, log = fly(answer_timeout_s=0.1, v1=Scripted(1, mode=GUIDED, unanswered=math.inf),
                        v2=Scripted(2, mode=GUIDED, unanswered=12), v3=Scripted(3, mode=GUIDED))
    until(c, 2.0)
    outcome = c.disengage()
    assert outcome == {1: "no answer", 2: "ok", 3: "ok"}
    v1, v2, v3 = (world.systems[v] for v in (1, 2, 3))
    assert _mode_commands(v1) == [LOITER] * (HANDBACK_RETRIES + 1) and v1.mode == GUIDED
    assert len(_mode_commands(v2)) >= 13 and v2.mode == LOITER   # a late ACK may cost one more try
    assert _mode_commands(v3)[:1] == [LOITER] and v3.mode == LOITER
    assert max(v2.command_times[0], v3.command_times[0]) < v1.command_times[1]
    assert PREFLIGHT_RETRIES + 1 < 13 <= HANDBACK_RETRIES + 1   # 2 outlasts what preflight would try


def _tick_until(c: Controller, f, t_s: float) -> None:
    """The controller's own tick at the mission's step, the world stepped to each tick's time."""
    while c.now_s() < t_s - 1e-9:
        c._pass_until(round(c.now_s() + c.m.step_s, 6))
        c._tick(f, c.now_s())


def test_a_vehicle_a_pilot_switched_out_of_guided_is_no_longer_commanded(fly):
    """Vehicle 2's heartbeat shows MANUAL from 5.0 s on (another ground station switched it): from
    the tick that reads it no setpoint goes to it, the plan drops it, and disengage sends it nothing
    while 1 and 3 go to LOITER."""
    from mavformation.runtime.controller import Flight
    from scripted import MANUAL
    c, world, log = fly(**{f"v{v}": Scripted(v, mode=GUIDED) for v in (1, 2, 3)})
    until(c, 1.0)
    f = Flight(c.m, [c.vehicles[v] for v in c.m.vehicle_ids], c.own, {}, c.now_s())
    _tick_until(c, f, 4.5)
    v2 = world.systems[2]
    assert v2.received.count("SET_ATTITUDE_TARGET") > 10 and c.taken == {}
    v2.mode = MANUAL          # its next heartbeat, at 5.0 s, says so
    _tick_until(c, f, 5.0)
    assert c.taken == {2: (4.0, "MANUAL")}  # mission time: the flight began at 1.0 s
    assert any(w.startswith("vehicle 2: left GUIDED for MANUAL at 4.0 s (another ground station or its "
                            "failsafe): no longer commanded; the formation re-forms without it") for w in c.warnings)
    sent_by_then = len(v2.received)
    _tick_until(c, f, 8.0)
    assert v2.received[sent_by_then:] == []                      # not one setpoint more
    assert f.life is not None and f.life.plan.active.tolist() == [True, False, True]
    # 1 went on being flown: the 3 s since, at the mission's 4 Hz, on top of what 2 had by then
    assert world.systems[1].received.count("SET_ATTITUDE_TARGET") >= v2.received.count("SET_ATTITUDE_TARGET") + 11
    assert c._report()["taken"] == {"2": {"at_s": 4.0, "mode": "MANUAL"}} and c._report()["lost"] == {"2": 4.0}
    outcome = c.disengage()
    assert outcome == {1: "ok", 2: "taken, left in MANUAL", 3: "ok"}
    assert v2.received[sent_by_then:] == [] and v2.mode == MANUAL  # no mode command, nothing at all
    assert world.systems[1].mode == LOITER and world.systems[3].mode == LOITER
