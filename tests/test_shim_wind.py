"""The shim's wind: the mission's (steady plus gusts, sitl_shim/air.py), flown, and streamed as
the autopilots stream their own estimate of it (ArduPilot's WIND, PX4's WIND_COV).

- WIND and WIND_COV against pymavlink's own message definitions (its XML), and the shim's
  packed frames against pymavlink's packing;
- the gusts: a function of simulated time and the mission's seed alone, whatever the steps,
  the skips of a late real-time world and the cut of a split one;
- over real UDP, a pymavlink client that asks for WIND (SET_MESSAGE_INTERVAL,
  REQUEST_DATA_STREAM) and WIND_COV and reads back the mission's wind; GLOBAL_POSITION_INT's
  ground velocity is the air velocity (VFR_HUD's airspeed along ATTITUDE's yaw, times
  SHIM_EAS2TAS) plus the wind; with gusts, the wind streamed moves, lock-step and real time.
"""
import math
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from shim_client import Client, Shim, Stepper, command, handle, mavutil
from mavformation.mission import Wind, load_mission
from mavformation.wind import WindField, wind_from_deg
from sitl_shim import wire
from sitl_shim.air import Air
from sitl_shim.autopilot import REQUESTABLE, SCHEDULABLE, STREAMS, WIND, WIND_COV
from sitl_shim.mavlink import mav
from sitl_shim.px4 import Px4Plane
from sitl_shim.world import build_world

MAVLINK = mavutil.mavlink
DEFINITIONS = Path(mav.__file__).parent   # pymavlink's dialects, with the XML they were generated from
EAST, NORTH = 5.0, -3.0   # a wind moving east-south-east: from 300.96 deg (WNW), 5.83 m/s

MISSION = """\
name: shim-wind
duration_s: 120
orbit_rate_rps: 0.1
home: {{lat_deg: -35.363262, lon_deg: 149.165237, alt_m: 584}}
wind: {{east_mps: {east}, north_mps: {north}, gust_sd_mps: {sd}, gust_tau_s: 3, seed: {seed}}}
vehicles:
  - {{id: 1, orbit_m: 200, roll_limit_deg: 35, altitude_m: 120, start: {{x_m: 0, y_m: 400, heading_deg: 90}},
     airframe: {{eas2tas: 1.07}}}}
  - {{id: 2, orbit_m: 200, roll_limit_deg: 35, altitude_m: 120, start: {{x_m: 400, y_m: 0, heading_deg: 180}}}}
  - {{id: 3, orbit_m: 200, roll_limit_deg: 35, altitude_m: 140, start: {{x_m: 0, y_m: -400, heading_deg: 270}},
     airframe: {{autopilot: px4, eas2tas: 1.07}}}}
target:
  motion:
    - {{duration_s: 120, speed_mps: 3, heading_deg: 45}}
  measurement: {{rate_hz: 5, noise_m: 1.0, dropout: 0.0}}
formation:
  layers:
    - {{name: ring, law: cyclic, members: [1, 2, 3]}}
"""


def mission_file(tmp_path, sd=0.0, seed=7, east=EAST, north=NORTH) -> str:
    path = tmp_path / f"wind-{sd:g}-{seed}.yaml"
    path.write_text(MISSION.format(east=east, north=north, sd=sd, seed=seed))
    return str(path)


def closing(world):
    for ep in world.endpoints + [rv.ep for rv in world.rovers]:
        ep.close()


def f32(x):
    return float(np.float32(x))


# ----- the messages, against pymavlink's definitions ---------------------------------------------

def definition(xml: str, msg_id: int):
    root = ET.parse(DEFINITIONS / xml).getroot()
    return next(m for m in root.iter("message") if int(m.get("id")) == msg_id)


def fields(message) -> list[tuple[str, str, str, str]]:
    return [(f.get("name"), f.get("type"), f.get("units"), f.text or "") for f in message.iter("field")]


def test_wind_and_wind_cov_are_pymavlinks_messages():
    """ardupilotmega.xml's WIND (168) and common.xml's WIND_COV (231), as the shim fills them:
    WIND's direction is where the wind comes *from*, WIND_COV's wind_x north and wind_y east."""
    wind = definition("ardupilotmega.xml", 168)
    assert wind.get("name") == "WIND" and WIND == 168
    (d, s, z) = fields(wind)
    assert d[:3] == ("direction", "float", "deg") and "coming from" in d[3]
    assert s[:3] == ("speed", "float", "m/s") and z[:3] == ("speed_z", "float", "m/s")
    cov = definition("common.xml", 231)
    assert cov.get("name") == "WIND_COV" and WIND_COV == 231
    got = fields(cov)
    assert [f[0] for f in got] == ["time_usec", "wind_x", "wind_y", "wind_z", "var_horiz", "var_vert", "wind_alt",
                                   "horiz_accuracy", "vert_accuracy"]
    assert got[0][1] == "uint64_t" and all(f[1] == "float" for f in got[1:])
    assert "North" in got[1][3] and "East" in got[2][3] and "down" in got[3][3] and "MSL" in got[6][3]
    # the dialect the shim encodes with is generated from these definitions
    for cls, xml_fields in ((mav.MAVLink_wind_message, fields(wind)), (mav.MAVLink_wind_cov_message, got)):
        assert cls.fieldnames == [f[0] for f in xml_fields]
        assert [cls.fieldunits_by_name.get(f[0]) for f in xml_fields] == [f[2] for f in xml_fields]


def test_wind_reads_back_as_the_missions_wind_in_pymavlink(tmp_path):
    """World._wind_fields through pymavlink's encoder and decoder: east 5, north -3 is WIND
    direction -59.04 (ArduPilot's degrees(atan2f(-wind.y, -wind.x)), not wrapped), i.e. from
    300.96 deg, at 5.83 m/s; WIND_COV north -3, east 5 at the vehicle's AMSL altitude."""
    world = build_world(load_mission(mission_file(tmp_path)), base_port=0)
    try:
        link = mav.MAVLink(None, 1, 1)
        decode = lambda msg: mav.MAVLink(None).decode(bytearray(msg.pack(link)))
        w = decode(world._telemetry(0, WIND, link))
        assert w.direction == pytest.approx(math.degrees(math.atan2(-5, 3)), abs=1e-4)
        assert w.direction == pytest.approx(-59.036, abs=1e-3)
        assert w.direction % 360 == pytest.approx(wind_from_deg(EAST, NORTH), abs=1e-4)
        assert w.direction % 360 == pytest.approx(300.964, abs=1e-3)
        assert w.speed == pytest.approx(math.hypot(5, 3), abs=1e-5) and w.speed_z == 0.0
        c = decode(world._telemetry(2, WIND_COV, link))
        assert (c.wind_x, c.wind_y, c.wind_z) == (NORTH, EAST, 0.0)
        assert c.wind_alt == pytest.approx(world.frame.alt_m + 140.0, abs=0.01)
        assert c.var_horiz == 0.0 and c.var_vert == 0.0 and c.horiz_accuracy == 0.0 and c.vert_accuracy == 0.0
        assert c.time_usec == int(world.planes[2].boot_s(world.t_s) * 1e6)   # PX4: hrt, since boot
    finally:
        closing(world)


def test_the_packed_wind_frames_are_pymavlinks(tmp_path):
    """The streamed WIND and WIND_COV (World._packed, wire.frame) byte for byte as pymavlink packs
    World._telemetry's message, in gusts over a minute of flight."""
    world = build_world(load_mission(mission_file(tmp_path, sd=1.5)), base_port=0)
    try:
        for _ in range(60):
            for _ in range(50):
                world.step()
            for k, msg_id in ((0, WIND), (2, WIND_COV)):
                ours, theirs = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 1, 1)
                packer, payload = world._packed(k, world.planes[k], msg_id, world.endpoints[k], [])
                assert wire.frame(ours, packer.msg_id, packer.crc_extra, payload) == \
                    bytes(world._telemetry(k, msg_id, theirs).pack(theirs))
    finally:
        closing(world)


# ----- which autopilot sends which, and when asked --------------------------------------------

def test_wind_is_ardupilots_extra3_stream_and_wind_cov_pxs_when_asked(tmp_path):
    """ArduPlane: WIND at 1 Hz (SRn_EXTRA3), in EXTRA3 for REQUEST_DATA_STREAM; no WIND_COV
    ("No ap_message for mavlink id": DENIED). PX4: WIND_COV only after SET_MESSAGE_INTERVAL; WIND
    is not PX4's (FAILED, REQUEST_MESSAGE DENIED)."""
    world = build_world(load_mission(mission_file(tmp_path)), base_port=0)
    try:
        ardu, px4 = world.planes[0], world.planes[2]
        assert isinstance(px4, Px4Plane) and not isinstance(ardu, Px4Plane)
        assert WIND in STREAMS[MAVLINK.MAV_DATA_STREAM_EXTRA3] and WIND in SCHEDULABLE and WIND_COV not in REQUESTABLE
        assert ardu.intervals_s[WIND] == 1.0 and WIND_COV not in ardu.intervals_s
        assert px4.intervals_s[WIND_COV] is None and WIND not in px4.intervals_s
        assert command(world, 0, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND_COV, 100_000) == MAVLINK.MAV_RESULT_DENIED
        assert command(world, 0, MAVLINK.MAV_CMD_REQUEST_MESSAGE, WIND_COV) == MAVLINK.MAV_RESULT_FAILED
        link = world.endpoints[0].link
        handle(world, 0, link.request_data_stream_encode(1, 1, MAVLINK.MAV_DATA_STREAM_EXTRA3, 4, 1))
        assert ardu.intervals_s[WIND] == 0.25
        assert command(world, 2, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND, 100_000) == MAVLINK.MAV_RESULT_FAILED
        assert command(world, 2, MAVLINK.MAV_CMD_REQUEST_MESSAGE, WIND) == MAVLINK.MAV_RESULT_DENIED
        handle(world, 2, link.request_data_stream_encode(3, 1, MAVLINK.MAV_DATA_STREAM_EXTRA3, 4, 1))
        assert WIND not in px4.intervals_s   # a data stream gives PX4 no ardupilotmega message
        assert command(world, 2, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND_COV, 200_000) == MAVLINK.MAV_RESULT_ACCEPTED
        assert px4.intervals_s[WIND_COV] == 0.2
        assert command(world, 2, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND_COV, 0) == MAVLINK.MAV_RESULT_ACCEPTED
        assert px4.intervals_s[WIND_COV] is None   # "0: the default", which is off
    finally:
        closing(world)


# ----- the gusts: simulated time and the seed, nothing else ---------------------------------

GUSTY = Wind(EAST, NORTH, gust_sd_mps=1.5, gust_tau_s=3.0, seed=11)


def test_the_air_is_windfields_series_on_the_step_grid():
    """Sample k of WindField(wind, dt) is the wind over [k dt, (k+1) dt); the estimate is its
    first-order low-pass (tau 2 s), which in steady air is the wind itself."""
    dt = 0.02
    east, north = WindField(GUSTY, dt).series(1000)
    air = Air(GUSTY, dt)
    est = np.array(air.estimate)
    a = 1 - math.exp(-dt / 2.0)
    for k in range(1, 1000):
        truth = air.at(k * dt)
        est = est + a * (np.array([east[k - 1], north[k - 1]]) - est)
        assert truth == (east[k], north[k])
        assert air.estimate == pytest.approx(tuple(est), abs=1e-12)
    assert air.at(999 * dt + 0.019) == (east[999], north[999])   # within the sample
    steady = Air(Wind(EAST, NORTH), dt)
    assert steady.at(12.34) == steady.estimate == (EAST, NORTH)


def test_gusts_follow_simulated_time_whatever_the_steps(tmp_path):
    """The same mission seed meets the same gusts at the same simulated time: on the grid, in the
    uneven steps of lock-step (a last, shorter step lands on each STEP's time), and after a
    real-time world's skip ahead. Another seed meets others."""
    m = load_mission(mission_file(tmp_path, sd=1.5))
    worlds = [build_world(m, base_port=0) for _ in range(2)]
    try:
        uneven, skipping = worlds
        stops = np.cumsum(np.random.default_rng(3).uniform(0.003, 0.09, 400))
        seen = []
        for until in stops:
            while uneven.t_s < until - 1e-9:
                uneven.step(min(uneven.dt_s, until - uneven.t_s))
            seen.append((uneven.t_s, uneven.wind, uneven.air.estimate))
        dt = uneven.dt_s
        east, north = WindField(m.wind, dt).series(int(stops[-1] / dt) + 2)
        check = Air(m.wind, dt)
        for t, truth, est in seen:
            k = int(math.floor(t / dt + 1e-6))
            assert truth == (east[k], north[k])
            assert check.at(t) == truth and check.estimate == pytest.approx(est, abs=1e-12)
        assert len({truth for _, truth, _ in seen}) > 300   # they moved
        skipping.step()
        skipping.t_s = 7.5        # a real-time world more than 1 s behind jumps to the wall's time
        skipping.step()
        check = Air(m.wind, skipping.dt_s)
        assert check.at(skipping.t_s) == skipping.wind and check.estimate == skipping.air.estimate
        assert Air(replace(m.wind, seed=12), check.step_s).at(5.0) != Air(m.wind, check.step_s).at(5.0)
    finally:
        for w in worlds:
            closing(w)


def test_a_split_world_meets_the_wholes_gusts(tmp_path):
    m = load_mission(mission_file(tmp_path, sd=1.5))
    whole = build_world(m, base_port=0)
    try:
        parts = [whole.part(np.array([0, 1]), True), whole.part(np.array([2]), False)]
        for _ in range(300):
            whole.step()
            for p in parts:
                p.step()
                assert p.wind == whole.wind and p.air.estimate == whole.air.estimate
        assert whole.wind != Air(m.wind, whole.dt_s).truth   # 6 s on: the gust has moved
    finally:
        closing(whole)


def test_wind_given_on_the_command_line_replaces_the_steady_part_only(tmp_path):
    m = load_mission(mission_file(tmp_path, sd=1.5))
    for wind, steady in ((None, (EAST, NORTH)), ((0.0, 0.0), (0.0, 0.0)), ((-2.0, 4.5), (-2.0, 4.5))):
        world = build_world(m, base_port=0, wind=wind)
        try:
            spec = world.air.spec
            assert (spec.east_mps, spec.north_mps) == steady
            assert (spec.gust_sd_mps, spec.gust_tau_s, spec.seed) == (1.5, 3.0, 7)
        finally:
            closing(world)
    calm = build_world(None, 2, base_port=0)
    try:
        assert calm.wind == (0.0, 0.0) and calm.air.spec == Wind()
    finally:
        closing(calm)


@pytest.mark.parametrize("spec,why", [("5", "expected EAST,NORTH"), ("a,b", "expected EAST,NORTH"),
                                      ("nan,0", "finite"), ("60,1", "at most 60")])
def test_a_bad_wind_is_a_one_line_error(spec, why):
    p = subprocess.run([sys.executable, "-m", "sitl_shim", "--vehicles", "1", "--base-port", "0", "--wind", spec],
                       capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and why in p.stderr and "Traceback" not in p.stderr


# ----- over real UDP, in lock-step ---------------------------------------------------------------

def from_sys(sysid):
    return lambda m: m.get_srcSystem() == sysid


def collect(clients, step, kind, seconds, dt_s=0.02):
    """Every ``kind`` each client's vehicle sent while the world stepped ``seconds``, by sysid."""
    for c in clients.values():
        c.drain()
    got: dict[int, list] = {sysid: [] for sysid in clients}
    for _ in range(int(round(seconds / dt_s))):
        step.by(dt_s)
        for sysid, c in clients.items():
            c.heartbeat()
            while (m := c.conn.recv_match(blocking=False)) is not None:
                if m.get_type() == kind and m.get_srcSystem() == sysid:
                    got[sysid].append(m)
    return got


def requested(c, sysid, kind):
    """REQUEST_MESSAGE of ``kind``: sent at once, from the frozen world's state."""
    assert c.command(sysid, MAVLINK.MAV_CMD_REQUEST_MESSAGE, getattr(MAVLINK, f"MAVLINK_MSG_ID_{kind}")) == 0
    return c.wait(kind, condition=from_sys(sysid))


def eas2tas(c, sysid):
    c.drain()
    c.mav.param_request_read_send(sysid, 1, b"SHIM_EAS2TAS", -1)
    return c.wait("PARAM_VALUE", condition=lambda m: m.param_id == "SHIM_EAS2TAS").param_value


def ground_less_air(c, sysid, tas_per_ias):
    """GLOBAL_POSITION_INT's ground velocity less the air velocity (VFR_HUD airspeed times
    eas2tas, along ATTITUDE's yaw, level by its pitch), at one frozen moment: (east, north)."""
    pos, att, hud = (requested(c, sysid, kind) for kind in ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD"))
    assert pos.time_boot_ms == att.time_boot_ms
    air = hud.airspeed * tas_per_ias * math.cos(att.pitch)
    return pos.vy / 100 - air * math.sin(att.yaw), pos.vx / 100 - air * math.cos(att.yaw)


@pytest.fixture
def steady(tmp_path):
    s = Shim(mission_file(tmp_path), "--lockstep")
    step = Stepper(s._shim.lockstep)
    clients = {sysid: Client(s.vehicles[sysid]) for sysid in (1, 2, 3)}
    for sysid, c in clients.items():
        c.wait("HEARTBEAT", condition=from_sys(sysid))   # a frozen world greets each new peer
    yield s, step, clients
    for c in clients.values():
        c.close()
    step.close()
    assert s.stop() == 0


def test_a_client_asks_for_the_wind_and_reads_the_missions(steady):
    """Vehicle 1 (ArduPlane) by SET_MESSAGE_INTERVAL of WIND at 10 Hz, vehicle 2 by
    REQUEST_DATA_STREAM of EXTRA3 at 5 Hz, vehicle 3 (PX4) by SET_MESSAGE_INTERVAL of WIND_COV at
    4 Hz: each streams at its rate, and each says east 5, north -3."""
    _, step, c = steady
    assert c[1].command(1, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND, 100_000) == 0
    c[2].mav.request_data_stream_send(2, 1, MAVLINK.MAV_DATA_STREAM_EXTRA3, 5, 1)
    assert c[3].command(3, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND_COV, 250_000) == 0
    assert c[3].command(3, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND, 100_000) == MAVLINK.MAV_RESULT_FAILED
    winds = collect(c, step, "WIND", 4.0)
    assert len(winds[1]) == pytest.approx(40, abs=1) and len(winds[2]) == pytest.approx(20, abs=1)
    assert winds[3] == []   # PX4 sends no ardupilotmega WIND
    for w in winds[1] + winds[2]:
        assert w.direction == pytest.approx(f32(math.degrees(math.atan2(-5, 3))), abs=1e-4)
        assert w.direction % 360 == pytest.approx(300.96, abs=0.01) and w.speed == pytest.approx(5.83, abs=0.01)
        assert w.speed_z == 0.0
    covs = collect(c, step, "WIND_COV", 4.0)
    assert len(covs[3]) == pytest.approx(16, abs=1) and covs[1] == covs[2] == []
    boot_s = [m.time_usec / 1e6 for m in covs[3]]
    assert np.diff(boot_s) == pytest.approx(0.25, abs=0.021)   # in the vehicle's simulated time
    for m in covs[3]:
        assert (m.wind_x, m.wind_y, m.wind_z) == (NORTH, EAST, 0.0)
        assert m.wind_alt == pytest.approx(584.0 + 140.0, abs=1.0) and m.var_horiz == 0.0


def test_ground_velocity_is_air_velocity_plus_the_wind(steady):
    """ArduPlane (vehicle 1) and PX4 (vehicle 3), eas2tas 1.07, loitering in a steady 5.83 m/s:
    at every moment, on every heading, GLOBAL_POSITION_INT's velocity less the air's is the wind,
    within the centimetre per second of GLOBAL_POSITION_INT's integers."""
    _, step, c = steady
    ratios = {sysid: eas2tas(c[sysid], sysid) for sysid in (1, 3)}
    assert ratios == {1: pytest.approx(1.07), 3: pytest.approx(1.07)}
    ground_speeds = []
    for _ in range(16):
        step.by(4.0)   # a quarter of a minute's orbit between looks
        for sysid in (1, 3):
            east, north = ground_less_air(c[sysid], sysid, ratios[sysid])
            assert east == pytest.approx(EAST, abs=0.02) and north == pytest.approx(NORTH, abs=0.02)
        ground_speeds.append(requested(c[1], 1, "VFR_HUD").groundspeed)
    assert max(ground_speeds) - min(ground_speeds) > 8   # downwind and upwind: the wind is flown


def test_with_gusts_the_wind_flown_and_streamed_moves(tmp_path):
    """Gusts of 1.5 m/s (tau 3 s): the wind flown (ground less air velocity) is the mission's
    series at each simulated time, and WIND and WIND_COV stream its estimate, which moves."""
    path = mission_file(tmp_path, sd=1.5)
    m = load_mission(path)
    s = Shim(path, "--lockstep")
    step = Stepper(s._shim.lockstep)
    c = {sysid: Client(s.vehicles[sysid]) for sysid in (1, 3)}
    try:
        for sysid in c:
            c[sysid].wait("HEARTBEAT", condition=from_sys(sysid))
        air = Air(m.wind, 0.02)
        for _ in range(8):
            step.by(2.5)
            truth = air.at(step.t_s)
            east, north = ground_less_air(c[1], 1, 1.07)
            assert (east, north) == pytest.approx(truth, abs=0.02)
            w = requested(c[1], 1, "WIND")
            est_e, est_n = air.estimate
            assert w.direction == pytest.approx(math.degrees(math.atan2(-est_e, -est_n)), abs=1e-3)
            assert w.speed == pytest.approx(math.hypot(est_e, est_n), abs=1e-4)
        assert c[1].command(1, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND, 200_000) == 0
        assert c[3].command(3, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND_COV, 200_000) == 0
        got = collect(c, step, "WIND", 20.0)[1]
        covs = collect(c, step, "WIND_COV", 20.0)[3]
        rad = [math.radians(w.direction) for w in got]
        east = np.array([-w.speed * math.sin(r) for w, r in zip(got, rad)])
        north = np.array([-w.speed * math.cos(r) for w, r in zip(got, rad)])
        assert len(got) == pytest.approx(100, abs=1) and len(covs) == pytest.approx(100, abs=1)
        for series, steady in ((east, EAST), (north, NORTH), (np.array([m.wind_y for m in covs]), EAST),
                               (np.array([m.wind_x for m in covs]), NORTH)):
            assert series.max() - series.min() > 0.5 and abs(series.mean() - steady) < 3 * 1.5
        assert covs[0].var_horiz == pytest.approx(2 * 1.5 ** 2 * 2.0 / (2.0 + 3.0), rel=1e-6)
    finally:
        for client in c.values():
            client.close()
        step.close()
        assert s.stop() == 0


def test_in_real_time_the_gusts_move_too(tmp_path):
    """At --speedup 10, 2 wall seconds are 20 s of gusts: the WIND streamed moves."""
    s = Shim(mission_file(tmp_path, sd=1.5), "--speedup", "10")
    c = Client(s.vehicles[1])
    try:
        assert c.command(1, MAVLINK.MAV_CMD_SET_MESSAGE_INTERVAL, WIND, 100_000) == 0   # 10 Hz simulated
        speeds = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            c.heartbeat()
            m = c.conn.recv_match(type="WIND", blocking=True, timeout=0.2)
            if m is not None:
                speeds.append(m.speed)
        assert len(speeds) > 50 and max(speeds) - min(speeds) > 0.5
    finally:
        c.close()
        assert s.stop() == 0
