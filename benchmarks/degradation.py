"""The degradation table: cyclic-three flown against the shim over an emulated radio.

Each cell is one `mavformation run --sitl` of missions/fixed-wing/cyclic-three.yaml with
its telemetry at R Hz in the shipped mission's proportions (positions and setpoints at R,
attitude at R/2, the airspeed at 1.5 R: the standoff law's thrust loop reads it), WIND at 1 Hz, and
the shim's ``--impair LOSS,LATENCY`` on every system's radio, both ways, in simulated
time. Real time at ``--speedup`` (lock-step cannot delay a reply: its world is frozen
between steps). Prints a Markdown table: the verdict, the worst range error against the
target's reports (1 m noise) over the last 40 s, the worst mean gap of the ring off
120 deg, who was lost, and the bytes each vehicle's link carried.

Run: python benchmarks/degradation.py [--jobs 2] [--speedup 10] [--rates 20,10,5,2]
     [--loss 0,10,30] [--latency 0,200,500] [--duration S] [--out FILE.json]
     [--table-from FILE.json]
"""
from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

MISSION = Path(__file__).resolve().parent.parent / "missions" / "fixed-wing" / "cyclic-three.yaml"


def cell(rate_hz: float, loss_pct: float, latency_ms: float, speedup: float, workdir: Path,
         duration_s: float | None = None) -> dict:
    """One run; its figures from the report the run wrote."""
    doc = yaml.safe_load(MISSION.read_text())
    if duration_s is not None:  # a shorter flight (the smoke run): too short to judge, enough to run
        doc["duration_s"] = duration_s
    doc["telemetry"] = {"position_hz": rate_hz, "attitude_hz": rate_hz / 2, "airspeed_hz": 1.5 * rate_hz,
                        "setpoint_hz": rate_hz, "wind_hz": 1.0}
    name = f"r{rate_hz:g}-l{loss_pct:g}-d{latency_ms:g}"
    mission, report = workdir / f"{name}.yaml", workdir / f"{name}.json"
    mission.write_text(yaml.safe_dump(doc))
    proc = subprocess.run([sys.executable, "-m", "mavformation", "run", str(mission), "--sitl",
                           "--speedup", str(speedup), "--impair", f"{loss_pct:g},{latency_ms:g}",
                           "--report", str(report), "--quiet"], capture_output=True, text=True, timeout=900)
    out = {"rate_hz": rate_hz, "loss_pct": loss_pct, "latency_ms": latency_ms, "exit_code": proc.returncode}
    if not report.exists():
        out["error"] = proc.stderr.strip().splitlines()[-1:] or ["no report"]
        return out
    r = json.loads(report.read_text())
    ranges = r.get("range_error_vs_reports_m") or r["range_error_m"]
    gaps = [g for layer in r["balanced_layers"] for g in layer["gaps_deg"]]
    links = r.get("link_bytes_per_s", {})
    out.update({
        "range_max_m": max(v["max"] for v in ranges.values() if v["max"] is not None),
        "range_mean_m": max(v["mean"] for v in ranges.values() if v["mean"] is not None),
        "gap_error_deg": max(abs(g - 360 / len(gaps)) for g in gaps) if gaps else None,
        "down_Bps": max(v["down"] for v in links.values()) if links else None,
        "up_Bps": max(v["up"] for v in links.values()) if links else None,
        "missed_ticks": r.get("missed_ticks"),
        "lost": r.get("lost"),
    })
    return out


def _cell(r: dict) -> str:
    """The worst range error and gap, who was lost; "**no**" where the formation was not reached."""
    if "error" in r:
        return f"exit {r['exit_code']}"
    gap = "" if r["gap_error_deg"] is None else f" {r['gap_error_deg']:.1f}°"
    lost = f" lost {','.join(sorted(r['lost']))}" if r.get("lost") else ""
    text = f"{r['range_max_m']:.1f} m{gap}{lost}"
    return text if r["exit_code"] == 0 else (f"**no**: {text}" if r["exit_code"] == 5 else f"exit {r['exit_code']}: {text}")


def markdown(rows: list[dict]) -> str:
    """One row per rate and loss, one column per latency; the bytes per vehicle of each rate."""
    latencies = sorted({r["latency_ms"] for r in rows})
    lines = ["| rate | loss | " + " | ".join(f"{d:g} ms" for d in latencies) + " | B/s down/up |",
             "|---:|---:|" + "---|" * len(latencies) + "---:|"]
    for rate in sorted({r["rate_hz"] for r in rows}, reverse=True):
        for loss in sorted({r["loss_pct"] for r in rows}):
            cells = {r["latency_ms"]: r for r in rows if r["rate_hz"] == rate and r["loss_pct"] == loss}
            if not cells:
                continue
            base = cells[min(cells)]
            traffic = "" if base.get("down_Bps") is None else f"{base['down_Bps']:.0f}/{base['up_Bps']:.0f}"
            lines.append(f"| {rate:g} Hz | {loss:g} % | " + " | ".join(_cell(cells[d]) if d in cells else ""
                                                                 for d in latencies) + f" | {traffic} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", default="20,10,5,2")
    p.add_argument("--loss", default="0,10,30")
    p.add_argument("--latency", default="0,200,500")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--duration", type=float, help="fly this many seconds instead of the mission's (smoke runs)")
    p.add_argument("--out", help="also write the rows as JSON here")
    p.add_argument("--table-from", metavar="ROWS.json", help="print the table of rows written by --out; fly nothing")
    args = p.parse_args(argv)
    if args.table_from:
        print(markdown(json.loads(Path(args.table_from).read_text())))
        return 0
    grid = list(itertools.product(*(map(float, s.split(",")) for s in (args.rates, args.loss, args.latency))))
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(cell, r, l, d, args.speedup, Path(tmp), args.duration) for r, l, d in grid]
        rows = []
        for k, f in enumerate(futures):
            rows.append(f.result())
            print(f"{k + 1}/{len(grid)} {rows[-1]}", file=sys.stderr, flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
