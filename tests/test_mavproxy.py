"""A real ground station takes the shim for an autopilot: MAVProxy, headless, over UDP."""
import importlib.util
import os
import subprocess
import sys

import pytest

from process_group import MAVPROXY_GRACE_S, stop_group
from shim_client import Shim
from stream_lines import Lines

pytestmark = pytest.mark.slow  # flights over MAVLink: left out by -m "not slow"

HAVE_MAVPROXY = importlib.util.find_spec("MAVProxy") is not None
if not HAVE_MAVPROXY and os.environ.get("CI") != "true":
    pytest.skip("MAVProxy is not installed (pip install --no-deps mavproxy; CI installs it)",
                allow_module_level=True)


def test_mavproxy_sees_mode_armed_state_and_position(tmp_path):
    assert HAVE_MAVPROXY, "CI must install MAVProxy (see README, the test command)"
    shim = Shim("missions/fixed-wing/shim-test.yaml")
    proc = subprocess.Popen(
        # the shim has no MAVLink FTP (as an ArduPlane built without it): MAVProxy is told to read
        # the parameters one by one at once, not after its FTP attempt times out (about 15 s)
        [sys.executable, "-m", "MAVProxy.mavproxy", "--master", shim.vehicles[1],
         "--state-basedir", str(tmp_path), "--source-system", "250", "--cmd", "set param_ftp 0"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=dict(os.environ, MAVLINK20="1"), start_new_session=True)
    out = Lines(proc.stdout, "MAVProxy")
    try:
        out.wait_for("Detected vehicle 1:1")
        out.wait_for("ARMED")
        out.wait_for("Mode LOITER")
        from sitl_shim.autopilot import Plane  # as many as an ArduPlane of the shim publishes
        count = len(Plane(1, 0.0, 0.0, 100.0, 20.0, 35.0, 60.0).param_names())
        out.wait_for(f"Received {count} parameters", timeout=60)
        proc.stdin.write("status GLOBAL_POSITION_INT\n")
        proc.stdin.flush()
        line = out.wait_for("GLOBAL_POSITION_INT {")
    finally:
        stop_group(proc, MAVPROXY_GRACE_S)  # its exit is not what is tested
        assert shim.stop() == 0
    assert not any("fence breach" in l.lower() for l in out.lines)
    lat = int(line.split("lat : ")[1].split(",")[0]) / 1e7
    assert lat == pytest.approx(-35.363262 + 400 / 110_950, abs=0.003)  # near its start, 400 m north of home
