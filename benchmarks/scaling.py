"""Issue 14's scaling table: the controller's loop, simulate and the shim against team size.

Three measurements, each bounded in time, each row kept as JSON:
- ``loop``: bench_loop's flight (the shim in its own process, the controller flying N
  vehicles at R Hz over real UDP at 1x for --seconds), for every size and rate, on a
  quiet machine and again with a busy loop (``sh -c 'while :; do :; done'``) on the
  other core. Each cell is its own process with a time limit; tick p50/p99/max and the
  missed ticks are the controller's own (the wall time of one tick, snapshot to the
  last setpoint sent), taken after preflight and engage.
- ``simulate``: simulate's real-time factor (simulated s per wall s) on a chain mission
  made on the fly (bench_core.team: one chain_angle layer, 100 Hz step), with each engine
  (the compiled one where numba is installed, after a first short flight that loads it).
- ``shim``: the shim's own real-time factor, bench_shim.wall_per_sim_second (every
  vehicle's telemetry at 10 Hz to one UDP peer, timed without the wall clock: one core),
  and the shim as real processes split in two from 100 vehicles (one part a core), in
  lock-step, stepped as fast as it answers (bench_shim.lockstep_speedup).

Run: python benchmarks/scaling.py [--sizes 10,50,100,250] [--rates 20,50] [--seconds 10]
     [--sim-sizes 5,10,50,250] [--no-busy] [--out docs/data/scaling-2026-12-20.json]
     [--table-from ROWS.json] [--into docs/speed.md] [--smoke] [--realtime]
     python benchmarks/scaling.py --cell 250 50 15 [--profile FILE] [--shim-processes N] [--lockstep] [--realtime]
       (one cell; cProfile of its loop)
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import replace
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
OUT = HERE.parent / "docs" / "data" / "scaling-2026-12-20.json"
SHIM_SPLIT_FROM = 100   # vehicles: from here the shim column's lock-step shim is split, one part a core


def fly_cell(n: int, rate_hz: float, seconds: float, profile: str | None = None,
             shim_processes: str = "auto", lockstep: bool = False, realtime: bool = False,
             streams: str = "control") -> dict:
    """One controller flight against the shim, in this process; its tick figures (and, in
    lock-step, where the shim waits for each tick, how fast the flight went: ``flight_rtf``)."""
    import cProfile

    from bench_loop import mission_file
    from mavformation.mission import load_mission
    from mavformation.runtime import realtime as rt
    from mavformation.runtime.controller import Controller, RunOptions
    from mavformation.runtime.sitl import start_shim

    with tempfile.TemporaryDirectory() as tmp:
        path = mission_file(n, rate_hz, seconds, Path(tmp), streams)
        doc = yaml.safe_load(path.read_text())
        # bench_loop's ring puts neighbours 3 m apart in altitude: at 250 vehicles two of them can
        # loiter within preflight's 10 m before engage (a slow setup, the other core busy). What is
        # measured here is the loop's cost, not that check: 1 m
        doc["formation"]["engage_min_separation_m"] = 1.0
        path.write_text(yaml.safe_dump(doc))
        m = load_mission(path)
        t0 = time.monotonic()
        shim = start_shim(str(path), "--processes", shim_processes, *(["--lockstep"] if lockstep else []),
                          timeout_s=60)
        try:
            ctl = Controller(m, shim.vehicles, shim.target[1],
                             RunOptions(view="quiet", preflight_timeout_s=60, lockstep=shim.lockstep,
                                        realtime_priority=rt.PRIORITY if realtime else None),
                             log=lambda *a: None)
            fly, marks, cpu = ctl.fly, {}, {}
            prof = cProfile.Profile() if profile else None
            io_prof = cProfile.Profile() if profile else None  # the I/O thread: parsing and routing
            if io_prof is not None:
                read = ctl.router._read

                def profiled_read(spec: str) -> None:  # enabled in the I/O thread while the loop flies
                    if "fly" in marks and "end" not in marks and "io" not in marks:
                        marks["io"] = time.monotonic()
                        io_prof.enable()
                    elif "end" in marks and "io" in marks and "io_end" not in marks:
                        marks["io_end"] = time.monotonic()
                        io_prof.disable()
                    read(spec)
                ctl.router._read = profiled_read  # type: ignore[method-assign]

            def heard() -> int:  # every message delivered so far, from every system
                return sum(sum(c.values()) for c in ctl.router.heard_on.values())

            def timed_fly() -> dict:  # the loop alone: preflight and engage are not the question
                marks["fly"], marks["heard"] = time.monotonic(), heard()
                cpu["fly"] = cpu_s(shim.proc.pid)
                if prof is not None:
                    prof.enable()
                try:
                    return fly()
                finally:
                    if prof is not None:
                        prof.disable()
                    marks["end"], marks["heard"] = time.monotonic(), heard() - marks["heard"]
                    cpu["end"] = cpu_s(shim.proc.pid)
            ctl.fly = timed_fly  # type: ignore[method-assign]
            rep = ctl.run()
        finally:
            shim.stop()
    if prof is not None and io_prof is not None and profile is not None:
        prof.dump_stats(profile)
        io_prof.dump_stats(profile + ".io")
    ticks = np.array(ctl.tick_wall_s) * 1e3
    return {"kind": "loop", "vehicles": n, "rate_hz": rate_hz, "seconds": seconds,
            "ticks": int(len(ticks)), "expected_ticks": int(round(seconds * rate_hz)),
            "missed": int(rep["missed_ticks"]),
            "p50_ms": round(float(np.percentile(ticks, 50)), 3), "p99_ms": round(float(np.percentile(ticks, 99)), 3),
            "max_ms": round(float(ticks.max()), 3), "budget_ms": round(1e3 / rate_hz, 3),
            "setup_s": round(marks["fly"] - t0, 1), "wall_s": round(marks["end"] - t0, 1),
            # what the shim beside it kept up: the three streams are asked at these rates
            "heard_per_s": round(marks["heard"] / (marks["end"] - marks["fly"])),
            "streamed_per_s": round(sum(asked_hz(v.telemetry) for v in m.vehicles)),
            # cores each side used while the loop flew (of the machine's os.cpu_count())
            **{f"{side}_cores": round((cpu["end"][k] - cpu["fly"][k]) / (marks["end"] - marks["fly"]), 2)
               for k, side in enumerate(("controller", "shim"))},
            **({"streams": streams} if streams != "control" else {}),
            **({"lockstep": True, "flight_rtf": round(seconds / (marks["end"] - marks["fly"]), 2)} if lockstep else {})}


def cpu_s(shim_pid: int) -> tuple[float, float]:
    """CPU seconds (user + system) so far of this process and of the shim's (it and its parts)."""
    mine = os.times()
    return mine.user + mine.system, _tree_cpu_s(shim_pid)


def _tree_cpu_s(pid: int) -> float:
    """A process's CPU seconds and its living children's, from /proc (Linux): the shim's parts are
    its children. 0 where /proc cannot say."""
    tick = os.sysconf("SC_CLK_TCK")
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / tick + sum(_tree_cpu_s(int(c)) for c in children)


def asked_hz(rates) -> float:
    """Messages a second one vehicle is asked to stream (GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD)."""
    return rates.position_hz + rates.attitude_hz + rates.airspeed_hz


def loop_row(n: int, rate_hz: float, seconds: float, busy: bool, limit_s: float, realtime: bool = False,
             streams: str = "control") -> dict:
    """fly_cell in a child process with a time limit; with a busy loop beside it, and the tick
    SCHED_FIFO (run --realtime), if asked."""
    hog = subprocess.Popen(["sh", "-c", "while :; do :; done"]) if busy else None
    try:
        proc = subprocess.run([sys.executable, __file__, "--cell", str(n), str(rate_hz), str(seconds),
                               *(["--realtime"] if realtime else []), "--streams", streams],
                              capture_output=True, text=True, timeout=limit_s)
        if proc.returncode == 0:
            row = json.loads(proc.stdout.strip().splitlines()[-1])
        else:
            row = {"kind": "loop", "vehicles": n, "rate_hz": rate_hz, "error": proc.stderr.strip()[-300:]}
    except subprocess.TimeoutExpired:
        row = {"kind": "loop", "vehicles": n, "rate_hz": rate_hz, "error": f"over {limit_s:g} s"}
    finally:
        if hog is not None:
            os.kill(hog.pid, signal.SIGKILL)
            hog.wait()
    row["busy"], row["realtime"] = busy, realtime
    return row


def sim_row(n: int, duration_s: float, repeats: int = 1, avoidance: bool = False) -> dict:
    from bench_core import team
    from mavformation.heap import keep_freed_memory
    from mavformation.mission import parse_mission
    from mavformation.simulate import simulate

    keep_freed_memory()  # as `mavformation simulate` runs
    spec = team(n, "chain_angle", orbit_m=max(200.0, 3.0 * n), duration_s=duration_s)
    if avoidance:  # (18) on every close pair: the pairs are the part of a tick that grows faster than n
        spec["avoidance"] = {"enabled": True}
    m = parse_mission(spec, f"<chain-{n}>")
    t0 = time.perf_counter()
    simulate(m)
    wall = time.perf_counter() - t0
    row = {"kind": "simulate", "vehicles": n, "step_hz": round(1 / m.step_s), "sim_s": duration_s,
           "wall_s": round(wall, 3), "rtf": round(duration_s / wall, 1), **({"avoidance": True} if avoidance else {})}
    if find_spec("numba") is not None:  # the compiled engine, its first flight (cache load, or compile) apart
        simulate(replace(m, duration_s=0.1, window_s=0.1), engine="compiled")
        walls = []
        for _ in range(repeats):  # each flight its own: the spread is the machine's as much as the code's
            t0 = time.perf_counter()
            simulate(m, engine="compiled")
            walls.append(time.perf_counter() - t0)
        rtfs = [round(duration_s / w, 1) for w in walls]
        row.update(compiled_wall_s=round(walls[0], 3), compiled_rtf=rtfs[0], compiled_rtfs=rtfs)
    return row


def shim_row(n: int, sim_s: float) -> dict:
    from bench_shim import lockstep_speedup, wall_per_sim_second
    from sitl_shim.split import usable_cores

    wall, msgs = wall_per_sim_second(n, sim_s)
    parts = 1 if n < SHIM_SPLIT_FROM else min(usable_cores(), n)  # one a core: what splitting can give
    return {"kind": "shim", "vehicles": n, "sim_s": sim_s, "wall_per_sim_s_ms": round(wall * 1e3, 1),
            "messages_per_s": round(msgs), "rtf": round(1 / wall, 1),
            "processes": parts, "process_rtf": round(lockstep_speedup(n, parts, 2 * sim_s), 1)}


def _tick(runs: list[dict]) -> str:
    """One cell: its flight, or each of its flights (p50 and p99 as their range, the worst max,
    the missed ticks of each); failed flights said so."""
    failed = [r for r in runs if "error" in r]
    ok = [r for r in runs if "error" not in r]
    bad = f"{len(failed)} of {len(runs)} failed: {failed[0]['error'].splitlines()[-1][:60]}" if failed else ""
    if not ok:
        return bad or "failed"
    if len(ok) == 1:
        r = ok[0]
        text = f"{r['p50_ms']:.2f} / {r['p99_ms']:.2f} / {r['max_ms']:.0f} ms, {r['missed']} missed"
    else:
        def span(key: str) -> str:
            lo, hi = min(r[key] for r in ok), max(r[key] for r in ok)
            return f"{lo:.2f}-{hi:.2f}"
        text = (f"{span('p50_ms')} / {span('p99_ms')} / {max(r['max_ms'] for r in ok):.0f} ms, "
                f"missed {', '.join(str(r['missed']) for r in ok)}")
    return text + (f"; {bad}" if bad else "")


def markdown(rows: list[dict]) -> str:
    loops = [r for r in rows if r["kind"] == "loop"]
    out = []
    if loops:
        modes = [m for m in ((False, False), (True, False), (False, True), (True, True))
                 if any((r["busy"], r.get("realtime", False)) == m for r in loops)]
        names = {(False, False): "quiet", (True, False): "other core busy", (False, True): "quiet, --realtime",
                 (True, True): "busy, --realtime"}
        out += ["| vehicles | rate | budget | " + " | ".join(f"{names[m]}: tick p50 / p99 / max, missed" for m in modes)
                + " |", "|---:|---:|---:|" + "---|" * len(modes)]
        for rate in sorted({r["rate_hz"] for r in loops}):
            for n, streams in sorted({(r["vehicles"], r.get("streams", "control")) for r in loops}):
                cell: dict[tuple[bool, bool], list[dict]] = {}
                for r in loops:
                    if (r["vehicles"], r.get("streams", "control"), r["rate_hz"]) == (n, streams, rate):
                        cell.setdefault((r["busy"], r.get("realtime", False)), []).append(r)
                if cell:
                    name = f"{n}" if streams == "control" else f"{n} ({streams} streams)"
                    out.append(f"| {name} | {rate:g} Hz | {1e3 / rate:g} ms | "
                               + " | ".join(_tick(cell[m]) if m in cell else "" for m in modes) + " |")
    sims = {r["vehicles"]: r for r in rows if r["kind"] == "simulate"}
    shims = {r["vehicles"]: r for r in rows if r["kind"] == "shim"}
    if sims or shims:
        law = ", avoidance (18) on" if any(r.get("avoidance") for r in sims.values()) else ""
        out += ["", f"| vehicles | simulate (chain, 100 Hz{law}): real-time factor, numpy / compiled | shim (10 Hz "
                f"telemetry), one core: real-time factor | shim as processes (lock-step; one a core from "
                f"{SHIM_SPLIT_FROM} vehicles) |",
                "|---:|---:|---:|---:|"]
        for n in sorted(set(sims) | set(shims)):
            s = f"{sims[n]['rtf']:g}x" if n in sims else ""
            if "compiled_rtf" in sims.get(n, {}):
                rtfs = sims[n].get("compiled_rtfs", [sims[n]["compiled_rtf"]])
                s += f" / {min(rtfs):g}x" if len(rtfs) == 1 else f" / {min(rtfs):g}-{max(rtfs):g}x"
            h = f"{shims[n]['rtf']:g}x" if n in shims else ""
            procs = (f"{shims[n]['process_rtf']:g}x ({shims[n]['processes']} process"
                     f"{'es' if shims[n]['processes'] > 1 else ''})") if "process_rtf" in shims.get(n, {}) else ""
            out.append(f"| {n} | {s} | {h} | {procs} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="10,50,100,250")
    p.add_argument("--rates", default="20,50")
    p.add_argument("--seconds", type=float, default=10.0, help="flight time of each loop cell, at 1x")
    p.add_argument("--sim-sizes", default="5,10,50,250")
    p.add_argument("--shim-sizes", default="5,10,50,100,250")
    p.add_argument("--no-busy", action="store_true", help="skip the loop cells with the other core busy")
    p.add_argument("--repeats", type=int, default=1, help="flights of each loop cell and compiled simulate (the table gives their spread)")
    p.add_argument("--sim-avoidance", action="store_true", help="the simulate rows with collision avoidance (18) on")
    p.add_argument("--smoke", action="store_true", help="seconds, not minutes: tiny teams, short flights (CI)")
    p.add_argument("--out", help=f"write the rows as JSON here (the dated run: {OUT.relative_to(HERE.parent)})")
    p.add_argument("--table-from", metavar="ROWS.json", help="print the table of rows written by --out; run nothing")
    p.add_argument("--into", metavar="DOC.md", help="also write the table into DOC.md, between its "
                   f"{BEGIN} and {END} lines (docs/speed.md)")
    p.add_argument("--cell", nargs=3, metavar=("N", "RATE", "SECONDS"), help="fly one loop cell in this process and print its row as JSON (what each cell runs; "
                   "and what to profile)")
    p.add_argument("--shim-processes", default="auto", help="with --cell: the shim's --processes")
    p.add_argument("--lockstep", action="store_true", help="with --cell: the shim in lock-step (flight_rtf: "
                   "simulated s per wall s)")
    p.add_argument("--realtime", action="store_true", help="the tick's thread SCHED_FIFO, as run --realtime "
                   "(with --cell; in the table, every loop cell flown again so)")
    p.add_argument("--streams", choices=("control", "radio"), default="control",
                   help="the vehicles' streams: every one at the control rate (the tables' load), or the "
                   "radio default a mission without telemetry rates flies")
    p.add_argument("--profile", help="with --cell: cProfile the flight loop into this file (its tick) "
                   "and FILE.io (the MAVLink I/O thread)")
    args = p.parse_args(argv)
    if args.table_from:
        kept = json.loads(Path(args.table_from).read_text())
        print(markdown(kept))
        if args.into:
            write_into(Path(args.into), kept, Path(args.table_from))
        return 0
    if args.cell:
        print(json.dumps(fly_cell(int(args.cell[0]), float(args.cell[1]), float(args.cell[2]), args.profile,
                                  args.shim_processes, args.lockstep, args.realtime, args.streams)))
        return 0
    if args.smoke:
        sizes, rates, seconds, sim_sizes, shim_sizes = [3], [20.0], 2.0, [5], [3]
    else:
        sizes = [int(s) for s in args.sizes.split(",")]
        rates = [float(r) for r in args.rates.split(",")]
        seconds = args.seconds
        sim_sizes = [int(s) for s in args.sim_sizes.split(",")]
        shim_sizes = [int(s) for s in args.shim_sizes.split(",")]
    rows: list[dict] = []

    def keep(row: dict) -> None:
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
        if args.out:  # written as it goes: a run cut short keeps what it measured
            Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")
    for n in sim_sizes:
        keep(sim_row(n, 2.0 if args.smoke else (20.0 if n >= 100 else 60.0), args.repeats, args.sim_avoidance))
    for n in shim_sizes:
        keep(shim_row(n, 0.5 if args.smoke else 2.0))
    for realtime in ((False, True) if args.realtime else (False,)):
        for busy in ((False,) if (args.no_busy or args.smoke) else (False, True)):
            for rate in rates:
                for n in sizes:  # setup (preflight, engage) is ~20 s at 250 vehicles; the limit leaves room
                    for _ in range(args.repeats):
                        keep(loop_row(n, rate, seconds, busy, limit_s=60 + 3 * seconds + 0.4 * n, realtime=realtime,
                                      streams=args.streams))
    print(markdown(rows))
    if args.into:
        write_into(Path(args.into), rows, Path(args.out) if args.out else None)
    return 0


BEGIN, END = "<!-- scaling-table:begin -->", "<!-- scaling-table:end -->"


def write_into(doc: Path, rows: list[dict], source: Path | None) -> None:
    """The table in place of what stands between the doc's BEGIN and END lines, with where its
    rows are kept and when they were taken."""
    text = doc.read_text()
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise SystemExit(f"error: {doc}: expected one {BEGIN} line and one {END} line after it")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    kept = f" [the rows]({os.path.relpath(source, doc.parent)});" if source is not None else ""
    when = time.strftime("%Y-%m-%d", time.localtime(source.stat().st_mtime if source else time.time()))
    flights = max(Counter((r["vehicles"], r["rate_hz"], r["busy"], r.get("realtime"))
                          for r in rows if r["kind"] == "loop").values(), default=1)
    times = "once" if flights == 1 else f"{flights} times (p50 and p99 as their range, the worst max, each flight's missed ticks)"
    body = (f"\nWritten by `benchmarks/scaling.py --into` from the run of {when};{kept} each cell flown "
            f"{times}, on this machine.\n\n{markdown(rows)}\n")
    doc.write_text(head + BEGIN + body + END + tail)


if __name__ == "__main__":
    sys.exit(main())
