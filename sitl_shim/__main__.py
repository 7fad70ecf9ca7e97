"""``python -m sitl_shim``: every vehicle of a mission, and its target, over MAVLink 2."""
from __future__ import annotations

import argparse
import math
import random
import socket
import sys

from mavformation.mission import MAX_WIND_MPS, MissionError, load_mission

from .mavlink import load_key
from .network import Impairment
from .parent import watch_parent
from .split import auto_parts, run_split, run_split_lockstep
from .world import build_world, print_connections


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl_shim", description=__doc__)
    p.add_argument("mission", nargs="?", help="mission file: its vehicles, starts and target")
    p.add_argument("--vehicles", type=int, default=0, help="without a mission: N planes around --home")
    p.add_argument("--home", help="LAT,LON[,ALT] of the local origin (without a mission)")
    p.add_argument("--base-port", type=int, default=14560,
                   help="target on this UDP port, vehicle k on port+k (0: free ports, printed)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--target-only", action="store_true", help="simulate only the target rover")
    p.add_argument("--key", help="MAVLink 2 signing key file (64 hex digits or a passphrase)")
    p.add_argument("--wind", metavar="EAST,NORTH",
                   help="steady wind in m/s, the direction the air moves to (default: the mission's wind, "
                        "whose gusts stay; calm without a mission)")
    p.add_argument("--seed", type=int, default=0, help="the target's noise and dropouts")
    p.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time moves only on a controller's STEP requests (prints its port); "
                        "--speedup is then ignored")
    p.add_argument("--lockstep-clients", type=int, default=1, metavar="N",
                   help="with --lockstep: N controllers step the world (one companion per vehicle); it moves "
                        "only as far as all N have asked")
    p.add_argument("--link-loss", action="append", default=[], metavar="SYSID@FROM[-UNTIL]",
                   help="vehicle SYSID's radio goes silent (both ways) from FROM until UNTIL simulated "
                        "seconds since the shim started, or for good; repeatable")
    p.add_argument("--impair", metavar="LOSS_PCT,LATENCY_MS",
                   help="every system's radio, both ways: each message lost with LOSS_PCT %% probability, "
                        "the rest LATENCY_MS late, in simulated time (seeded by --seed); real time only: "
                        "a lock-step world is frozen between steps, so a late reply would never come")
    p.add_argument("--processes", default="auto", metavar="N|auto",
                   help="fly the vehicles in N processes, a share each (auto: as many as the "
                        "vehicles times --speedup need, at most one a core; with --lockstep, one)")
    p.add_argument("--boot-age", action="append", default=[], metavar="SYSID=SECONDS",
                   help="system SYSID booted SECONDS before the shim started: its time_boot_ms starts "
                        "there (default: vehicle k, in mission order from 0, 30 + 7.3 k; the target 5); "
                        "repeatable")
    return p


def parse_boot_age(spec: str) -> tuple[int, float]:
    """``3=120.5``: (sysid, seconds)."""
    sysid, sep, seconds = spec.partition("=")
    try:
        if not sep:
            raise ValueError
        return int(sysid), float(seconds)
    except ValueError:
        raise ValueError(f"--boot-age {spec!r}: expected SYSID=SECONDS") from None


def parse_wind(spec: str) -> tuple[float, float]:
    """``5,-3``: (east, north) in m/s."""
    try:
        east, north = (float(v) for v in spec.split(","))
    except ValueError:
        raise ValueError(f"--wind {spec!r}: expected EAST,NORTH in m/s (e.g. 5,-3)") from None
    if not (math.isfinite(east) and math.isfinite(north)) or math.hypot(east, north) > MAX_WIND_MPS:
        raise ValueError(f"--wind {spec!r}: expected a finite wind of at most {MAX_WIND_MPS:g} m/s")
    return east, north


def lockstep_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def parse_link_loss(spec: str, sysids: set[int]) -> tuple[int, float, float]:
    """``3@60`` or ``3@60-90``: (sysid, from, until) in simulated seconds."""
    try:
        sysid, _, span = spec.partition("@")
        start, _, end = span.partition("-")
        out = (int(sysid), float(start), float(end) if end else float("inf"))
    except ValueError:
        raise ValueError(f"--link-loss {spec!r}: expected SYSID@FROM or SYSID@FROM-UNTIL (seconds)") from None
    if out[0] not in sysids:
        raise ValueError(f"--link-loss {spec!r}: no system with sysid {out[0]} (vehicles and target: {sorted(sysids)})")
    if not out[1] < out[2]:
        raise ValueError(f"--link-loss {spec!r}: FROM must come before UNTIL")
    return out


def parse_impair(spec: str, seed: int) -> Impairment:
    """``10,200``: 10 % loss and 200 ms latency."""
    try:
        loss_pct, latency_ms = (float(v) for v in spec.split(","))
    except ValueError:
        raise ValueError(f"--impair {spec!r}: expected LOSS_PCT,LATENCY_MS (e.g. 10,200)") from None
    if not (0 <= loss_pct < 100 and 0 <= latency_ms <= 60_000):
        raise ValueError(f"--impair {spec!r}: expected loss 0..<100 % and latency 0..60000 ms")
    return Impairment(loss_pct / 100, latency_ms / 1000, random.Random(seed))


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    watch_parent()
    try:
        mission = load_mission(args.mission) if args.mission else None
        if mission is None and args.vehicles <= 0 and not args.target_only:
            print("error: give a mission file, or --vehicles N", file=sys.stderr)
            return 2
        home = tuple(float(v) for v in args.home.split(",")) if args.home else None
        if home is not None and len(home) == 2:
            home = home + (0.0,)
        wind = parse_wind(args.wind) if args.wind is not None else None
        if not args.speedup > 0:
            raise ValueError(f"--speedup {args.speedup:g}: must be > 0")
        key = load_key(args.key) if args.key else None
        boot_ages = dict(parse_boot_age(spec) for spec in args.boot_age)
        world = build_world(mission, args.vehicles, home, args.base_port, key, args.target_only, wind, args.seed,
                            boot_ages)
        sysids = {ep.name for ep in world.endpoints} | {rv.ep.name for rv in world.rovers}
        world.link_losses = [parse_link_loss(spec, sysids) for spec in args.link_loss]
        if args.lockstep_clients < 1 or (args.lockstep_clients > 1 and not args.lockstep):
            raise ValueError("--lockstep-clients N: N >= 1, and only with --lockstep")
        if args.impair and args.lockstep:
            raise ValueError("--impair needs real time: a lock-step world is frozen between steps, "
                             "so a delayed reply would never come")
        parts = parse_processes(args.processes, len(world.planes), None if args.lockstep else args.speedup)
        if args.impair:
            for ep in world.endpoints + [rv.ep for rv in world.rovers]:
                ep.impair = parse_impair(args.impair, args.seed * 1000 + ep.name)  # its own draws
    except MissionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    failure = None
    if args.lockstep:
        control = lockstep_socket()
        # printed first: a launcher reads lines until the target's, the last
        print(f"lockstep: 127.0.0.1:{control.getsockname()[1]}", flush=True)
        print_connections(world)
        if parts > 1:
            failure = run_split_lockstep(world, parts, control, args.duration, args.lockstep_clients)
        else:
            world.run_lockstep(control, args.duration, args.lockstep_clients)
    else:
        print_connections(world)
        if parts > 1:
            failure = run_split(world, parts, args.speedup, args.duration)
        else:
            world.run(args.speedup, args.duration)
    if failure:
        print(f"error: {failure}; every part stopped", file=sys.stderr)
        return 1
    print("sitl_shim: stopped", file=sys.stderr)
    return 0


def parse_processes(spec: str, vehicles: int, speedup: float | None) -> int:
    """``--processes``: N or auto (:func:`sitl_shim.split.auto_parts`), at most one a vehicle."""
    if spec == "auto":
        return auto_parts(vehicles, speedup)
    try:
        n = int(spec)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"--processes {spec!r}: expected a whole number >= 1, or auto")
    return max(1, min(n, vehicles))


if __name__ == "__main__":
    sys.exit(main())
