"""Bytes per vehicle and direction, counted from a .tlog (each packet as it crossed the link)."""
from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass

from pymavlink import mavutil

BUDGET_BPS = 500.0   # per vehicle and direction: three vehicles and the rover share a SiK pair
GCS = 255


@dataclass
class Traffic:
    down_Bps: float          # the whole log (preflight and hand-back too), over the vehicle's own time
    up_Bps: float
    flight_down_Bps: float   # from its first setpoint to its last
    flight_up_Bps: float
    flying: Counter          # message types heard from it while setpoints flowed


def tlog_traffic(path) -> dict[int, Traffic]:
    """Per commanded vehicle (one that was sent SET_ATTITUDE_TARGET). Time is the vehicle's own
    (its GLOBAL_POSITION_INT stamps); the ground station's heartbeat, one a link, is shared
    among the links; anything else from the ground station counts to its target_system."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    rows = []   # (index, sysid it concerns, "down"/"up"/"beat", size, type, vehicle seconds or None)
    for n, msg in enumerate(iter(log.recv_match, None)):
        size, src, kind = len(msg.get_msgbuf()), msg.get_srcSystem(), msg.get_type()
        if src == GCS:
            way, sysid = ("beat", None) if kind == "HEARTBEAT" else ("up", getattr(msg, "target_system", None))
        else:
            way, sysid = "down", src
        stamp = msg.time_boot_ms / 1000.0 if kind == "GLOBAL_POSITION_INT" else None
        rows.append((n, sysid, way, size, kind, stamp))
    links = {r[1] for r in rows if r[2] == "down"}
    beats = sum(r[3] for r in rows if r[2] == "beat") / max(len(links), 1)
    setpoints = defaultdict(list)
    for n, sysid, way, _, kind, _ in rows:
        if way == "up" and kind == "SET_ATTITUDE_TARGET":
            setpoints[sysid].append(n)
    out = {}
    for vid, marks in setpoints.items():
        first, last = marks[0], marks[-1]
        mine = [r for r in rows if r[1] == vid]
        stamps = [r[5] for r in mine if r[5] is not None]
        in_flight = [r for r in mine if first <= r[0] <= last]
        flight_stamps = [r[5] for r in in_flight if r[5] is not None]
        span, flight_span = max(stamps) - min(stamps), max(flight_stamps) - min(flight_stamps)
        flight_beats = beats * sum(1 for r in rows if r[2] == "beat" and first <= r[0] <= last) / max(
            sum(1 for r in rows if r[2] == "beat"), 1)
        out[vid] = Traffic(sum(r[3] for r in mine if r[2] == "down") / span,
                           (sum(r[3] for r in mine if r[2] == "up") + beats) / span,
                           sum(r[3] for r in in_flight if r[2] == "down") / flight_span,
                           (sum(r[3] for r in in_flight if r[2] == "up") + flight_beats) / flight_span,
                           Counter(r[4] for r in in_flight if r[2] == "down"))
    return out


def thrust_at_stops(path, skip_share: float = 0.2) -> dict[int, float]:
    """Per commanded vehicle, the share of its SET_ATTITUDE_TARGETs whose thrust sits at idle or
    full, leaving out the first ``skip_share`` of them (the approach and the engagement)."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    thrust: dict[int, list[float]] = defaultdict(list)
    for msg in iter(lambda: log.recv_match(type="SET_ATTITUDE_TARGET"), None):
        thrust[msg.target_system].append(msg.thrust)
    out = {}
    for sysid, values in thrust.items():
        kept = values[int(len(values) * skip_share):]
        out[sysid] = sum(1 for t in kept if t <= 0.001 or t >= 0.999) / max(len(kept), 1)
    return out
