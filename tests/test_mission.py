"""Mission files: every error names the file, the field and what was expected."""
import dataclasses

import pytest

from mavformation.mission import MissionError, load_mission

BASE = """\
name: t
duration_s: 10
vehicles:
  - {id: 1, orbit_m: 100, airspeed_mps: 20, start: {x_m: 0, y_m: 200, heading_deg: 90}}
  - {id: 2, orbit_m: 100, airspeed_mps: 20, start: {x_m: 200, y_m: 0, heading_deg: 180}}
  - {id: 3, orbit_m: 120, airspeed_mps: 24, start: {x_m: 0, y_m: -200, heading_deg: 270}}
target:
  motion:
    - {duration_s: 10, speed_mps: 2, heading_deg: 0}
formation:
  layers:
    - {name: a, law: cyclic, members: [1, 2, 3]}
"""


def error_of(tmp_mission, text):
    with pytest.raises(MissionError) as info:
        load_mission(tmp_mission(text))
    return str(info.value)


def test_valid_mission_parses_into_frozen_dataclasses(tmp_mission):
    m = load_mission(tmp_mission(BASE))
    assert m.vehicle_ids == (1, 2, 3) and m.layers[0].members == (1, 2, 3)
    assert m.layers[0].order == "angular" and m.gains.k1 == 1.0 and m.step_s == 0.01
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.duration_s = 5  # type: ignore[misc]


def test_member_that_is_not_a_vehicle(tmp_mission):
    msg = error_of(tmp_mission, BASE.replace("members: [1, 2, 3]", "members: [1, 2, 7]"))
    assert msg.endswith("m.yaml: formation.layers[0].members[2]: 7 is not a vehicle id (vehicles: 1, 2, 3)")


def test_airspeed_rule_eq10(tmp_mission):
    msg = error_of(tmp_mission, BASE.replace("orbit_m: 120, airspeed_mps: 24", "orbit_m: 120, airspeed_mps: 25"))
    assert "vehicles[2].airspeed_mps: breaks eq. (10)" in msg and "use 24 m/s" in msg


def test_airspeeds_derived_from_orbit_rate(tmp_mission):
    text = BASE.replace(", airspeed_mps: 20", "").replace(", airspeed_mps: 24", "")
    m = load_mission(tmp_mission("orbit_rate_rps: 0.2\n" + text))
    assert [v.airspeed_mps for v in m.vehicles] == [20.0, 20.0, 24.0]
    msg = error_of(tmp_mission, text)
    assert "vehicles[0].airspeed_mps: missing" in msg


def test_orbit_beyond_roll_limit(tmp_mission):
    msg = error_of(tmp_mission, BASE.replace("orbit_m: 100, airspeed_mps: 20, start: {x_m: 0",
                                             "orbit_m: 15, airspeed_mps: 3, roll_limit_deg: 2, start: {x_m: 0"))
    assert "vehicles[0].orbit_m: a 15 m orbit at 3 m/s needs" in msg and "roll_limit_deg 2" in msg


def test_unknown_field_and_bad_types(tmp_mission):
    assert "vehicles[1].colour: unknown field" in error_of(tmp_mission, BASE.replace("id: 2,", "id: 2, colour: red,"))
    assert "duration_s: expected a number, got 'ten'" in error_of(tmp_mission, BASE.replace("duration_s: 10", "duration_s: ten"))
    assert "formation.layers[0].law: expected one of all_to_all" in error_of(tmp_mission, BASE.replace("law: cyclic", "law: swarm"))
    assert "vehicles[1].id: 1 is used by another vehicle" in error_of(tmp_mission, BASE.replace("id: 2,", "id: 1,"))


def test_setpoints_per_law(tmp_mission):
    msg = error_of(tmp_mission, BASE.replace("law: cyclic, members: [1, 2, 3]", "law: chain_angle, members: [1, 2, 3]"))
    assert "layers[0].separation_deg: law chain_angle takes exactly one of" in msg
    msg = error_of(tmp_mission, BASE.replace("members: [1, 2, 3]}", "members: [1, 2, 3], separation_m: 10}"))
    assert "layers[0].separation_m: law cyclic spreads members evenly" in msg


def test_a_vehicle_follows_one_layer(tmp_mission):
    text = BASE + "    - {name: b, law: chain_distance, members: [3, 1], separation_m: 20}\n"
    assert "layers[1].members[1]: vehicle 1 already follows layer 'a'" in error_of(tmp_mission, text)
    # leading a chain from another layer is allowed: the head seeks no one there
    m = load_mission(tmp_mission(BASE.replace("members: [1, 2, 3]}", "members: [1, 2]}")
                                 + "    - {name: b, law: chain_distance, members: [1, 3], separation_m: 20}\n"))
    assert m.layers[1].order == "listed"  # a subgroup keeps its leader at its head


def test_bad_yaml_and_missing_file(tmp_mission, tmp_path):
    msg = error_of(tmp_mission, "name: [unclosed\n")
    assert "m.yaml: line" in msg and "not valid YAML" in msg
    with pytest.raises(MissionError, match="cannot read the file"):
        load_mission(tmp_path / "nope.yaml")


def test_every_shipped_mission_is_valid():
    from pathlib import Path
    files = sorted((Path(__file__).parent.parent / "missions").rglob("*.yaml"))
    assert len(files) >= 11
    for f in files:
        load_mission(f)


def test_links_section(tmp_mission):
    m = load_mission(tmp_mission(BASE + "links: {1: 'udpout:127.0.0.1:14561', 2: 'tcp:127.0.0.1:5760', "
                                        "3: '/dev/ttyUSB0,57600', target: 'udpin:0.0.0.0:14550'}\n"))
    assert m.links == {1: "udpout:127.0.0.1:14561", 2: "tcp:127.0.0.1:5760", 3: "/dev/ttyUSB0,57600",
                       200: "udpin:0.0.0.0:14550"}
    assert "links.9: expected a vehicle id" in error_of(tmp_mission, BASE + "links: {9: 'udpout:127.0.0.1:1'}\n")
    assert "links.1: expected a connection string" in error_of(tmp_mission, BASE + "links: {1: 'http://x'}\n")


def test_telemetry_rates_default_to_a_radio_share_and_are_set_per_mission_and_vehicle(tmp_mission):
    m = load_mission(tmp_mission(BASE.replace("name: t\n", "name: t\nstep_s: 0.05\n")))
    assert {(t.position_hz, t.attitude_hz, t.airspeed_hz, t.setpoint_hz) for t in (v.telemetry for v in m.vehicles)} \
        == {(4.0, 4.0, 1.0, 4.0)}
    m = load_mission(tmp_mission(BASE.replace("name: t\n", "name: t\nstep_s: 0.05\ntracking: {law: standoff}\n")))
    # the standoff law's thrust loop reads the airspeed: 6 Hz, and the wind estimate 1 Hz
    assert {(t.position_hz, t.attitude_hz, t.airspeed_hz, t.setpoint_hz, t.wind_hz)
            for t in (v.telemetry for v in m.vehicles)} == {(4.0, 2.0, 6.0, 4.0, 1.0)}
    text = BASE.replace("name: t\n", "name: t\ntelemetry: {position_hz: 5, airspeed_hz: 2}\n")
    text = text.replace("{id: 2, orbit_m: 100,", "{id: 2, telemetry: {setpoint_hz: 2, attitude_hz: 8}, orbit_m: 100,")
    m = load_mission(tmp_mission(text))
    one, two = m.vehicles[0].telemetry, m.vehicles[1].telemetry
    # what the block leaves out comes from the radio default
    assert (one.position_hz, one.attitude_hz, one.airspeed_hz, one.setpoint_hz) == (5, 4, 2, 4)
    assert (two.position_hz, two.attitude_hz, two.airspeed_hz, two.setpoint_hz) == (5, 8, 2, 2)
    # telemetry_hz: the three streams at it, setpoints at the control rate (step 0.01), as before the default
    m = load_mission(tmp_mission(BASE.replace("name: t\n", "name: t\ntelemetry_hz: 30\n")))
    assert {(t.position_hz, t.attitude_hz, t.airspeed_hz, t.setpoint_hz) for t in (v.telemetry for v in m.vehicles)} \
        == {(30.0, 30.0, 30.0, 100.0)}


@pytest.mark.parametrize("block, field", [
    ("telemetry: {position_hz: 0}", "telemetry.position_hz"),
    ("telemetry: {positon_hz: 4}", "telemetry.positon_hz"),
    ("telemetry: 4", "telemetry"),
    ("tracking: {law: standoff, phase_trim_s: -5}", "tracking.phase_trim_s"),
    ("tracking: {law: standoff, phase_trim_s: .nan}", "tracking.phase_trim_s"),
])
def test_bad_telemetry_or_tracking_is_one_line_naming_the_field(tmp_mission, block, field):
    msg = error_of(tmp_mission, BASE.replace("name: t\n", "name: t\n" + block + "\n"))
    assert field in msg and "\n" not in msg
