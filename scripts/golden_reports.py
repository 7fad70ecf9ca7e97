"""Behaviour freeze: fly the shipped missions and compare their reports with a recorded set.

Every mission under ``missions/`` is flown two ways:

- ``lockstep``: ``mavformation run MISSION --sitl --lockstep --report OUT.json --quiet``
  against the bundled shim. The shim's world moves only when the controller's tick is done,
  so the flight is the same every run; only what the wall clock and the operating system
  decide differs (see ``VOLATILE``), and that is removed before comparing.
- ``simulate``: ``mavformation simulate MISSION --report OUT.json --quiet`` (offline, numpy
  engine, its default seed): deterministic as it is.

Each kind's report JSON, scrubbed, plus statistics of every array of the ``.history.npz``
written beside it (the decimated history: per column its sum, sum of squares, least and
greatest, compared within HISTORY_REL_TOL, as another CPU's last bits differ), is kept in
``tests/golden/<kind>/<mission>.json``.

    python scripts/golden_reports.py --record            # record the set at this commit
    python scripts/golden_reports.py                     # compare (exit 1 on any difference)
    python scripts/golden_reports.py -k simulate cyclic  # only simulate, missions matching "cyclic"

Compare prints one line per mission and kind, and for a difference the first differing
field (its JSON path, recorded and fresh values). A mission whose behaviour is changed on
purpose is re-recorded with ``--record MISSION`` in the commit that changes it.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
GOLDEN = ROOT / "tests" / "golden"
KINDS = ("lockstep", "simulate")

# Missions left out of a kind, with the reason. Measured 2026-12-24 by flying every mission
# twice in lock-step (two at a time) and diffing the reports: none differed beyond VOLATILE.
EXCLUDED: dict[str, dict[str, str]] = {"lockstep": {}, "simulate": {}}

# What legitimately differs run to run in a lock-step flight (found by flying the same
# mission twice and diffing the reports), as paths with "*" for any key:
# - tick_latency_ms: the controller's wall time per tick;
# - refused.clock.*.stale: frames that arrived behind a newer one from the same system,
#   which depends on how the OS schedules the UDP sockets (the flight is the same);
# - refused.links: keyed by the link's local UDP port (a free one each run), and its byte
#   counts include the ground station's heartbeats, sent on the wall clock (the other
#   counters are kept, in a list sorted without the port: see _scrub_links);
# - link_bytes_per_s.*.up and .up_by_message.HEARTBEAT: the same wall-clock heartbeats;
# - link_bytes_per_s.*.down, .down_by_message.COMMAND_ACK and .up_by_message.COMMAND_LONG /
#   COMMAND_INT: a command not answered within --answer-timeout (1 s of wall time) is sent
#   again and answered again, which a loaded machine does now and then (seen once in 48
#   flights: cyclic-three-heading, one ACK more, 0.1 B/s; the flight itself the same).
#   The telemetry's own byte rates (ATTITUDE, GLOBAL_POSITION_INT, ...) are kept.
VOLATILE: tuple[tuple[str, ...], ...] = (
    ("tick_latency_ms",),
    ("refused", "clock", "*", "stale"),
    ("link_bytes_per_s", "*", "up"),
    ("link_bytes_per_s", "*", "up_by_message", "HEARTBEAT"),
    ("link_bytes_per_s", "*", "down"),
    ("link_bytes_per_s", "*", "down_by_message", "COMMAND_ACK"),
    ("link_bytes_per_s", "*", "up_by_message", "COMMAND_LONG"),
    ("link_bytes_per_s", "*", "up_by_message", "COMMAND_INT"),
)
# A history's statistics agree within these, not bit for bit: the recorded set, flown again here with
# numpy's AVX-512 paths switched off (NPY_DISABLE_CPU_FEATURES=X86_V4, as on the machine that
# recorded it) was the same to the bit; with them on, positions moved by up to 1.5e-12 m
HISTORY_REL_TOL = 1e-9
HISTORY_ABS_TOL = 1e-6
FRESH = Path(tempfile.gettempdir()) / "golden-fresh"  # a differing run's report, kept to be read


@dataclass(frozen=True)
class Outcome:
    mission: str
    kind: str
    ok: bool
    line: str


def mission_files(patterns: list[str]) -> list[Path]:
    files = sorted(MISSIONS.rglob("*.yaml"))
    if patterns:
        files = [f for f in files if any(p in str(f.relative_to(MISSIONS)) for p in patterns)]
    return files


def mission_key(path: Path) -> str:
    """``fixed-wing/cyclic-three``: the mission file's path under missions/, without .yaml."""
    return str(path.relative_to(MISSIONS).with_suffix(""))


def golden_path(kind: str, key: str) -> Path:
    return GOLDEN / kind / f"{key}.json"


def command(kind: str, mission: Path, report: Path) -> list[str]:
    cli = [sys.executable, "-m", "mavformation"]
    if kind == "lockstep":
        return cli + ["run", str(mission), "--sitl", "--lockstep", "--report", str(report), "--quiet"]
    return cli + ["simulate", str(mission), "--report", str(report), "--quiet"]


def _drop(node: Any, path: tuple[str, ...]) -> None:
    if not isinstance(node, dict) or not path:
        return
    head, rest = path[0], path[1:]
    keys = list(node) if head == "*" else [head] if head in node else []
    for k in keys:
        if rest:
            _drop(node[k], rest)
        else:
            del node[k]


def _scrub_links(report: dict[str, Any]) -> None:
    links = report.get("refused", {}).get("links")
    if isinstance(links, dict):
        kept = [{k: v for k, v in c.items() if k not in ("bytes_in", "bytes_out")} for c in links.values()]
        report["refused"]["links"] = sorted(kept, key=lambda c: json.dumps(c, sort_keys=True))


def scrub(report: dict[str, Any]) -> dict[str, Any]:
    """The report without what differs run to run (VOLATILE), in place and returned."""
    for path in VOLATILE:
        _drop(report, path)
    _scrub_links(report)
    return report


def history_stats(npz: Path) -> dict[str, Any]:
    """Each history array's dtype and shape, and per column its sum, sum of squares, least and
    greatest (NaN left out): compared within HISTORY_REL_TOL, not bit for bit. The same code
    gives other last bits on another CPU or C library (glibc picks its libm by the CPU): the
    set recorded on one machine differed here in every SHA-256 of its histories, reports equal."""
    out: dict[str, Any] = {}
    with np.load(npz) as h:
        for k in h.files:
            a = h[k]
            entry: dict[str, Any] = {"dtype": str(a.dtype), "shape": list(a.shape)}
            if a.dtype.kind == "f" and a.size:
                cols = a.reshape(len(a), -1)
                finite = np.isfinite(cols)
                entry.update(sum=[float(v) for v in np.where(finite, cols, 0.0).sum(axis=0)],
                             sumsq=[float(v) for v in np.where(finite, cols * cols, 0.0).sum(axis=0)],
                             min=[float(v) for v in np.where(finite, cols, np.inf).min(axis=0)],
                             max=[float(v) for v in np.where(finite, cols, -np.inf).max(axis=0)],
                             finite=[int(v) for v in finite.sum(axis=0)])
            elif a.dtype.kind != "f":
                entry["sha256"] = hashlib.sha256(a.tobytes()).hexdigest()  # text, integers: exact
            out[k] = entry
    return out


def fly(kind: str, mission: Path) -> tuple[dict[str, Any] | None, str]:
    """The mission's scrubbed report and history digest, or None and why not."""
    with tempfile.TemporaryDirectory(prefix="golden-") as tmp:
        report = Path(tmp) / "report.json"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this tree's code, for the shim it starts too
        done = subprocess.run(command(kind, mission, report), cwd=ROOT, env=env, capture_output=True, text=True)
        if not report.exists():
            tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
            return None, f"no report (exit {done.returncode}): {' | '.join(tail)}"
        out = scrub(json.loads(report.read_text()))
        out["cli_exit_code"] = done.returncode
        npz = Path(tmp) / "report.history.npz"
        out["history_stats"] = history_stats(npz) if npz.exists() else None
        return out, ""


def _close(old: Any, new: Any, path: str) -> bool:
    """Numbers of a history's statistics: within HISTORY_REL_TOL (the rest: exactly)."""
    if not path.startswith(".history_stats") or not all(isinstance(v, float) for v in (old, new)):
        return False
    return math.isclose(old, new, rel_tol=HISTORY_REL_TOL, abs_tol=HISTORY_ABS_TOL)


def first_difference(old: Any, new: Any, path: str = "") -> str | None:
    """The JSON path of the first field where ``new`` differs from ``old``, with both values."""
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            if k not in new or k not in old:
                return f"{path}.{k}: {'missing' if k not in new else 'new'} ({json.dumps(old.get(k, new.get(k)))[:80]})"
            found = first_difference(old[k], new[k], f"{path}.{k}")
            if found:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list):
        for i, (a, b) in enumerate(zip(old, new)):
            found = first_difference(a, b, f"{path}[{i}]")
            if found:
                return found
        return None if len(old) == len(new) else f"{path}: {len(old)} items recorded, {len(new)} now"
    if (old == new and type(old) is type(new)) or _close(old, new, path):
        return None
    return f"{path or '.'}: recorded {json.dumps(old)[:80]}, now {json.dumps(new)[:80]}"


def one(kind: str, mission: Path, record: bool) -> Outcome:
    key = mission_key(mission)
    start = time.monotonic()
    fresh, why = fly(kind, mission)
    took = f"{time.monotonic() - start:.0f} s"
    if fresh is None:
        return Outcome(key, kind, False, f"FAIL {kind} {key}: {why} ({took})")
    gold = golden_path(kind, key)
    if record:
        gold.parent.mkdir(parents=True, exist_ok=True)
        gold.write_text(json.dumps(fresh, indent=1, sort_keys=False) + "\n")
        return Outcome(key, kind, True, f"recorded {kind} {key} ({took})")
    if not gold.exists():
        return Outcome(key, kind, False, f"FAIL {kind} {key}: nothing recorded ({gold.relative_to(ROOT)})")
    recorded = scrub(json.loads(gold.read_text()))  # as VOLATILE says now
    diff = first_difference(recorded, fresh)
    if diff:
        keys = [k for k in {**recorded, **fresh} if first_difference(recorded.get(k), fresh.get(k))]
        kept = FRESH / kind / f"{key}.json"
        kept.parent.mkdir(parents=True, exist_ok=True)
        kept.write_text(json.dumps(fresh, indent=1) + "\n")
        return Outcome(key, kind, False, f"DIFF {kind} {key}: first at {diff} ({took}); differing: "
                       f"{', '.join(keys)}; this run's report: {kept}")
    return Outcome(key, kind, True, f"same {kind} {key} ({took})")


def run(kinds: list[str], missions: list[Path], record: bool, jobs: int) -> list[Outcome]:
    work = [(k, m) for k in kinds for m in missions if mission_key(m) not in EXCLUDED[k]]
    for k in kinds:
        for m in missions:
            if mission_key(m) in EXCLUDED[k]:
                print(f"skip {k} {mission_key(m)}: {EXCLUDED[k][mission_key(m)]}", flush=True)
    outcomes: list[Outcome] = []
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = []
        for k, m in work:
            futures.append(pool.submit(one, k, m, record))
        for n, fut in enumerate(futures, 1):
            out = fut.result()
            outcomes.append(out)
            print(f"[{n}/{len(work)}] {out.line}", flush=True)
    return outcomes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="*", help="only missions whose path under missions/ contains one of these")
    ap.add_argument("--record", action="store_true", help="write the reports into tests/golden/ instead of comparing")
    ap.add_argument("-k", "--kind", choices=KINDS, action="append", help="lockstep or simulate (default: both)")
    ap.add_argument("-j", "--jobs", type=int, default=2, help="missions flown at once (default 2)")
    args = ap.parse_args(argv)
    missions = mission_files(args.missions)
    if not missions:
        ap.error("no mission matches")
    start = time.monotonic()
    outcomes = run(args.kind or list(KINDS), missions, args.record, args.jobs)
    bad = [o for o in outcomes if not o.ok]
    verb = "recorded" if args.record else "same"
    print(f"{len(outcomes) - len(bad)}/{len(outcomes)} {verb} in {time.monotonic() - start:.0f} s"
          + (f"; differing or failed: {', '.join(f'{o.kind} {o.mission}' for o in bad)}" if bad else ""))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
