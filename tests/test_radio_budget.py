"""The radio budget: what cyclic-three costs a telemetry radio, counted from its .tlog.

The figures are counted here from the bytes in the .tlog (each packet as it crossed
the link) over each vehicle's own time (its time_boot_ms), not taken from the
controller's report; the report's own figures must then agree with them.
"""
from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict

from pymavlink import mavutil

from mission_files import MISSIONS
from tlog_stats import BUDGET_BPS, tlog_traffic

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
UNREAD = {"SYS_STATUS", "GPS_RAW_INT", "SYSTEM_TIME"}  # the shim's default streams the controller never reads


def test_cyclic_three_reaches_its_formation_within_a_radio_budget(tmp_path):
    report, tlog = tmp_path / "r.json", tmp_path / "r.tlog"
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", CYCLIC, "--sitl", "--lockstep",
                           "--report", str(report), "--tlog", str(tlog), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    traffic = tlog_traffic(tlog)
    assert sorted(traffic) == [1, 2, 3]
    rates = json.loads(report.read_text())["link_bytes_per_s"]
    for vid, t in traffic.items():
        assert t.down_Bps <= BUDGET_BPS and t.up_Bps <= BUDGET_BPS, (vid, t)
        assert not UNREAD & set(t.flying), f"vehicle {vid} still streams {UNREAD & set(t.flying)}"
        # at 4 Hz the position alone is 160 B/s: a count far below it is not a flight
        assert t.flight_down_Bps > 300 and t.flight_up_Bps > 150, (vid, t)
        # the report counts the flight too: within 5 % of the tlog's count over the same span
        mine = rates[str(vid)]
        assert abs(mine["down"] - t.flight_down_Bps) < 0.05 * t.flight_down_Bps, (vid, mine, t)
        assert abs(mine["up"] - t.flight_up_Bps) < 0.05 * t.flight_up_Bps, (vid, mine, t)
        assert mine["down_by_message"]["GLOBAL_POSITION_INT"] == 160.0  # 4 Hz x 40 B


def test_streams_are_put_back_to_their_defaults_when_handed_back(tmp_path):
    """Disengage asks SET_MESSAGE_INTERVAL 0 (the default) for every stream it stopped or set."""
    tlog = tmp_path / "r.tlog"
    mission = tmp_path / "short.yaml"
    mission.write_text(open(CYCLIC).read().replace("duration_s: 240", "duration_s: 20").replace("window_s: 40", "window_s: 10"))
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl", "--lockstep",
                           "--tlog", str(tlog), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 5), proc.stderr
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    stopped, restored = defaultdict(set), defaultdict(set)
    while (msg := log.recv_match(type="COMMAND_LONG")) is not None:
        if msg.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if msg.param2 == -1:
                stopped[msg.target_system].add(int(msg.param1))
            elif msg.param2 == 0:
                restored[msg.target_system].add(int(msg.param1))
    unread = {getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{n}") for n in UNREAD}
    for vid in (1, 2, 3):
        assert unread <= stopped[vid], (vid, stopped[vid])
        assert stopped[vid] <= restored[vid], (vid, stopped[vid] - restored[vid])
