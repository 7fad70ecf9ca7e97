"""The tick: the paper's sum (19) flown over MAVLink, in the order it runs.

Read the links (the target's reports into their estimators), sense (every vehicle's last
report in the mission's local frame, brought to now, neighbours predicted through gaps),
live (the formation's life: re-planned without a lost vehicle, engaged once on orbit,
its phases), steer (``step``: u_t + u_c + u_a, on the state each setpoint will meet when
it lands), command (each yaw rate an attitude or heading setpoint, sent at the vehicle's
own rate); then the recorder, the live view and the map's frame (:class:`Outputs`).
"""
from __future__ import annotations

import numpy as np

from ..estimation import agents_estimate
from ..lifecycle import FormationLife
from ..mav.vehicle import Vehicle, send_attitudes
from ..model import advance
from ..prediction import ARC_HORIZON_S, seen
from ..report import Recorder, initial_state
from ..step import Snapshot, YawRates, step
from .flight import HEADING_PERIOD_S, Flight, Seen, Sensed
from .handover import HandOver
from .health import Health
from .outputs import Outputs
from .preflight import Preflight
from .setpoints import SPEED_KP, SPEED_KP_MOVING, attitude_setpoints, heading_setpoints
from .station import Station

# ticks the recorder buffers before judging them (the report is the same at any block): its metrics
# over 128 ticks of 250 vehicles were 3-5 ms inside one tick. Over 4, with each closest pair found
# in the block too, a 250-vehicle ring's recorder took 0.63 ms at p99 and 0.12 ms on average a
# tick; over 16 with the closest pair found each tick, 1.0 and 0.33 (docs/speed.md)
LIVE_RECORD_BLOCK = 4


class Tick:
    """One tick of the flight, its parts each a method; the recorder made at the first."""

    def __init__(self, station: Station, preflight: Preflight, health: Health, handover: HandOver,
                 outputs: Outputs):
        self.st, self.preflight, self.health, self.handover, self.outputs = (
            station, preflight, health, handover, outputs)
        self.recorder: Recorder | None = None  # created at the first tick, kept for plots

    def __call__(self, f: Flight, now: float) -> None:
        due = f.timesync.take(now)
        if due:
            self.preflight.timesync(due)
            self.preflight.quiet_late(due)
        reports = self._target_reports(f)
        self.health.check_target(now, f.t0)
        snap = self._sense(f, now)
        life = self._live(f, snap, now)
        for r in reports:  # the target's own word, kept beside the estimate: the report judges both
            life.recorder.observe_target_report(*r)
        rates = self._steer(f, snap, now)
        bank, saturated = self._command(f, snap, rates, now)
        life.recorder.observe(now - f.t0, snap.x, snap.y, snap.psi, snap.est.x_m, snap.est.y_m, rates,
                              saturated & f.own_mask & life.plan.active)
        self.outputs.after_tick(now - f.t0, f, snap, life, rates, bank)

    def _target_reports(self, f: Flight) -> list[tuple[float, float, float, int]]:
        """New target reports into their estimators; (mission time, x, y, target) of each, for the recorder."""
        out = []
        for j, feed in enumerate(self.st.targets):
            for p in feed.drain():
                tx, ty = self.st.frame.to_local(p.lat_deg, p.lon_deg)
                f.estimators[j].report(p.t_s, tx, ty)
                out.append((p.t_s - f.t0, tx, ty, j))
        return out

    def _sense(self, f: Flight, now: float) -> Sensed:
        """Every vehicle's last report brought to now (predicted if stale), and the target estimate."""
        m = self.st.m
        x0, y0, psi0, age, alt, airspeed, yaw_rate, ground_speed = self._reports(f, now)
        targets = [e.estimate(now) for e in f.estimators]
        turn = np.where(np.isfinite(yaw_rate), yaw_rate, 0.0)
        if f.life is None:  # the first tick: the plan comes from these positions
            x, y, psi = advance(x0, y0, psi0, ground_speed, turn, age)
            first = agents_estimate(targets, np.array(m.target_of()))
            f.life = FormationLife(m, x, y, first.x_m, first.y_m,
                                   record_every=max(1, int(round(0.05 / m.step_s))), record_block=LIVE_RECORD_BLOCK)
            self.recorder = f.life.recorder
            f.life.recorder.set_initial(initial_state(m.vehicle_ids, x, y, psi, airspeed, alt, targets[0].x_m,
                                                      targets[0].y_m, self.st.target.motion_t_at(now)))
        est = agents_estimate(f.life.effective(targets), f.life.plan.target_of)
        x, y, psi, fresh = seen(f.life.plan, x0, y0, psi0, ground_speed, turn, age, est, m.predict_neighbours_s)
        return Sensed(x, y, psi, fresh, age, alt, airspeed, yaw_rate, turn, ground_speed, est, targets)

    def _live(self, f: Flight, snap: Sensed, now: float) -> FormationLife:
        """The formation's life this tick: re-planned without a lost vehicle, engaged once on orbit,
        and every change in what is known of a vehicle said."""
        st, health = self.st, self.health
        life = f.life
        assert life is not None  # made by the first _sense
        t_s = now - f.t0
        lost = health.check_links(f.vs, now, t_s)
        if health.check_taken(f.vs, t_s) or lost:  # lost or taken: the others re-form without it
            life.without(frozenset(health.lost_at_s), snap.x, snap.y, snap.est)
        for j in health.targets_newly_lost:  # several targets: the lost one's group follows its rule
            alive = [t.name not in health.targets_lost for t in st.m.all_targets]
            what = life.target_lost(j, alive, snap.targets, snap.x, snap.y, t_s)
            st.warn(f"target {st.m.all_targets[j].name} lost at {t_s:.1f} s: {what}")
        health.targets_newly_lost = []
        why = life.next_phase(snap.x, snap.y, snap.est, t_s)
        if why is not None:
            st.log(f"{life.phase_label} from {t_s:.1f} s ({why}), blended over "
                   f"{st.m.phases[life.phase].transition_s:g} s")
        if life.try_engage(snap.x, snap.y, snap.est, t_s):
            st.log(f"formation engaged at {t_s:.1f} s" + (f" ({life.phase_label})" if life.phase else ""))
        self._say_seen(f, snap, t_s)
        return life

    def _say_seen(self, f: Flight, snap: Sensed, t_s: float) -> None:
        """Each change in what is known of a vehicle's position, said once."""
        seen_as = np.where(snap.age <= ARC_HORIZON_S, Seen.REPORTED,
                           np.where(snap.fresh, Seen.PREDICTED, Seen.DROPPED))
        for k in np.nonzero(seen_as != f.seen_before)[0]:
            vid = f.vs[k].sysid
            if vid not in self.health.lost_at_s:  # lost: out of the plan; check_links says when it is back
                self.health.say_seen(vid, Seen(int(seen_as[k])), float(snap.age[k]), t_s)
        f.seen_before = seen_as

    def _steer(self, f: Flight, snap: Sensed, now: float) -> YawRates:
        """step() on the state each setpoint will meet when it lands, one link delay from now."""
        lead = np.array([v.delay.one_way_s if v.sysid in self.st.own else 0.0 for v in f.vs])
        xl, yl, psil = advance(snap.x, snap.y, snap.psi, snap.ground_speed, snap.turn, lead)
        ahead_s = float(lead[f.owned].mean()) if len(f.owned) else 0.0
        assert f.life is not None  # made by the first _sense
        est = (agents_estimate(f.life.effective([e.estimate(now + ahead_s) for e in f.estimators]), f.life.plan.target_of)
               if ahead_s > 0 else snap.est)  # no delay measured: the same
        # the kinematic V is the speed over the ground; a wild GPS speed falls back to the airspeed
        kin_speed = np.where(np.abs(snap.ground_speed - f.airspeed_target) < 0.5 * f.airspeed_target,
                             snap.ground_speed, f.airspeed_target)
        if f.air is None:
            return f.life.rates(now - f.t0, lambda plan: step(plan, Snapshot(xl, yl, psil, est, snap.fresh, kin_speed)))
        # the standoff law: the heading and true airspeed of the air velocity, ground less wind
        we, wn, heading, true_mps = f.air.sense(f.vs, now, snap.ground_speed * np.sin(snap.psi),
                                                snap.ground_speed * np.cos(snap.psi), snap.airspeed)
        air_snap = Snapshot(xl, yl, heading + (psil - snap.psi), est, snap.fresh, kin_speed, true_mps, we, wn)
        return f.life.rates(now - f.t0, lambda plan: step(plan, air_snap))

    def _airspeed_asked(self, f: Flight, snap: Sensed, rates: YawRates, now: float) -> np.ndarray:
        """The standoff law's airspeed (true), led by each vehicle's own lead (runtime/lead.py)."""
        assert rates.airspeed_cmd_mps is not None and f.air is not None and f.life is not None
        wanted, rate = rates.airspeed_wanted_mps, rates.airspeed_rate_mps2
        lead = f.air.lead
        if lead.learn_s <= 0.0 or wanted is None or rate is None:
            return rates.airspeed_cmd_mps
        plan = f.life.plan
        asked = lead.command(wanted, rate, *plan.airspeed_band_mps)
        flown_t = np.array([v.airspeed_t_s for v in f.vs])
        lead.learn(now, self.st.m.step_s, wanted, rate, plan.inside_band(asked), snap.airspeed * f.air.eas2tas, flown_t)
        return asked

    def _command(self, f: Flight, snap: Sensed, rates: YawRates, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Setpoints from the yaw rates, sent to each commanded vehicle at its own rate;
        (bank commanded, on the roll limit) per vehicle."""
        lim = f.limits
        airspeed_target = f.airspeed_target
        if rates.airspeed_cmd_mps is not None and f.air is not None:  # the standoff law's, true: as indicated
            airspeed_target = self._airspeed_asked(f, snap, rates, now) / f.air.eas2tas
        bank, pitch, thrust, saturated = attitude_setpoints(
            rates.total_rps, snap.yaw_rate, snap.airspeed, airspeed_target, snap.alt, f.alt_target,
            lim.roll_limit_rad, (lim.pitch_min_rad, lim.pitch_max_rad), lim.trim_throttle, f.loops,
            self.st.m.step_s, f.turn_eff, lim.trim_airspeed_mps, SPEED_KP if f.air is None else SPEED_KP_MOVING)
        send_heading = bool(f.heading.any()) and now >= f.next_heading_t
        if send_heading:
            f.next_heading_t = now + HEADING_PERIOD_S
            hdg, accel = heading_setpoints(rates.total_rps, snap.yaw_rate, snap.airspeed, snap.psi, f.heading_loops,
                                           HEADING_PERIOD_S, turn_efficiency=f.turn_eff)
        self.handover.stop_keepalive()  # the hold stream hands over to the real setpoints
        assert f.life is not None
        # held, as every send of the tick is (fly); lost: its own failsafe has it; a returning one
        # is not taken back
        flown = f.owned[f.life.plan.active[f.owned]]
        due = f.setpoints_due(flown[~f.heading[flown]], now)
        if len(due):
            send_attitudes(self.st.router, [f.vs[k] for k in due], bank[due], pitch[due], thrust[due], int(now * 1000))
        if send_heading:
            for k in flown[f.heading[flown]]:
                f.vs[k].send_heading(float(hdg[k]), float(accel[k]))
        # the heading profile sends no bank: its vehicles are never on our roll limit
        return bank, np.where(f.heading, False, saturated)

    def _reports(self, f: Flight, now: float) -> tuple[np.ndarray, ...]:
        """Each vehicle's last report in the local frame, its course, and its age (not moved on),
        from the rows its vehicles keep (every one has a position: preflight waited for it)."""
        rows = f.reports.copy()   # one copy: the I/O thread writes each vehicle's row as its reports come
        t, lat, lon, ve, vn, heading_deg, alt, airspeed, yaw_rate = rows.T
        age = np.maximum(0.0, now - t)
        x, y = self.st.frame.to_local(lat, lon)
        speed = np.hypot(ve, vn)
        psi = np.where(speed > 1.0, np.arctan2(ve, vn), np.radians(heading_deg))
        airspeed = np.where(np.isnan(airspeed), speed, airspeed)
        return x, y, psi, age, alt, airspeed, yaw_rate, speed

