"""The map page in a real browser: headless Chromium (Debian's) driven by Playwright.

A lock-step flight with ``run --map 0`` must show every vehicle, the target and a time
that moves; its report replayed by ``view`` must move when the slider does. Skipped,
saying why, without playwright or chromium. ``MAVFORMATION_MAP_SCREENSHOT=PATH`` keeps a
screenshot of the live page (docs/img/map.png was taken so), ``MAVFORMATION_MAP_CONTROLS_SCREENSHOT``
one of the replay after its zoom, pan and follow (docs/img/map-replay.png).
"""
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml

from mission_files import MISSIONS

CHROMIUM = os.environ.get("MAVFORMATION_CHROMIUM") or shutil.which("chromium")
CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
WIND_E_MPS = 5.0   # the flight's wind, the air moving east
# cyclic-three's target: 1.5 m/s on heading 060, east and north
TARGET_V = (1.5 * math.sin(math.radians(60)), 1.5 * math.cos(math.radians(60)))
WIND_PX_PER_MPS = 6  # map.js draws the wind arrow so (its legend says how)


class Process:
    """A mavformation process whose stderr is read as it comes, for the map's URL."""

    def __init__(self, *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "mavformation", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def url(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines:
                if line.startswith("map: http://127.0.0.1:"):
                    return line.split()[1]
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError("no map URL on stderr: " + "".join(self.lines)[-2000:])

    def wait(self, timeout_s: float = 180.0) -> int:
        code = self.proc.wait(timeout_s)
        self._reader.join(5)
        return code

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed (pip install -e '.[test]')")
    if not CHROMIUM:
        pytest.skip("no chromium (apt-get install chromium, or set MAVFORMATION_CHROMIUM)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def flight(browser, tmp_path_factory):
    """The lock-step flight with its map, started once the browser is up: cyclic-three's 240 s
    paced at 8x (--speedup 8), so that it still moves (30 s of wall time at the least) when a page
    that is slow to first open (a fresh browser profile, a busy machine) is ready; unpaced, its
    240 s were over once. It was 600 s unpaced before the pace: 2.5 times the CPU for the same wall.
    In a wind of WIND_E_MPS from the west, that the map shows the wind the law flies by."""
    folder = tmp_path_factory.mktemp("map")
    report = folder / "r.json"
    data = yaml.safe_load(Path(CYCLIC).read_text())
    data["wind"] = {"east_mps": WIND_E_MPS, "north_mps": 0.0}
    mission = folder / "cyclic-three-wind.yaml"
    mission.write_text(yaml.safe_dump(data))
    run = Process("run", str(mission), "--sitl", "--lockstep", "--speedup", "8", "--map", "0", "--quiet",
                  "--report", str(report), "--tlog", str(report.with_suffix(".tlog")))
    run.report = report
    yield run
    run.stop()


def shown_time(page) -> float:
    return float(page.get_attribute("#time", "data-t-s") or "nan")


@pytest.mark.slow
@pytest.mark.xdist_group("map")
def test_live_map_shows_every_vehicle_the_target_and_moves(browser, flight):
    page = browser.new_page(viewport={"width": 1260, "height": 760})
    url = flight.url()
    page.goto(url)
    page.wait_for_selector('#vehicles tr[data-id="3"]', timeout=60_000)
    assert page.eval_on_selector_all("#vehicles tbody tr", "rows => rows.map(r => r.dataset.id)") == ["1", "2", "3"]
    assert page.inner_text("#target-estimate") != "-" and page.inner_text("#target-reported") != "-"
    first = shown_time(page)
    page.wait_for_function(f"Number(document.getElementById('time').dataset.tS) > {first}", timeout=30_000)
    assert shown_time(page) > first
    assert page.inner_text('#vehicles tr[data-id="1"] .mode') == "GUIDED"
    inked = page.evaluate("""() => { const c = document.getElementById('map');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
        for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n; }""")
    assert inked > 2000, inked  # grid, orbits, links, vehicles drawn
    state = json.loads(urllib.request.urlopen(url + "state.json", timeout=5).read())
    assert [v["id"] for v in state["vehicles"]] == [1, 2, 3] and state["target"]["estimate"] is not None
    # the wind the law flies by (the shim's WIND, as ArduPilot streams it) and the target's velocity
    page.wait_for_function("document.getElementById('wind').dataset.eastMps !== ''", timeout=30_000)
    assert "autopilot" in page.inner_text("#wind")
    assert near(page, "#wind", (WIND_E_MPS, 0.0), 1.0)
    # the target's estimated velocity: a filter's, off by 0.5 m/s at times in the first minute
    # (noise 1 m, 5 % dropouts; once 0.53 in CI), so the page must show it on the truth within
    # 0.5 m/s at some refresh of the flight, not at the first one read
    page.wait_for_function(f"""() => {{ const d = document.getElementById('target-velocity').dataset;
        return d.eastMps !== '' && Math.hypot(d.eastMps - {TARGET_V[0]}, d.northMps - {TARGET_V[1]}) <= 0.5; }}""",
                           timeout=30_000)
    x0, y0, x1, y1 = arrow_of(page, "windArrow")
    assert abs(x1 - x0 - WIND_E_MPS * WIND_PX_PER_MPS) < 7 and abs(y1 - y0) < 7  # east: to the right
    assert inked_like(page, (x0, y0, x1, y1), (0x00, 0x88, 0xcc))
    shot = os.environ.get("MAVFORMATION_MAP_SCREENSHOT")
    if shot:
        page.wait_for_function("document.getElementById('state').dataset.state.startsWith('engaged')",
                               timeout=30_000)
        page.screenshot(path=shot)
    assert flight.wait() == 0, "".join(flight.lines)[-2000:]
    with pytest.raises((urllib.error.URLError, ConnectionError)):  # the server went with the run
        urllib.request.urlopen(url + "state.json", timeout=2)
    page.close()


@pytest.mark.slow
@pytest.mark.xdist_group("map")
@pytest.mark.slow
@pytest.mark.xdist_group("map")
def test_live_map_says_the_phase(browser, tmp_path):
    """phases-three in lock-step with its map: the page's state line names the phase flying, and
    it moves on from the ring to the arc.

    The ring phase is held to 150 s of mission time (the mission's own ends when settled, at 64 s)
    and the flight paced at 10x: unpaced, 64 s went by in 2 s of wall time, and a page that took
    longer to open on a busy machine never saw the ring at all (one suite run). Once the page
    shows the arc the run is stopped as an operator stops it (SIGTERM): the rest of its 480 s
    judges nothing here."""
    text = (MISSIONS / "fixed-wing" / "phases-three.yaml").read_text()
    settled = "start: {settled_for_s: 30, timeout_s: 150}"
    assert settled in text
    mission = tmp_path / "phases-three-long-ring.yaml"
    mission.write_text(text.replace(settled, "start: {at_s: 150}"))
    report = tmp_path / "r.json"
    run = Process("run", str(mission), "--sitl", "--lockstep", "--speedup", "10", "--map", "0",
                  "--quiet", "--report", str(report))
    try:
        page = browser.new_page()
        page.goto(run.url())
        page.wait_for_function("document.getElementById('state').dataset.state.startsWith('phase ring (1/3)')",
                               timeout=60_000)
        page.wait_for_function("document.getElementById('state').dataset.state.startsWith('phase arc (2/3)')",
                               timeout=120_000)
        run.proc.send_signal(signal.SIGTERM)
        assert run.wait() == 130, "".join(run.lines)[-2000:]
        assert json.loads(report.read_text())["interrupted"]
    finally:
        run.stop()


def near(page, selector: str, want: tuple[float, float], tol: float) -> bool:
    got = (float(page.get_attribute(selector, "data-east-mps")), float(page.get_attribute(selector, "data-north-mps")))
    return math.hypot(got[0] - want[0], got[1] - want[1]) <= tol or pytest.fail(f"{selector}: {got}, wanted {want}")


def arrow_of(page, key: str) -> tuple[float, ...]:
    """An arrow as drawn, canvas pixels (x0, y0, x1, y1), from the canvas's own record of it."""
    text = page.evaluate(f"document.getElementById('map').dataset.{key}")
    assert text, f"no {key} drawn"
    return tuple(float(v) for v in text.split(","))


def inked_like(page, line: tuple[float, ...], rgb: tuple[int, int, int]) -> bool:
    """Whether the canvas's own pixels along the line's shaft are the arrow's colour, at most
    points: the arrow was drawn there, not only recorded."""
    x0, y0, x1, y1 = line
    pts = [(x0 + (x1 - x0) * f, y0 + (y1 - y0) * f) for f in (0.3, 0.45, 0.6, 0.75)]
    pixels = page.evaluate("""pts => { const c = document.getElementById('map').getContext('2d');
        return pts.map(([x, y]) => Array.from(c.getImageData(Math.round(x), Math.round(y), 1, 1).data)); }""", pts)
    return sum(max(abs(p[i] - rgb[i]) for i in range(3)) < 40 for p in pixels) >= 3 or pytest.fail(
        f"arrow {line} not drawn in {rgb}: {pixels}")


def canvas_view(page) -> dict:
    return page.evaluate("""() => { const c = document.getElementById('map'), r = c.getBoundingClientRect();
        return {follow: c.dataset.follow === 'true', zoom: Number(c.dataset.zoom), px_per_m: Number(c.dataset.pxPerM),
                centre: [Number(c.dataset.centreXM), Number(c.dataset.centreYM)], css_per_px: r.width / c.width,
                left: r.left, top: r.top, width: r.width, height: r.height}; }""")


def estimate_of(page) -> tuple[float, float]:
    return tuple(float(v) for v in page.inner_text("#target-estimate").replace(" E", "").replace(" N", "").split(","))


def slide_to(page, index: int) -> None:
    page.eval_on_selector("#slider", f"s => {{ s.value = '{index}'; s.dispatchEvent(new Event('input')); }}")


@pytest.mark.slow
@pytest.mark.xdist_group("map")
def test_zoom_pan_follow_and_the_targets_arrow(browser, flight):
    """On the flight's replay (its frames fixed, the slider picks them): the view follows the target
    estimate, zooms by the buttons and the wheel, pans by a drag (which stops following), keeps
    its place while the target moves on, and follows again when asked; the target's velocity is
    an arrow along its course."""
    assert flight.wait() == 0, "".join(flight.lines)[-2000:]
    view = Process("view", str(flight.report), "--port", "0")
    try:
        page = browser.new_page(viewport={"width": 1260, "height": 760})
        page.goto(view.url())
        page.wait_for_selector('#vehicles tr[data-id="1"]', timeout=30_000)
        top = int(page.get_attribute("#slider", "max"))
        slide_to(page, top // 2)
        v = canvas_view(page)
        est = estimate_of(page)
        assert v["follow"] and math.hypot(v["centre"][0] - est[0], v["centre"][1] - est[1]) < 0.2, (v, est)
        # the target's arrow: along its course (060), drawn
        x0, y0, x1, y1 = arrow_of(page, "targetArrow")
        course = math.degrees(math.atan2(x1 - x0, -(y1 - y0))) % 360
        assert abs(course - 60) < 15, course
        assert inked_like(page, (x0, y0, x1, y1), (0xcc, 0x00, 0xcc))
        assert near(page, "#target-velocity", TARGET_V, 0.3)
        assert near(page, "#wind", (WIND_E_MPS, 0.0), 1.0)  # the report's mean wind flown by
        # zoom: the buttons step it by 1.25, the wheel too; following, about the target
        page.click("#zoom-in")
        z = canvas_view(page)
        assert z["zoom"] == pytest.approx(1.25) and z["px_per_m"] == pytest.approx(1.25 * v["px_per_m"], rel=0.03)
        page.mouse.move(z["left"] + z["width"] * 0.3, z["top"] + z["height"] * 0.3)
        page.mouse.wheel(0, -100)
        page.wait_for_function("Number(document.getElementById('map').dataset.zoom) > 1.5", timeout=5_000)
        assert canvas_view(page)["follow"]
        page.click("#zoom-out")
        z = canvas_view(page)
        assert z["zoom"] == pytest.approx(1.25) and z["follow"]
        # pan: a drag of (120, 80) CSS px moves the view's centre the other way, that many metres
        cx, cy = z["left"] + z["width"] / 2, z["top"] + z["height"] / 2
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.mouse.move(cx + 60, cy + 40, steps=4)
        page.mouse.move(cx + 120, cy + 80, steps=4)
        page.mouse.up()
        p = canvas_view(page)
        css_per_m = p["px_per_m"] * p["css_per_px"]
        assert not p["follow"] and not page.is_checked("#follow")
        assert p["centre"][0] == pytest.approx(z["centre"][0] - 120 / css_per_m, abs=0.5)
        assert p["centre"][1] == pytest.approx(z["centre"][1] + 80 / css_per_m, abs=0.5)
        # not following: the target moves on (60 s later), the view stays where it was put
        slide_to(page, min(top, top // 2 + 300))
        later, moved = canvas_view(page), estimate_of(page)
        assert math.hypot(moved[0] - est[0], moved[1] - est[1]) > 50  # 1.5 m/s for 60 s
        assert later["centre"] == p["centre"]
        # follow again: on the target at once
        page.check("#follow")
        f = canvas_view(page)
        assert f["follow"] and math.hypot(f["centre"][0] - moved[0], f["centre"][1] - moved[1]) < 0.2
        shot = os.environ.get("MAVFORMATION_MAP_CONTROLS_SCREENSHOT")
        if shot:
            page.screenshot(path=shot)
        page.close()
        view.proc.send_signal(signal.SIGTERM)
        assert view.wait(15) == 0
    finally:
        view.stop()


def test_replay_moves_with_the_slider(browser, flight):
    assert flight.wait() == 0, "".join(flight.lines)[-2000:]
    view = Process("view", str(flight.report), "--port", "0")
    try:
        page = browser.new_page()
        page.goto(view.url())
        page.wait_for_selector('#vehicles tr[data-id="1"]', timeout=30_000)
        assert page.is_visible("#slider")
        before = (shown_time(page), page.get_attribute('#vehicles tr[data-id="1"]', "data-x-m"))
        top = int(page.get_attribute("#slider", "max"))
        assert top > 100  # 240 s at 5 frames a second
        page.eval_on_selector("#slider", f"s => {{ s.value = '{top // 2}'; s.dispatchEvent(new Event('input')); }}")
        after = (shown_time(page), page.get_attribute('#vehicles tr[data-id="1"]', "data-x-m"))
        assert after[0] > before[0] + 60 and after[1] != before[1], (before, after)
        page.close()
        view.proc.send_signal(signal.SIGTERM)
        assert view.wait(15) == 0
    finally:
        view.stop()


@pytest.mark.slow
@pytest.mark.xdist_group("map")
def test_replay_of_a_tlog(flight):
    """The same flight from its .tlog: every vehicle, the target as it reported itself, to the end."""
    assert flight.wait() == 0, "".join(flight.lines)[-2000:]
    view = Process("view", str(flight.report.with_suffix(".tlog")), "--mission", CYCLIC, "--port", "0")
    try:
        url = view.url()
        last = json.loads(urllib.request.urlopen(url + "state.json", timeout=10).read())
        frames = json.loads(urllib.request.urlopen(url + "replay.json", timeout=10).read())["frames"]
        assert [v["id"] for v in last["vehicles"]] == [1, 2, 3]
        assert last["target"]["reported"] is not None and last["target"]["estimate"] is None
        assert frames[-1] == last and last["t_s"] > 150 and len(frames) > 700  # 0.2 s apart
        view.proc.send_signal(signal.SIGTERM)
        assert view.wait(15) == 0
    finally:
        view.stop()


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "mavformation", *args], capture_output=True, text=True,
                              timeout=60)
    p = run("view", str(tmp_path / "none.json"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "cannot read it" in p.stderr, p.stderr
    p = run("view", str(tmp_path / "x.tlog"))
    assert p.returncode == 2 and p.stderr.strip() == ("error: viewing a .tlog needs --mission MISSION.yaml "
                                                      "(the log has no set-points)")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        p = run("run", CYCLIC, "--sitl", "--lockstep", "--map", str(port))
    assert p.returncode == 2 and p.stderr.startswith(f"error: --map {port}: cannot listen on 127.0.0.1:{port}")
    assert p.stderr.count("\n") == 1, p.stderr
