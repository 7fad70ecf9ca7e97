"""The replay commands: ``plot`` (the panels drawn again) and ``view`` (the map page with a time
slider), from a report and its history or from a .tlog and its mission."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

from ..mission import Tolerances
from .common import load, read_input, start_map

if TYPE_CHECKING:
    from ..plot import PlotSpec

HistorySource: TypeAlias = "tuple[dict, PlotSpec, dict, bool]"  # arrays, plan, report, target as reported


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plot import plot_arrays
    path = Path(args.source)
    out = args.output or str(path.with_suffix(".png"))
    source = _history_source(args, "plotting")
    if source is None:
        return 2
    arrays, spec, report, _ = source
    plot_arrays(arrays, spec, report, out)
    print(f"plot: {out}")
    return 0


def _history_source(args: argparse.Namespace, doing: str) -> HistorySource | None:
    """A flight's history arrays, plan and report, from R.json (its .history.npz beside it) or a
    .tlog (with --mission), and whether its target is the target's own reports (a .tlog's); None
    after one line saying what is wrong."""
    from ..plot import PlotSpec, history_path, load_history
    path = Path(args.source)
    if path.suffix == ".tlog":
        if not args.mission:
            print(f"error: {doing} a .tlog needs --mission MISSION.yaml (the log has no set-points)", file=sys.stderr)
            return None
        from ..replay import replay_tlog
        m = load(args.mission)
        read = read_input(path, "a .tlog of this mission", lambda: replay_tlog(str(path), m))
        if read is None:
            return None
        rec, plan = read
        report = rec.report("replay")  # first: it flushes the last ticks into the history
        return rec.history.arrays(plan), PlotSpec.from_plan(plan), report, True
    hist = history_path(path)
    report = read_input(path, "a report JSON", lambda: json.loads(path.read_text(encoding="utf-8")))
    if report is None:
        return None
    if not isinstance(report, dict):
        print(f"error: {path}: not a report JSON (expected an object)", file=sys.stderr)
        return None
    if not hist.exists():
        print(f"error: {hist}: no history beside the report (simulate/run --report write it)", file=sys.stderr)
        return None
    loaded = read_input(hist, "a history (.history.npz)", lambda: load_history(hist))
    if loaded is None:
        return None
    arrays, spec = loaded
    return arrays, spec, report, False


def cmd_view(args: argparse.Namespace) -> int:
    """A flown mission in the map page, with a time slider, until Ctrl+C or SIGTERM."""
    import signal
    import threading
    from ..runtime.mapfeed import replay_frames
    source = _history_source(args, "viewing")
    if source is None:
        return 2
    arrays, spec, report, reported = source
    tolerances = load(args.mission).tolerances if args.mission else Tolerances()
    frames = replay_frames(arrays, spec, report, tolerances, target_reported=reported)
    # before the server says its address: a SIGTERM sent as soon as the page answers (a supervisor,
    # a test on a busy machine) must end it cleanly, not kill it
    done = threading.Event()
    old = {s: signal.signal(s, lambda *_: done.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        server = start_map(args.port, "--port", {"mission": report.get("mission"), "source": args.source,
                                                  "frames": frames})
    except ValueError as exc:
        for s, h in old.items():
            signal.signal(s, h)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"view: {len(frames)} frames of {report.get('mission')}, {frames[-1]['t_s'] if frames else 0:g} s; "
          "Ctrl+C ends it", file=sys.stderr, flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.stop()
    return 0
