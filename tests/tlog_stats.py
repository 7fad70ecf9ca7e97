"""Bytes per vehicle and direction, counted from a .tlog (each packet as it crossed the link)."""
from __future__ import annotations

from collections import Counter, defaultdict

from pymavlink import mavutil

BUDGET_BPS = 500.0   # per vehicle and direction: three vehicles and the rover share a SiK pair
GCS = 255


def tlog_rates(path) -> tuple[dict[int, float], dict[int, float], dict[int, Counter]]:
    """(down B/s, up B/s, kinds heard while setpoints flowed) per commanded vehicle.

    Rates are over the vehicle's own time (the span of its GLOBAL_POSITION_INT stamps),
    the whole log (preflight too); the ground station's heartbeat, one a link, is
    shared among the links. "While setpoints flowed": from a vehicle's first
    SET_ATTITUDE_TARGET to its last.
    """
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    down, up = Counter(), Counter()
    beats, links = 0, set()
    span: dict[int, list[float]] = defaultdict(list)
    kinds: dict[int, list[tuple[int, str]]] = defaultdict(list)   # (packet index, type) from each vehicle
    setpoints: dict[int, list[int]] = defaultdict(list)           # packet indices of setpoints to each
    for n, msg in enumerate(iter(log.recv_match, None)):
        size, src = len(msg.get_msgbuf()), msg.get_srcSystem()
        if src == GCS:
            target = getattr(msg, "target_system", None)
            if msg.get_type() == "HEARTBEAT":
                beats += size
            elif target:
                up[target] += size
                if msg.get_type() == "SET_ATTITUDE_TARGET":
                    setpoints[target].append(n)
            continue
        down[src] += size
        links.add(src)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            span[src].append(msg.time_boot_ms / 1000.0)
        kinds[src].append((n, msg.get_type()))
    vehicles = [s for s in span if s in setpoints]
    seconds = {s: max(span[s]) - min(span[s]) for s in vehicles}
    share = beats / len(links)
    flying = {s: Counter(k for n, k in kinds[s] if setpoints[s][0] <= n <= setpoints[s][-1]) for s in vehicles}
    return ({s: down[s] / seconds[s] for s in vehicles}, {s: (up[s] + share) / seconds[s] for s in vehicles}, flying)
