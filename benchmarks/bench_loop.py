"""Cost of the controller's loop: telemetry in, the step, setpoints out, over real UDP.

Run: python benchmarks/bench_loop.py [--sizes 10,25,50] [--rates 20,50] [--seconds 20]
The shim runs in its own process (as it would on the same 2 cores); the controller
flies N vehicles at the given rate at 1x for --seconds and reports missed ticks and
the tick latency (wall time from snapshot to the last setpoint sent).
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import yaml

from mavformation.mission import load_mission
from mavformation.runtime.controller import Controller, RunOptions
from mavformation.runtime.sitl import start_shim

NETWORK = 250   # vehicles on the first network (system ids 1..250; the target is 254)


def mission_file(n: int, rate_hz: float, seconds: float, folder: Path, streams: str = "control") -> Path:
    """N vehicles on one cyclic ring. ``streams``: ``control``, every stream and the setpoints at the
    control rate (at most 40 Hz); ``radio``, no rates given, so the mission's radio default."""
    vehicles = []
    for k in range(n):
        a = 2 * math.pi * k / n
        vehicles.append({"id": k + 1, "orbit_m": 600, "roll_limit_deg": 35, "altitude_m": 100 + 3 * k,
                         "start": {"x_m": round(800 * math.sin(a), 1), "y_m": round(800 * math.cos(a), 1),
                                   "heading_deg": round(math.degrees(a) + 90, 1) % 360}})
        if k >= NETWORK:   # past one network's ids: a second, numbered 1.. again (each plane is a link)
            vehicles[-1].update({"id": 1001 + k - NETWORK, "sysid": 1 + k - NETWORK})
    # every stream at the control rate (at most 40 Hz) and setpoints at it, as every table in
    # docs/speed.md was flown: not the radio default (4 Hz), which would measure a lighter load
    doc = {"name": f"loop-{n}-{rate_hz:g}hz", "duration_s": seconds, "step_s": 1.0 / rate_hz, "window_s": seconds / 2,
           **({"telemetry_hz": min(rate_hz, 40.0)} if streams == "control" else {}),
           "orbit_rate_rps": 20 / 600, "gains": {"k1": 0.02, "k2": 0.1}, "vehicles": vehicles,
           "target": {"sysid": 254, "motion": [{"duration_s": seconds, "speed_mps": 1, "heading_deg": 0}],
                      "measurement": {"rate_hz": 5, "noise_m": 1.0}},
           "formation": {"engage_within_m": 1e6,
                         "layers": [{"name": "ring", "law": "cyclic", "members": [v["id"] for v in vehicles],
                                     "kappa": 0.02}]}}
    path = folder / f"loop-{n}-{rate_hz:g}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,25,50")
    ap.add_argument("--rates", default="20,50")
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print("vehicles  rate   ticks  missed  tick p50   tick p99")
    with tempfile.TemporaryDirectory() as tmp:
        for rate in (float(r) for r in args.rates.split(",")):
            for n in (int(s) for s in args.sizes.split(",")):
                path = mission_file(n, rate, args.seconds, Path(tmp))
                m = load_mission(path)
                shim = start_shim(str(path))
                try:
                    ctl = Controller(m, shim.vehicles, shim.target[1],
                                     RunOptions(view="quiet", preflight_timeout_s=60), log=lambda *a: None)
                    rep = ctl.run()
                finally:
                    shim.stop()
                ticks = len(ctl.tick_wall_s)
                lat = rep["tick_latency_ms"]
                print(f"{n:8d} {rate:4.0f} Hz {ticks:6d} {rep['missed_ticks']:7d} {lat['p50']:7.2f} ms {lat['p99']:7.2f} ms",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
