"""The radio default and check's budget: a mission without telemetry rates fits a radio's share.

Frame sizes are checked against frames pymavlink packs with flight-like fields; the whole
figure against a lock-step flight over the shim, counted from its .tlog (tlog_stats), not from
the code that makes the figure.
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

from mavformation.mission import load_mission, parse_mission
from mavformation.mission.budget import FRAME_B, SIGNATURE_B, link_budget
from mission_files import MISSIONS, without_keys
from tlog_stats import BUDGET_BPS, tlog_traffic

CYCLIC = MISSIONS / "fixed-wing" / "cyclic-three.yaml"
# a mission of each radio default: the standoff law's on ArduPilot, the paper law's on PX4
DEFAULTS = pytest.mark.parametrize("path", [CYCLIC, MISSIONS / "fixed-wing" / "px4-sih-cyclic-three.yaml"],
                                   ids=["standoff-ardupilot", "paper-px4"])


def _frame(msg) -> int:
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    return len(msg.pack(mav))


FLIGHT_LIKE = {  # fields as a flying vehicle fills them; those zero in flight left zero (their bytes trimmed)
    "GLOBAL_POSITION_INT": apm.MAVLink_global_position_int_message(123456, 473977420, 85455940, 120000, 120000,
                                                                   1500, -1200, 30, 9000),
    "ATTITUDE": apm.MAVLink_attitude_message(123456, 0.3, 0.05, 1.2, 0.01, 0.02, 0.2),
    "VFR_HUD": apm.MAVLink_vfr_hud_message(20.5, 21.0, 90, 50, 120.0, 0.3),
    "HEARTBEAT": apm.MAVLink_heartbeat_message(1, 3, 217, 15, 4, 3),
    # the thrust_body extension is left zero: pymavlink trims it off the wire
    "SET_ATTITUDE_TARGET": apm.MAVLink_set_attitude_target_message(123456, 1, 1, 7, [0.9, 0.1, 0.05, 0.4],
                                                                   0.1, 0.2, 0.3, 0.5),
    # confirmation 0, the last byte on the wire: trimmed as when the heading profile sends it
    "COMMAND_LONG": apm.MAVLink_command_long_message(1, 1, 43000, 0, 1, 90, 20, 0.5, 0.5, 0.5, 0.5),
    "TIMESYNC": apm.MAVLink_timesync_message(2**62, 2**62 + 1),  # the most: small stamps lose zero top bytes
    "WIND": apm.MAVLink_wind_message(270.0, 7.5, 0.0),
    "WIND_COV": apm.MAVLink_wind_cov_message(123456, 1.0, 2.0, 0.1, 0.5, 0.5, 120.0, 1.0, 1.0),
}


PX4_OWN = {"MISSION_CURRENT", "HOME_POSITION"}  # PX4's longer frames, counted in its SIH's .tlog


@pytest.mark.parametrize("name", sorted(set(FRAME_B) - PX4_OWN))
def test_frame_sizes_are_pymavlinks(name):
    assert FRAME_B[name] == _frame(FLIGHT_LIKE[name])


def test_a_signature_is_13_bytes():
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = bytes(32), True, 0
    assert len(FLIGHT_LIKE["ATTITUDE"].pack(mav)) == FRAME_B["ATTITUDE"] + SIGNATURE_B


def _mission_without_rates(path):
    return parse_mission(without_keys(path, "telemetry", "telemetry_hz"), str(path))


@DEFAULTS
def test_without_rates_a_mission_fits_a_radio_share(path):
    m = _mission_without_rates(path)
    for v in m.vehicles:
        b = link_budget(m, v)
        assert b.down_Bps <= BUDGET_BPS and b.up_Bps <= BUDGET_BPS, b
        assert (v.telemetry.position_hz, v.telemetry.setpoint_hz) == (4.0, 4.0)


def test_px4_counts_its_own_messages_and_its_larger_wind():
    """cyclic-three's standoff law on PX4 at the radio default: PX4's own 51 B/s and WIND_COV's 52 B
    (WIND's 20) would put ArduPilot's default over the share; PX4's reads the airspeed at 5 Hz and
    the wind at 0.5 Hz instead."""
    doc = without_keys(CYCLIC, "telemetry", "telemetry_hz")
    for v in doc["vehicles"]:
        v["airframe"]["autopilot"] = "px4"
    m = parse_mission(doc, "<px4 standoff>")
    t = m.vehicles[0].telemetry
    assert (t.airspeed_hz, t.wind_hz) == (5.0, 0.5)
    b = link_budget(m, m.vehicles[0])
    # 4 x 40 + 2 x 40 + 5 x 31 + 21 + 28 / 5 + 0.5 x 52 + 18 + 0.5 x 66
    assert b.down_Bps == pytest.approx(160 + 80 + 155 + 21 + 5.6 + 26 + 18 + 33)
    assert b.down_Bps <= BUDGET_BPS
    # ArduPilot's default on PX4 would be over: 6 x 31 and 1 x 52
    assert b.down_Bps + 31 + 26 > BUDGET_BPS


def test_a_telemetry_block_is_not_replaced_by_px4s_default():
    doc = without_keys(CYCLIC, "telemetry_hz")   # cyclic-three's own block stays
    for v in doc["vehicles"]:
        v["airframe"]["autopilot"] = "px4"
    t = parse_mission(doc, "<px4 with a block>").vehicles[0].telemetry
    assert (t.airspeed_hz, t.wind_hz) == (6.0, 1.0)


def test_telemetry_hz_keeps_setpoints_at_the_control_rate():
    """The paper missions name only telemetry_hz: their setpoints stay at the control rate, as recorded."""
    m = load_mission(MISSIONS / "paper" / "fig6-uniform-angle-two-orbits.yaml")
    t = m.vehicles[0].telemetry
    assert (t.position_hz, t.attitude_hz, t.airspeed_hz) == (75.0, 75.0, 75.0)
    assert t.setpoint_hz == pytest.approx(1 / m.step_s)


def test_the_radio_default_is_no_faster_than_the_control_rate(tmp_path):
    doc = without_keys(CYCLIC, "telemetry", "telemetry_hz")
    doc["step_s"] = 0.5
    m = parse_mission(doc, "<slow>")
    assert m.vehicles[0].telemetry.position_hz == 2.0 and m.vehicles[0].telemetry.setpoint_hz == 2.0


def test_check_prints_the_budget_and_warns_over_it():
    proc = subprocess.run([sys.executable, "-m", "mavformation", "check", str(CYCLIC),
                           str(MISSIONS / "fixed-wing" / "px4-sih-cyclic-three.yaml")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = [line.strip() for line in proc.stdout.splitlines() if "radio:" in line]
    # cyclic-three: 4 x 40 + 2 x 40 + 6 x 31 + 21 + 28 / 5 + 1 x 20 (WIND) down; 4 x 51 + 21 + 28 / 5 up
    assert lines[0].startswith("radio: each vehicle 473 B/s down, 231 B/s up"), lines
    # px4-sih-cyclic-three: 20 Hz of everything, no wind (the paper's range law), and PX4's own 18 + 33
    assert "2298 B/s down, 1047 B/s up" in lines[1]
    assert "px4-sih-cyclic-three.yaml: telemetry: each vehicle needs 2298 B/s" in proc.stderr
    assert "cyclic-three.yaml: telemetry" not in proc.stderr.replace("px4-sih-cyclic-three.yaml: telemetry", "")


@DEFAULTS
def test_a_mission_without_rates_flies_within_the_budget_over_the_shim(tmp_path, path):
    """Lock-step over the shim, counted from the .tlog and by the report: under 500 B/s each way,
    and near check's figure (less what lock-step does not send: round trips, and PX4's own
    MISSION_CURRENT and HOME_POSITION, which the shim does not model). The shim's PX4 streams its
    own TIMESYNC requests at 10 Hz, as PX4 does: none may reach the flight."""
    doc = without_keys(path, "telemetry", "telemetry_hz")   # flown as shipped, 240 s
    mission = tmp_path / "default-rates.yaml"
    mission.write_text(json.dumps(doc))
    report, tlog = tmp_path / "r.json", tmp_path / "r.tlog"
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                           "--report", str(report), "--tlog", str(tlog), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 5), proc.stderr   # the rates are the point here, not the verdict
    m = parse_mission(doc, str(mission))
    expected = link_budget(m, m.vehicles[0])
    unsent = ("TIMESYNC", "MISSION_CURRENT", "HOME_POSITION")
    lockstep = expected.down_Bps - sum(expected.down_by_message.get(k, 0.0) for k in unsent)
    traffic = tlog_traffic(tlog)
    rates = json.loads(report.read_text())["link_bytes_per_s"]
    assert sorted(traffic) == [1, 2, 3]
    for vid, t in traffic.items():
        assert t.down_Bps <= BUDGET_BPS and t.up_Bps <= BUDGET_BPS, (vid, t)
        assert abs(t.flight_down_Bps - lockstep) < 0.05 * lockstep, (vid, t, expected)
        assert abs(rates[str(vid)]["down"] - t.flight_down_Bps) < 0.05 * t.flight_down_Bps, (vid, rates[str(vid)], t)
        assert rates[str(vid)]["down_by_message"]["GLOBAL_POSITION_INT"] == pytest.approx(160.0, abs=1)  # 4 Hz x 40 B
        assert "TIMESYNC" not in t.flying, (vid, t.flying)
