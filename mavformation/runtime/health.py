"""Health: whether the target, the links and the vehicles can still be flown by, judged each
tick. What it finds is the verdict's problems: a target lost, a vehicle lost (no heartbeat,
or no position believed) or taken by a pilot. The mission flies on with the rest; only the
last target lost, or every commanded vehicle gone, ends the run."""
from __future__ import annotations

import math

import numpy as np

from ..mav.vehicle import Vehicle
from .errors import TargetLost
from .flight import Seen
from .station import HEARTBEAT_TIMEOUT_S, Station

POSITION_TIMEOUT_S = 3.0    # vehicle seconds without a believed position: the vehicle is lost too
TARGET_STALE_WARN_S = 2.0   # no target report for this long: say the estimate is being held


class Health:
    """Who is lost, taken or silent, and since when (mission time)."""

    def __init__(self, station: Station):
        self.st = station
        self.lost_at_s: dict[int, float] = {}  # vehicle -> mission time its heartbeat was lost
        self.target_lost_at_s: float | None = None
        self.targets_lost: dict[str, float] = {}  # several targets: name -> mission time it was lost
        self.targets_newly_lost: list[int] = []  # lost this tick, their groups' rule not applied yet
        self._heard_again: set[int] = set()
        self._target_stale_warned: set[int] = set()  # targets said to be silent (indices)
        self.taken: dict[int, tuple[float, str]] = {}  # vehicle -> (mission time, mode) it left our mode for
        self._in_control_seen: set[int] = set()  # seen in the control mode since the flight began

    def flown(self, sysid: int) -> bool:
        """Whether this process still flies the vehicle (0: any vehicle), neither lost nor taken."""
        flying = self.st.own - set(self.lost_at_s)
        return bool(flying) if sysid == 0 else sysid in flying

    # ----- the target ------------------------------------------------------------
    def check_target(self, now: float, t0: float) -> None:
        """Warn when a target's reports stop. Past its ``lost_after_s``: with one target (or the
        last one) end the run (the safe action); with several, its group follows its rule."""
        st = self.st
        for j, (target, feed) in enumerate(zip(st.m.all_targets, st.targets)):
            if target.name in self.targets_lost:
                continue
            last = feed.last_report_s
            silent = now - last if last is not None else float("inf")
            if silent < TARGET_STALE_WARN_S:
                if j in self._target_stale_warned:
                    st.log(f"target sysid {feed.sysid}: reporting again at {now - t0:.1f} s")
                self._target_stale_warned.discard(j)
                continue
            if j not in self._target_stale_warned:
                self._target_stale_warned.add(j)
                then = (f"every vehicle goes to {st.opt.exit_mode}" if len(st.targets) == 1 else
                        f"its group {'joins the nearest other target' if target.on_lost == 'join' else 'circles its last estimate'}")
                st.warn(f"target sysid {feed.sysid}: no report for {silent:.1f} s at {now - t0:.1f} s: "
                        f"flying on its estimate (extrapolated); at {target.lost_after_s:g} s without one {then}")
            if silent >= target.lost_after_s:
                self._target_lost(j, silent, now - t0)

    def _target_lost(self, j: int, silent_s: float, t_s: float) -> None:
        st = self.st
        target, feed = st.m.all_targets[j], st.targets[j]
        self.targets_lost[target.name] = round(t_s, 2)
        if len(self.targets_lost) < len(st.targets):
            self.targets_newly_lost.append(j)
            return
        self.target_lost_at_s = round(t_s, 2)
        every = "" if len(st.targets) == 1 else "the last target: "
        raise TargetLost(f"{every}target sysid {feed.sysid}: no report for {silent_s:.1f} s "
                         f"(target.lost_after_s {target.lost_after_s:g}); every vehicle to {st.opt.exit_mode}")

    # ----- the links ---------------------------------------------------------------
    def _lost_because(self, vs: list[Vehicle], now: float) -> dict[int, str]:
        """Why each vehicle (by index) that can no longer be flown cannot: no heartbeat, or no
        position believed.

        A vehicle this process commands is lost after 3 s: it cannot be steered on a guess. A
        neighbour flown by its own companion is predicted for ``predict_neighbours_s`` first.
        """
        timeout_s = np.array([HEARTBEAT_TIMEOUT_S if v.sysid in self.st.own else
                              max(HEARTBEAT_TIMEOUT_S, self.st.m.predict_neighbours_s) for v in vs])
        heard = self.st.heard_all(vs, timeout_s)
        # heard, but every position refused (forged, replayed) or none sent: flying it on an
        # old position would steer it by a guess
        position_age_s = now - np.array([math.nan if v.position is None else v.position.t_s for v in vs])
        stale = position_age_s > np.maximum(POSITION_TIMEOUT_S, timeout_s)
        return {int(k): f"nothing heard for {timeout_s[k]:g} s" if not heard[k]
                else f"no position believed for {position_age_s[k]:.1f} s" for k in np.nonzero(~heard | stale)[0]}

    def check_links(self, vs: list[Vehicle], now: float, t_s: float) -> bool:
        """Count vehicles lost after a heartbeat timeout; True if one was lost just now.

        The mission flies on with the rest. Only when every vehicle this process
        commands is lost does the run end.
        """
        st = self.st
        newly: list[int] = []
        for k, why in self._lost_because(vs, now).items():
            v = vs[k]
            if v.sysid not in self.lost_at_s:
                newly.append(v.sysid)
                self.lost_at_s[v.sysid] = t_s
                st.warn(f"vehicle {v.sysid}: {why}: lost at {t_s:.1f} s; the formation re-forms without it, "
                        "its own failsafe has it")
        self._say_heard_again()
        if st.own <= set(self.lost_at_s) and self.taken:
            raise RuntimeError(f"vehicle(s) {sorted(st.own)}: none left to command (taken by a pilot: "
                               f"{sorted(self.taken)}; lost: {sorted(set(self.lost_at_s) - set(self.taken))})")
        if st.own <= set(self.lost_at_s):
            raise RuntimeError(f"vehicle(s) {sorted(st.own)}: all lost "
                               f"(nothing heard, or no position believed, for {HEARTBEAT_TIMEOUT_S:g} s)")
        return bool(newly)

    def _say_heard_again(self) -> None:
        """A lost vehicle heard again is said once, and left out of the formation."""
        st = self.st
        for vid in list(self.lost_at_s):
            v = st.vehicles[vid]
            if st.heard(v) and vid not in self._heard_again and vid not in self.taken:
                self._heard_again.add(vid)
                then = (f" (it is handed back to {st.opt.exit_mode} at the end if still in {v.mode_name})"
                        if v.in_control_mode() else "")
                st.log(f"vehicle {vid}: heard again in {v.mode_name}; not taken back into the formation{then}")

    def check_taken(self, vs: list[Vehicle], t_s: float) -> bool:
        """A commanded vehicle whose heartbeat left the control mode (a pilot on another ground
        station switched it, or its own failsafe did) is no longer commanded; True if one left just now.

        ArduPlane's heartbeat shows a mode change at once (Plane::set_mode() sends one). Only a
        vehicle seen in the control mode since the flight began counts: a heartbeat sent before
        engage and read after it is not a pilot. It is counted lost from then on (the plan drops
        it, the verdict counts it), and at the end left as it is.
        """
        newly = False
        for v in vs:
            vid = v.sysid
            if vid not in self.st.own or vid in self.lost_at_s:
                continue
            if v.in_control_mode():
                self._in_control_seen.add(vid)
            elif vid in self._in_control_seen:
                newly = True
                self.taken[vid] = (t_s, v.mode_name)
                self.lost_at_s[vid] = t_s
                self.st.warn(f"vehicle {vid}: left {self.st.driver(vid).control_mode} for {v.mode_name} at {t_s:.1f} s "
                             "(another ground station or its failsafe): no longer commanded; the formation "
                             "re-forms without it")
        return newly

    # ----- what is said ---------------------------------------------------------------
    def mode_label(self, v: Vehicle) -> str:
        """A vehicle's mode as the live view and the map show it: LOST (mode) or TAKEN (mode)
        once it is out of the formation."""
        if v.sysid not in self.lost_at_s:
            return v.mode_name
        return f"{'TAKEN' if v.sysid in self.taken else 'LOST'} ({v.mode_name})"

    def say_seen(self, vid: int, state: Seen, age_s: float, t_s: float) -> None:
        """A vehicle's reports resumed, stopped and it is predicted, or it dropped out."""
        st = self.st
        if state == Seen.REPORTED:
            st.log(f"vehicle {vid}: position reported again at {t_s:.1f} s")
        elif state == Seen.PREDICTED:
            st.warn(f"vehicle {vid}: no position for {age_s:.1f} s at {t_s:.1f} s: its neighbours fly on "
                    f"a prediction of it (flown on by (5)) for up to {st.m.predict_neighbours_s:g} s")
        else:
            st.warn(f"vehicle {vid}: position {age_s:.1f} s old at {t_s:.1f} s: drops out of its "
                    "neighbours' formation terms")
