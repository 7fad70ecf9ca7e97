"""The shim's autopilot logic, stepped in-process (deterministic, no wall clock)."""
import math

import pytest

from mavformation.mission import load_mission
from sitl_shim.mavlink import mav
from sitl_shim.world import build_world


@pytest.fixture
def world():
    w = build_world(load_mission("missions/fixed-wing/shim-test.yaml"), base_port=0)
    yield w
    for ep in w.endpoints + [w.rover.ep]:
        ep.close()


def command(world, k, cmd, *p):
    link = world.endpoints[k].link
    msg = link.command_long_encode(world.planes[k].sysid, 1, cmd, 0, *(list(p) + [0] * (7 - len(p))))
    replies = world.planes[k].handle(msg, world.t_s, world.fleet.x_m[k], world.fleet.y_m[k], link)
    return replies[0].result


def fly(world, seconds):
    for _ in range(int(round(seconds / world.dt_s))):
        world.step()


def test_rtl_orbits_home_at_the_parameter_radius(world):
    world.planes[1].params["RTL_RADIUS"] = 150.0
    assert command(world, 1, mav.MAV_CMD_DO_SET_MODE, 1, 11) == mav.MAV_RESULT_ACCEPTED
    fly(world, 120)
    d = [math.hypot(world.fleet.x_m[1], world.fleet.y_m[1])]
    for _ in range(50):
        fly(world, 1)
        d.append(math.hypot(world.fleet.x_m[1], world.fleet.y_m[1]))
    assert min(d) == pytest.approx(150, abs=2) and max(d) == pytest.approx(150, abs=2)


def test_loiter_inside_the_roll_limit(world):
    fly(world, 60)
    banks = []
    for _ in range(100):
        fly(world, 0.5)
        banks.append(abs(math.degrees(world.fleet.bank_rad[0])))
        assert math.hypot(world.fleet.x_m[0], world.fleet.y_m[0] - 400) == pytest.approx(200, abs=2)
    # a 200 m orbit at 20 m/s needs atan(V^2 / (g r)) = 11.5 deg of bank
    assert sum(banks) / len(banks) == pytest.approx(math.degrees(math.atan(400 / (9.80665 * 200))), abs=0.5)
    assert max(banks) <= 35.0


def test_guided_attitude_expires_after_guid_timeout(world):
    assert command(world, 0, mav.MAV_CMD_DO_SET_MODE, 1, 15) == mav.MAV_RESULT_ACCEPTED
    link = world.endpoints[0].link
    q = [math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0]  # 30 deg of roll
    world.planes[0].handle(link.set_attitude_target_encode(0, 1, 1, 0, q, 0, 0, 0, 0.45),
                           world.t_s, world.fleet.x_m[0], world.fleet.y_m[0], link)
    fly(world, 2.5)
    assert math.degrees(world.fleet.bank_rad[0]) == pytest.approx(30, abs=0.5)
    assert world.planes[0].steering(world.t_s, 0, 0).kind == "bank"
    fly(world, 1.0)  # 3.5 s after the last setpoint
    assert world.planes[0].steering(world.t_s, 0, 0).kind == "orbit"


def test_target_reports_with_noise_and_dropouts():
    from dataclasses import replace
    m = load_mission("missions/fixed-wing/shim-test.yaml")
    m = replace(m, target=replace(m.target, measurement=replace(m.target.measurement, dropout=0.4, noise_m=2.0)))
    w = build_world(m, base_port=0, seed=3)
    try:
        errors = []
        while w.rover.reports < 400:
            w.step()
            sent = w.rover.sent
            w.emit()
            if w.rover.sent > sent:
                tx, ty = w.rover.position(w.t_s)
                errors.append(math.hypot(w.rover.last_sent_xy[0] - tx, w.rover.last_sent_xy[1] - ty))
        assert w.rover.sent / w.rover.reports == pytest.approx(0.6, abs=0.08)
        # 2 m per axis: the 2D error's RMS is 2 sqrt(2)
        assert math.sqrt(sum(e * e for e in errors) / len(errors)) == pytest.approx(2 * math.sqrt(2), rel=0.15)
    finally:
        for ep in w.endpoints + [w.rover.ep]:
            ep.close()


def test_attitude_path_pitch_and_thrust_hold_airspeed_and_altitude(world):
    assert command(world, 2, mav.MAV_CMD_DO_SET_MODE, 1, 15) == mav.MAV_RESULT_ACCEPTED
    link, plane = world.endpoints[2].link, world.planes[2]
    v0, h0 = world.fleet.airspeed_mps[2], world.fleet.alt_m[2]

    def hold(thrust, pitch_rad, seconds):
        q = [math.cos(pitch_rad / 2), 0.0, math.sin(pitch_rad / 2), 0.0]
        for _ in range(int(seconds)):
            plane.handle(link.set_attitude_target_encode(0, 3, 1, 0, q, 0, 0, 0, thrust),
                         world.t_s, world.fleet.x_m[2], world.fleet.y_m[2], link)
            fly(world, 1.0)
    hold(0.45, 0.0, 30)  # trim thrust (TRIM_THROTTLE 45 %), level: holds both
    assert world.fleet.airspeed_mps[2] == pytest.approx(v0, abs=0.05)
    assert world.fleet.alt_m[2] == pytest.approx(h0, abs=0.5)
    hold(0.0, 0.0, 20)   # pitch 0, no thrust: the airspeed falls, as on ArduPlane
    assert world.fleet.airspeed_mps[2] < v0 - 5
    hold(0.8, math.radians(2), 10)  # thrust and a little pitch up: climbs and regains speed
    assert world.fleet.alt_m[2] > h0 + 2 and world.fleet.airspeed_mps[2] > v0 - 5
