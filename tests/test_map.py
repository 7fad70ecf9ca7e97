"""The map page in a real browser: headless Chromium (Debian's) driven by Playwright.

A lock-step flight with ``run --map 0`` must show every vehicle, the target and a time
that moves; its report replayed by ``view`` must move when the slider does. Skipped,
saying why, without playwright or chromium. ``MAVFORMATION_MAP_SCREENSHOT=PATH`` keeps a
screenshot of the live page (docs/img/map.png was taken so).
"""
import json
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
    """The lock-step flight with its map, started once the browser is up: cyclic-three flown for
    600 s, not 240, so that it still moves (some 30 s of wall time) when a page that is slow to
    first open (a fresh browser profile, a busy machine) is ready; its 240 s were over once."""
    folder = tmp_path_factory.mktemp("map")
    report = folder / "r.json"
    data = yaml.safe_load(Path(CYCLIC).read_text())
    data["duration_s"] = data["target"]["motion"][0]["duration_s"] = 600
    mission = folder / "cyclic-three-600s.yaml"
    mission.write_text(yaml.safe_dump(data))
    run = Process("run", str(mission), "--sitl", "--lockstep", "--map", "0", "--quiet", "--report", str(report),
                  "--tlog", str(report.with_suffix(".tlog")))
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

    The ring phase is held to 150 s of mission time (the mission's own ends when settled, at 64 s):
    lock-step, 64 s went by in 2 s of wall time, and a page that took longer to open on a busy
    machine never saw the ring at all (one suite run)."""
    text = (MISSIONS / "fixed-wing" / "phases-three.yaml").read_text()
    settled = "start: {settled_for_s: 30, timeout_s: 150}"
    assert settled in text
    mission = tmp_path / "phases-three-long-ring.yaml"
    mission.write_text(text.replace(settled, "start: {at_s: 150}"))
    run = Process("run", str(mission), "--sitl", "--lockstep", "--map", "0",
                  "--quiet", "--report", str(tmp_path / "r.json"))
    try:
        page = browser.new_page()
        page.goto(run.url())
        page.wait_for_function("document.getElementById('state').dataset.state.startsWith('phase ring (1/3)')",
                               timeout=60_000)
        page.wait_for_function("document.getElementById('state').dataset.state.startsWith('phase arc (2/3)')",
                               timeout=120_000)
        assert run.wait() == 0
    finally:
        run.stop()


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
