"""What a run gives out besides setpoints: the report, the live view, the map's frames, and
every vehicle's traffic forwarded to other ground stations (``--out``)."""
from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Any, Callable

import numpy as np

from ..estimation import Estimate
from ..lifecycle import FormationLife
from ..mav.forward import Forwarder
from ..mav.vehicle import Vehicle
from ..plan import Plan
from ..report import REPORT_VERSION, History, Recorder, ReportMode
from ..step import YawRates
from .air import AirSense
from .flight import Flight, Sensed
from .health import Health
from .mapfeed import LiveMoment, MapSink, live_frame
from .station import Station
from .view import LiveView

VIEW_RATE_MIN_S = 0.5       # the live view's B/s over less vehicle time than this: not shown
CHECKPOINT_EVERY_S = 2.0    # wall seconds between the reports handed over while flying (run --report)
CHECKPOINT_SHARE = 0.05     # the tick's thread spends at most this share of its time making them


def _write_checkpoint(sink: Callable[[dict, dict, Any], None], report: dict, rows: dict[str, list],
                      plan: Plan) -> None:
    """The checkpoint's arrays and files, off the tick's thread."""
    from ..plot import PlotSpec
    sink(report, History(**rows).arrays(plan), PlotSpec.from_plan(plan))


class Outputs:
    """The live view and map, the forwarder, and the run's measures the report carries."""

    def __init__(self, station: Station, health: Health):
        self.st, self.health = station, health
        self._system_of: dict[int, int] = {}   # --out: system id -> the mission's id (_one_network)
        self.forwarder = self._open_forwarder()
        self.view = LiveView(station.opt.view)
        self.map: MapSink | None = None  # the live map page (run --map), given by the CLI
        self.air: AirSense | None = None  # the standoff law's, made with the flight: its summary reported
        self.missed_ticks = 0
        self.tick_wall_s: list[float] = []
        self._traffic_from: tuple[float, dict] = (0.0, {})  # (controller time, Router.traffic) at the first tick
        self._view_traffic: tuple[float, dict] = (0.0, {})  # the same at the last live-view refresh
        self._next_checkpoint = 0.0   # perf_counter() of the next report handed over while flying
        self._writer: threading.Thread | None = None  # the last checkpoint's write, off the tick's thread

    # ----- forwarding -------------------------------------------------------------
    def _open_forwarder(self) -> Forwarder | None:
        """The --out ground stations, relayed every vehicle's and the target's frames; on a bad
        one (OutputError, a ValueError) the links are closed again."""
        st = self.st
        if not st.opt.outputs:
            return None
        try:
            self._system_of = _one_network(st.router.wire)
            forwarder = Forwarder(st.opt.outputs, self._forward_up, self._flown)
        except ValueError:
            for link in st.links.values():
                link.close()
            raise
        st.router.relay = forwarder.relay
        return forwarder

    def _forward_up(self, frame: bytes, target_sysid: int, kind: str) -> bool:
        """A ground station's frame to the system it addresses (by the system id it sees); 0: to
        every vehicle."""
        if not target_sysid:
            return self.st.router.send_forwarded(frame, list(self.st.m.vehicle_ids), kind)
        sysid = self._system(target_sysid)
        return sysid is not None and self.st.router.send_forwarded(frame, [sysid], kind)

    def _flown(self, target_sysid: int) -> bool:
        if not target_sysid:
            return self.health.flown(0)
        sysid = self._system(target_sysid)
        return sysid is not None and self.health.flown(sysid)

    def _system(self, wire_sysid: int) -> int | None:
        """The mission's id of the system a ground station knows as ``wire_sysid``, if any."""
        return self._system_of.get(wire_sysid)

    def start(self) -> None:
        if self.forwarder is not None:
            self.forwarder.start()

    def close(self) -> None:
        self.view.close()
        if self._writer is not None:  # the run's own report is written after this: never under it
            self._writer.join()
        if self.forwarder is not None:
            self.forwarder.close()

    # ----- each tick --------------------------------------------------------------
    def flight_began(self, t0: float) -> None:
        """Traffic is counted from here: the report's rates and the live view's."""
        self._traffic_from = self._view_traffic = (t0, self.st.router.traffic_now())
        self._next_checkpoint = time.perf_counter() + CHECKPOINT_EVERY_S

    def checkpoint(self, recorder: Recorder) -> None:
        """When due, what was flown so far to the run's writer (``RunOptions.checkpoint``): a short
        report marked interrupted and the history, so that a run killed outright (SIGKILL, a power
        cut) leaves what it flew up to a few seconds before. The run's end replaces it.

        The tick's thread only flushes the recorder and copies the history's lists (their rows are
        never written again); the arrays, the JSON and the files are made in a thread of its own.
        The full report is not made here: at 250 vehicles it took 1.3 s, 60 ticks at 50 Hz."""
        sink = self.st.opt.checkpoint
        if sink is None or time.perf_counter() < self._next_checkpoint:
            return
        if self._writer is not None and self._writer.is_alive():
            return  # the last one is still being written: the next tick asks again
        wall0 = time.perf_counter()
        end_s = recorder.flush()
        rows = {k: list(v) for k, v in vars(recorder.history).items()}
        report = self._checkpoint_report(end_s, recorder.engaged_at_s)
        self._writer = threading.Thread(target=_write_checkpoint, args=(sink, report, rows, recorder.plan),
                                        name="checkpoint", daemon=True)
        self._writer.start()
        cost = time.perf_counter() - wall0
        self._next_checkpoint = wall0 + max(CHECKPOINT_EVERY_S, cost / CHECKPOINT_SHARE)

    def _checkpoint_report(self, end_s: float | None, engaged_at_s: float | None) -> dict:
        """What a report written while flying says: how far the flight got and what happened in it,
        not its judgement (the run's end makes that)."""
        st, health = self.st, self.health
        return {"version": REPORT_VERSION, "mission": st.m.name, "mode": self._mode(), "duration_s": end_s,
                "interrupted": True,
                "checkpoint": "written while flying: the run did not end here (killed, or still flying); not judged",
                "engaged_at_s": engaged_at_s, "missed_ticks": self.missed_ticks, **self._lost_and_taken(),
                "target_lost_at_s": health.target_lost_at_s, "warnings": list(st.warnings),
                **(self.air.summary() if self.air is not None else {})}

    def _mode(self) -> ReportMode:
        return "sitl" if self.st.opt.companion is None else "companion"

    def _lost_and_taken(self) -> dict:
        """The report's ``lost`` and ``taken``: who left the formation, when, and (taken) in what mode."""
        health = self.health
        return {"lost": {str(vid): round(t, 2) for vid, t in health.lost_at_s.items()},
                "taken": {str(vid): {"at_s": round(t, 2), "mode": mode} for vid, (t, mode) in health.taken.items()}}

    def after_tick(self, t_s: float, f: Flight, snap: Sensed, life: FormationLife, rates: YawRates,
                   bank: np.ndarray) -> None:
        """The live view when it is due, and a frame for the map page (5 Hz of wall time at most)."""
        if self.view.due():
            self._show(t_s, f.vs, life, rates, snap.est, np.degrees(bank), snap.age)
        if self.map is not None and self.map.due():
            self.map.publish(live_frame(self._moment(t_s, f, snap, life)))

    def _moment(self, t_s: float, f: Flight, snap: Sensed, life: FormationLife) -> LiveMoment:
        """What the map draws of this tick, from the tick's own snapshot and plan."""
        first = snap.targets[0]  # the map draws the first target (several: docs/phases.md)
        last = life.recorder.last_target_report()
        return LiveMoment(t_s, life.plan.ids, snap.x, snap.y, snap.psi, life.plan.orbit_m,
                          (float(first.x_m), float(first.y_m)), None if last is None else (last[1], last[2]),
                          [self.health.mode_label(v) for v in f.vs], life.plan.links, life.plan.active,
                          life.phase_label, life.engaged, self.health.lost_at_s, self.st.m.name,
                          self.st.m.tolerances, self.st.warnings, (float(first.vx_mps), float(first.vy_mps)),
                          None if f.air is None else f.air.latest)

    def _show(self, t_s: float, vs: list[Vehicle], life: FormationLife, rates: YawRates, est: Estimate,
              bank_deg: np.ndarray, age: np.ndarray) -> None:
        """One refresh of the live view: what each vehicle is doing and how far off it is."""
        plan, err = life.plan, {}
        for link in plan.links:
            if link.check == "none":
                continue
            i, j = plan.ids.index(link.seeker_id), plan.ids.index(link.sought_id)
            if link.check == "angle":
                a = np.degrees(rates.bearing_rad[j] - rates.bearing_rad[i]) % 360.0
                err[link.seeker_id] = ((a - link.intended_angle_deg + 180) % 360 - 180, "deg")
        rates_now = self._link_rates(*self._view_traffic)
        # bytes over a few milliseconds (the first refresh, at the first tick) are no rate
        fresh = self.st.now_s() - self._view_traffic[0] >= VIEW_RATE_MIN_S
        self._view_traffic = (self.st.now_s(), self.st.router.traffic_now())
        rows = []
        for k, v in enumerate(vs):
            e, unit = err.get(v.sysid, (None, ""))
            rows.append({"id": v.sysid, "mode": self.health.mode_label(v),
                         "range_error_m": round(float(rates.range_m[k] - plan.orbit_m[k]), 2),
                         "setpoint_error": None if e is None else round(float(e), 1), "setpoint_unit": unit,
                         "bank_cmd_deg": round(float(bank_deg[k]), 1) if plan.active[k] else None,
                         "age_s": round(float(age[k]), 2),
                         "down_Bps": rates_now[str(v.sysid)]["down"] if fresh else None,
                         "up_Bps": rates_now[str(v.sysid)]["up"] if fresh else None})
        state = life.with_phase("engaged" if life.engaged else "tracking (formation not engaged yet)")
        settle = life.recorder.settle_time_s()
        if settle is not None:
            state += f", settled since {settle:.1f} s"
        self.view.show(t_s, rows, state, self.st.m.duration_s)

    # ----- the report ---------------------------------------------------------------
    def report(self, recorder: Recorder) -> dict:
        """The run's report: the recorder's judgement and what the run measured beside it."""
        st, health = self.st, self.health
        ticks = np.array(self.tick_wall_s) if self.tick_wall_s else np.zeros(1)
        return recorder.report(self._mode(), {
            "controls": sorted(st.own),
            "missed_ticks": self.missed_ticks,
            "tick_latency_ms": {"p50": round(float(np.percentile(ticks, 50)) * 1e3, 3),
                                "p99": round(float(np.percentile(ticks, 99)) * 1e3, 3)},
            "target_reports": st.target.reports,
            "target_lost_at_s": health.target_lost_at_s,
            **({"targets": {t.name: {"sysid": t.sysid, "reports": feed.reports,
                                     "lost_at_s": health.targets_lost.get(t.name), "on_lost": t.on_lost}
                            for t, feed in zip(st.m.all_targets, st.targets)}}
               if len(st.targets) > 1 else {}),
            **self._lost_and_taken(),
            "forwarding": self.forwarder.counts() if self.forwarder is not None else {},
            "warnings": st.warnings,
            "refused": self._refused_counts(),
            "link_bytes_per_s": self._link_rates(*self._traffic_from, by_message=True),
            **(self.air.summary() if self.air is not None else {}),
        })

    def _link_rates(self, t_from: float, before: dict, by_message: bool = False) -> dict:
        """Bytes per second of vehicle time that crossed each vehicle's link since ``t_from``,
        down (from it) and up (to it); by message type too if asked."""
        elapsed = max(self.st.now_s() - t_from, 1e-9)
        out: dict[str, dict] = {}
        for vid, counts in self.st.router.traffic_now().items():
            if vid not in self.st.vehicles:
                continue
            spent = counts - before.get(vid, Counter())
            row: dict[str, Any] = {way: round(sum(b for (d, _), b in spent.items() if d == way) / elapsed, 1)
                                   for way in ("down", "up")}
            if by_message:
                for way in ("down", "up"):
                    row[f"{way}_by_message"] = {name: round(b / elapsed, 1) for (d, name), b
                                                in sorted(spent.items()) if d == way}
            out[str(vid)] = row
        return out

    def _refused_counts(self) -> dict:
        """What the link layer refused, per system and per link: forged, stale, foreign."""
        st = self.st
        clocks = {str(vid): vars(v.clock.counts) for vid, v in st.vehicles.items()}
        for feed in st.targets:
            clocks[f"target {feed.sysid}"] = vars(feed.clock.counts)
        links = {spec: {k: v for k, v in vars(link.counts).items() if k != "unsigned_by_sysid"}
                 for spec, link in st.links.items()}
        route = {"misrouted": dict(st.router.counts.misrouted), "unexpected": dict(st.router.counts.unexpected)}
        return {"clock": clocks, "links": links, "routing": route}


def _one_network(wire: dict[int, int]) -> dict[int, int]:
    """A ground station behind --out sees every link as one MAVLink network: refuse two systems
    that fly with one system id (on different links); else each system id's system."""
    seen: dict[int, int] = {}
    for sysid, wire_id in sorted(wire.items()):
        if wire_id in seen:
            raise ValueError(f"--out: systems {seen[wire_id]} and {sysid} both fly as system id {wire_id} "
                             "(on different links); a ground station behind --out sees one network")
        seen[wire_id] = sysid
    return seen
