"""Cost of the SITL shim: how many vehicles one process flies at 1x, and the speedup for 10.

Run: python benchmarks/bench_shim.py [--smoke]
Every vehicle sends GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, SYS_STATUS, GPS_RAW_INT
and SYSTEM_TIME at 10 Hz (plus heartbeats and counters) to one UDP peer; the loop
is timed without the wall clock, so the figure is the work for one simulated second.
"""
from __future__ import annotations

import socket
import sys
import time

from sitl_shim.autopilot import TELEMETRY
from sitl_shim.mavlink import mav
from sitl_shim.world import PHYSICS_DT_S, build_world


def wall_per_sim_second(n: int, sim_s: float = 2.0) -> float:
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
