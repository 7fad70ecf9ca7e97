"""The mavformation command as a user runs it: a real process, real files."""
import json
import subprocess
import sys

from mission_files import MISSIONS


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mavformation", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def test_simulate_writes_report_and_plot(tmp_path):
    report, plot = tmp_path / "r.json", tmp_path / "p.png"
    p = run("simulate", str(MISSIONS / "paper" / "fig7-uniform-distance-two-orbits.yaml"),
            "--report", str(report), "--plot", str(plot), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "formation reached" in p.stdout
    rep = json.loads(report.read_text())
    for key in ("mission", "mode", "duration_s", "window_s", "vehicles", "range_error_m", "links",
                "min_separation_m", "settle_time_s", "final"):
        assert key in rep
    assert rep["mode"] == "simulate" and rep["duration_s"] == 90
    assert {"from", "to", "layer", "angle_deg", "distance_m"} <= set(rep["links"][0])
    assert set(rep["links"][0]["angle_deg"]) == {"mean", "min", "max"}
    assert {"x_m", "y_m", "heading_deg", "range_m", "bearing_deg"} <= set(rep["final"]["vehicles"][0])
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 20000
    # the report's history is kept beside it, so the panels can be drawn again later
    again = tmp_path / "again.png"
    p = run("plot", str(report), "-o", str(again))
    assert p.returncode == 0, p.stderr
    assert again.read_bytes()[:4] == b"\x89PNG" and again.stat().st_size > 20000


def test_bad_mission_is_one_clear_line_not_a_traceback(tmp_path):
    bad = tmp_path / "x.yaml"
    bad.write_text((MISSIONS / "paper" / "fig6-uniform-angle-two-orbits.yaml").read_text()
                   .replace("members: [4, 3, 2, 1]", "members: [4, 3, 2, 7]"))
    for cmd in ("check", "simulate"):
        p = run(cmd, str(bad))
        assert p.returncode != 0
        assert "Traceback" not in p.stderr
        assert p.stderr.strip() == f"error: {bad}: formation.layers[0].members[3]: 7 is not a vehicle id (vehicles: 1, 2, 3, 4)"


def test_check_all_shipped_missions():
    files = sorted(str(f) for f in MISSIONS.rglob("*.yaml"))
    p = run("check", *files)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("ok: ") == len(files)


def test_sweep_prints_success_rate():
    p = run("sweep", str(MISSIONS / "paper" / "balanced-cyclic.yaml"), "--seeds", "3", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "formation reached from random starts in 3/3 seeds" in p.stdout


def test_one_vehicle_tracking_alone(tmp_path):
    """No formation, no pairs: the summary says so instead of failing on a missing distance."""
    mission = tmp_path / "one.yaml"
    mission.write_text("""
name: one
duration_s: 20
step_s: 0.01
window_s: 5
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: 0, y_m: 25, heading_deg: 90}}
target:
  motion: [{duration_s: 20, speed_mps: 0, heading_deg: 90}]
  measurement: {rate_hz: 100, noise_m: 0.0, dropout: 0.0}
""")
    report = tmp_path / "r.json"
    p = run("simulate", str(mission), "--report", str(report), "--plot", str(tmp_path / "p.png"), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "closest approach no pair of vehicles" in p.stdout and "formation reached" in p.stdout
    rep = json.loads(report.read_text())
    assert rep["min_separation_m"] is None and rep["range_error_m"]["1"]["max"] < 0.01
