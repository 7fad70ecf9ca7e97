"""Cost of the SITL shim: how many vehicles one process flies at 1x, and the speedup for 10;
then the whole shim, one process or split (``--processes``), as fast as it steps.

Run: python benchmarks/bench_shim.py [--smoke]
Every vehicle sends GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, SYS_STATUS, GPS_RAW_INT
and SYSTEM_TIME at 10 Hz (plus heartbeats and counters) to one UDP peer. The first table
times the loop in-process without the wall clock: the work for one simulated second, on
one core. The second runs ``python -m sitl_shim --lockstep`` as a real process (or
processes), streams asked for over MAVLink, and steps it as fast as it answers: the
speedup it sustains, with every part on its own core.
"""
from __future__ import annotations

import socket
import subprocess
import sys
import time

from sitl_shim.autopilot import TELEMETRY
from sitl_shim.mavlink import mav
from sitl_shim.world import PHYSICS_DT_S, build_world


def wall_per_sim_second(n: int, sim_s: float = 2.0) -> tuple[float, float]:
    """Wall seconds per simulated second, and messages sent per simulated second."""
    world = build_world(None, vehicles=n, base_port=0)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    hello = mav.MAVLink(None, 255, 190)
    for ep in world.endpoints:  # register the sink as each vehicle's peer
        sink.sendto(hello.heartbeat_encode(6, 8, 0, 0, 0).pack(hello), ("127.0.0.1", ep.port))
    time.sleep(0.05)
    for ep in world.endpoints:
        ep.receive()
    for plane in world.planes:
        for msg_id in TELEMETRY:
            plane.intervals_s[msg_id] = 0.1
    t0 = time.perf_counter()
    ticks = int(sim_s / PHYSICS_DT_S)
    for _ in range(ticks):
        world.step()
        world.emit()
    wall = (time.perf_counter() - t0) / sim_s
    sent = sum(ep.counters.sent for ep in world.endpoints)
    for ep in world.endpoints + [world.rover.ep]:
        ep.close()
    sink.close()
    return wall, sent / sim_s


def lockstep_speedup(n: int, processes: int, sim_s: float) -> float:
    """Simulated seconds per wall second of ``sitl_shim --vehicles n --lockstep --processes P``
    streaming TELEMETRY at 10 Hz to one peer, stepped half a second at a time."""
    from mavformation.runtime.sitl import start_shim
    shim = start_shim(None, "--vehicles", str(n), "--lockstep", "--processes", str(processes), timeout_s=60)
    assert shim.lockstep is not None
    step_port = shim.lockstep
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    try:
        _ask_for_telemetry(sink, shim.vehicles, 10.0)
        control = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        control.settimeout(60)

        def step_to(t_s: float) -> None:
            control.sendto(b"STEP %.3f" % t_s, step_port)
            while not control.recv(64).startswith(b"AT"):
                pass
        step_to(0.5)  # the commands are handled before this first step
        t0 = time.perf_counter()
        for k in range(1, int(sim_s / 0.5) + 1):
            step_to(0.5 + 0.5 * k)
        wall = time.perf_counter() - t0
        control.close()
    finally:
        sink.close()
        shim.stop()
    return sim_s / wall


def _ask_for_telemetry(sock: socket.socket, vehicles: dict[int, str], hz: float) -> None:
    """``sock`` becomes a peer of every vehicle, asking each for TELEMETRY at ``hz``."""
    gcs = mav.MAVLink(None, 255, 190)
    for sysid, conn in vehicles.items():
        addr = ("127.0.0.1", int(conn.rsplit(":", 1)[1]))
        sock.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs), addr)
        for msg_id in TELEMETRY:
            cmd = gcs.command_long_encode(sysid, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                                          0, 0, 0, 0, 0)
            sock.sendto(cmd.pack(gcs), addr)


def realtime_speedup(n: int, speedup: float, processes: str, wall_s: float) -> float:
    """The speedup ``sitl_shim --vehicles n --speedup S`` delivers in real time: ATTITUDEs that
    arrive from the first and the last vehicle (each part's, when split) per wall second, over
    the 10 Hz that every vehicle streams. A shim that falls behind skips ticks (and their
    messages) rather than let its clock slip, so a count is what shows it."""
    from mavformation.runtime.sitl import start_shim
    shim = start_shim(None, "--vehicles", str(n), "--speedup", f"{speedup:g}", "--processes", processes,
                      timeout_s=60)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # everyone's telemetry, never read
    sink.bind(("127.0.0.1", 0))
    watch = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # two vehicles', read as it comes
    watch.bind(("127.0.0.1", 0))
    watch.settimeout(0.1)
    watched = {1: shim.vehicles[1], n: shim.vehicles[n]}
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    try:
        _ask_for_telemetry(sink, shim.vehicles, 10.0)
        _ask_for_telemetry(watch, watched, 10.0)
        counts = {1: 0, n: 0}
        t_end = time.monotonic() + 1.0 + wall_s
        t_count = time.monotonic() + 1.0  # the first wall second: the rates take hold
        while (now := time.monotonic()) < t_end:
            try:
                data = watch.recv(65535)
            except socket.timeout:
                continue
            for msg in parser.parse_buffer(data) or []:
                if now >= t_count and msg.get_type() == "ATTITUDE" and msg.get_srcSystem() in counts:
                    counts[msg.get_srcSystem()] += 1
    finally:
        sink.close()
        watch.close()
        shim.stop()
    return min(counts.values()) / (10.0 * wall_s)


def main() -> int:
    smoke = "--smoke" in sys.argv[1:]  # CI: seconds, not minutes
    print("vehicles  wall per simulated s  messages/s  max speedup")
    best_1x = 0
    for n in ((3, 10) if smoke else (10, 50, 100, 200, 250)):  # 250: MAVLink's system ids
        wall, rate = wall_per_sim_second(n, 0.5 if smoke else 2.0)
        print(f"{n:8d}  {wall * 1e3:17.1f} ms  {rate:10.0f}  {1 / wall:9.1f}x")
        if wall < 1.0:
            best_1x = n
    print(f"largest tested team flown at 1x on one core: {best_1x} vehicles (10 Hz telemetry)")
    print("\nthe shim as processes, lock-step, stepped as fast as it answers (10 Hz telemetry):")
    print("vehicles  processes  speedup")
    for n, parts in (((10, 1), (10, 2)) if smoke else ((100, 1), (100, 2), (250, 1), (250, 2))):
        speedup = lockstep_speedup(n, parts, 1.0 if smoke else 6.0)
        print(f"{n:8d}  {parts:9d}  {speedup:6.1f}x")
    print("\nin real time: the speedup asked for, and what arrives (ATTITUDEs of the first and last vehicle):")
    print("vehicles  asked  processes  delivered")
    for n, asked, processes in (((10, 5.0, "auto"),) if smoke else
                                ((250, 5.0, "1"), (250, 5.0, "auto"), (250, 8.0, "auto"))):
        delivered = realtime_speedup(n, asked, processes, 2.0 if smoke else 5.0)
        print(f"{n:8d}  {asked:4.0f}x  {processes:>9}  {delivered:8.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
