"""A flown mission again from its .tlog: positions as received, judged like a run.

The log holds what the vehicles and the target reported (GLOBAL_POSITION_INT), not
the controller's yaw-rate terms: those panels stay empty. The pursuit order is
read from the last positions, where an engaged formation keeps its angular order.
"""
from __future__ import annotations

import numpy as np

from .geo import LocalFrame
from .mav import mav  # noqa: F401  (MAVLink 2 set up before pymavlink's mavutil)
from .mission import Mission
from .plan import make_plan
from .report import Recorder
from .step import YawRates


def replay_tlog(path: str, mission: Mission, rate_hz: float = 20.0):
    """(recorder, plan) for the positions in ``path``, resampled at ``rate_hz``."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    tracks: dict[int, list[tuple[float, float, float, float, float]]] = {}
    while True:
        msg = log.recv_match(type="GLOBAL_POSITION_INT")
        if msg is None:
            break
        tracks.setdefault(msg.get_srcSystem(), []).append(
            (msg.time_boot_ms / 1000.0, msg.lat / 1e7, msg.lon / 1e7, msg.vx / 100.0, msg.vy / 100.0))
    tracks = _by_mission_id(path, mission, tracks)
    missing = [s for s in (*mission.vehicle_ids, mission.target.sysid) if len(tracks.get(s, ())) < 2]
    if missing:
        raise ValueError(f"{path}: no positions from system(s) {missing} of mission {mission.name}")
    frame = LocalFrame(mission.home.lat_deg, mission.home.lon_deg, mission.home.alt_m)
    series = {}
    for sysid, rows in tracks.items():
        a = np.array(sorted(rows))
        _, keep = np.unique(a[:, 0], return_index=True)  # one sample per instant
        a = a[keep]
        east, north = frame.to_local(a[:, 1], a[:, 2])
        series[sysid] = (a[:, 0], east, north, a[:, 3], a[:, 4])
    systems = (*mission.vehicle_ids, mission.target.sysid)
    t0 = max(series[s][0][0] for s in systems)
    t1 = min(series[s][0][-1] for s in systems)
    if t1 <= t0:
        raise ValueError(f"{path}: the systems' positions do not overlap in time")
    t = np.arange(t0, t1, 1.0 / rate_hz)
    x = np.array([np.interp(t, series[i][0], series[i][1]) for i in mission.vehicle_ids])
    y = np.array([np.interp(t, series[i][0], series[i][2]) for i in mission.vehicle_ids])
    vn = np.array([np.interp(t, series[i][0], series[i][3]) for i in mission.vehicle_ids])
    ve = np.array([np.interp(t, series[i][0], series[i][4]) for i in mission.vehicle_ids])
    tb, tx, ty = series[mission.target.sysid][:3]
    tx, ty = np.interp(t, tb, tx), np.interp(t, tb, ty)
    plan = make_plan(mission, x[:, -1], y[:, -1], float(tx[-1]), float(ty[-1]))
    rec = Recorder(mission, plan, record_every=1)
    rec.window_start_s = (t1 - t0) - mission.window_s
    rec.set_plan(plan, 0.0)
    n = len(mission.vehicle_ids)
    zeros = np.zeros(n)
    rates = YawRates(zeros, zeros, zeros, zeros, zeros, zeros)
    no = np.zeros(n, dtype=bool)
    for k in range(len(t)):
        rec.observe(float(t[k] - t0), x[:, k], y[:, k], np.arctan2(ve[:, k], vn[:, k]),
                    float(tx[k]), float(ty[k]), rates, no)
    return rec, plan


def _by_mission_id(path: str, mission: Mission, tracks: dict[int, list]) -> dict[int, list]:
    """The tracks by the mission's ids, where a vehicle flew with a sysid of its own. A .tlog does
    not say which link a frame came by: two vehicles with one system id cannot be told apart."""
    if all(v.sysid is None for v in mission.vehicles):
        return tracks
    ids: dict[int, int] = {mission.target.sysid: mission.target.sysid}
    for v in mission.vehicles:
        other = ids.setdefault(v.system_id, v.id)
        if other != v.id:
            raise ValueError(f"{path}: vehicles {other} and {v.id} both flew as system id {v.system_id}; "
                             "a .tlog does not say which link a frame came by")
    return {ids[s]: rows for s, rows in tracks.items() if s in ids}
