"""A mission's feasibility checks and warnings: eq. (10) on every vehicle, the target slower
than the vehicles, the wind and target drift against the slowest airspeed and the roll
limit, a beta0 reachable between two orbits, one target per vehicle.

Each check raises :class:`MissionError` on a mission no law can fly, or returns the warnings
of one that is flyable but thin on margin. Imports the typed model, the YAML node (for the
field's path in an error), :mod:`mavformation.chain_angle` and :mod:`mavformation.model`.
"""
from __future__ import annotations

import math

import numpy as np

from ..chain_angle import intended_angle_for_beta0
from ..laws.standoff import common_rate_margin_rps
from ..model import G_MPS2
from .node import _Node
from .spec import (AIRSPEED_MARGIN_MPS, BALANCED_LAWS, Layer, MissionError, Target, Tracking, Vehicle, Wind)


def worst_drift_mps(wind: Wind, targets: tuple[Target, ...]) -> float:
    """The largest drift |w - v_t| the mission can meet: wind (with 3 sd of gusts) plus the fastest target."""
    fastest = max(seg.speed_mps for t in targets for seg in t.segments)
    return wind.speed_mps + 3.0 * wind.gust_sd_mps + fastest


def _check_drift(root: _Node, wind: Wind, targets: tuple[Target, ...], vehicles: tuple[Vehicle, ...],
                 tracking: Tracking) -> list[str]:
    """Feasibility up front: every vehicle's slowest airspeed above the worst drift, and its orbit
    flyable inside its roll limit at the worst ground speed; warnings where the margin is thin."""
    drift = worst_drift_mps(wind, targets)
    warnings: list[str] = []
    for i, v in enumerate(vehicles):
        where = f"vehicles[{i}].airspeed_band_mps" if v.airspeed_band_mps else f"vehicles[{i}].airspeed_mps"
        if drift >= v.slowest_mps:
            raise MissionError(root.source, "wind" if not wind.calm else where,
                               f"wind plus target speed reach {drift:.3g} m/s, not less than vehicle {v.id}'s "
                               f"slowest airspeed {v.slowest_mps:g} m/s: no heading holds an orbit")
        if drift > v.slowest_mps - AIRSPEED_MARGIN_MPS:
            warnings.append(f"vehicle {v.id}: wind plus target speed {drift:.3g} m/s leave less than "
                            f"{AIRSPEED_MARGIN_MPS:g} m/s under its slowest airspeed {v.slowest_mps:g} m/s")
        if drift == 0.0:
            continue
        bank = worst_bank_deg(v, drift, fixed=tracking.law == "paper" or v.airspeed_band_mps is None)
        if bank >= v.roll_limit_deg:
            raise MissionError(root.source, f"vehicles[{i}].roll_limit_deg",
                               f"the {v.orbit_m:g} m orbit needs {bank:.1f} deg of bank at the worst ground speed "
                               f"(drift {drift:.3g} m/s), more than roll_limit_deg {v.roll_limit_deg:g}")
        if bank > v.roll_limit_deg - 5.0:
            warnings.append(f"vehicle {v.id}: the orbit needs {bank:.1f} deg of bank at the worst ground speed, "
                            f"within 5 deg of roll_limit_deg {v.roll_limit_deg:g}")
    return warnings


def ring_room_rps(members: list[Vehicle], drift_mps: float) -> float:
    """The room the members' airspeed bands leave for one rate around the target, evenly spaced
    in a ring at ``drift_mps`` (laws.standoff.common_rate_margin_rps); under 0: none at some bearing."""
    offsets = 2.0 * np.pi * np.arange(len(members)) / len(members)
    return common_rate_margin_rps(drift_mps, offsets, np.array([v.orbit_m for v in members]),
                                  np.array([v.slowest_mps for v in members]),
                                  np.array([v.fastest_mps for v in members]))


def _check_ring_room(layers: tuple[Layer, ...], vehicles: tuple[Vehicle, ...], wind: Wind,
                     targets: tuple[Target, ...], tracking: Tracking) -> list[str]:
    """A balanced ring flown by airspeed: a warning where, at the worst drift, some bearing of the
    ring leaves no rate around the target inside every member's band (F3 up front): its spacing
    must ripple there, whatever the law does (:func:`ring_room_rps`)."""
    drift = worst_drift_mps(wind, targets)
    if tracking.law != "standoff" or drift == 0.0:
        return []
    by_id = {v.id: v for v in vehicles}
    warnings: list[str] = []
    for k, layer in enumerate(layers):
        members = [by_id[i] for i in layer.members if i in by_id]
        if layer.law not in BALANCED_LAWS or len(members) < 2 or any(v.airspeed_band_mps is None for v in members):
            continue
        if ring_room_rps(members, drift) < 0.0:
            warnings.append(f"formation.layers[{k}] ({layer.name}): at {drift:.3g} m/s of wind plus target speed "
                            f"no rate around the target is inside every member's airspeed band at some bearing "
                            f"of the ring; its spacing will ripple there (docs/wind.md)")
    return warnings


def _check_band_flown(vehicles: tuple[Vehicle, ...], tracking: Tracking) -> list[str]:
    """The standoff law moves the airspeed only through the attitude profile's thrust: a vehicle on
    the heading profile holds its autopilot's own airspeed, so its band is not flown."""
    if tracking.law != "standoff":
        return []
    return [f"vehicle {v.id}: profile heading leaves the airspeed to the autopilot, so its airspeed band "
            f"is not flown and its spacing ripples as at a fixed airspeed (docs/wind.md)"
            for v in vehicles if v.profile == "heading" and v.airspeed_band_mps is not None]


def worst_bank_deg(v: Vehicle, drift_mps: float, fixed: bool) -> float:
    """The steepest bank a circle of ``v.orbit_m`` about the target needs in a drift of ``drift_mps``.

    On the circle the relative velocity s n must equal V e(psi) + d, and the heading turns at
    psi' = s^2 (s - d.n) / (rho V^2) (the field's turn, WIND.md); the bank is atan(V psi' / (g eff)).
    ``fixed``: airspeed held (s varies with the drift); else s held at V_nominal with V from the band.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, 361)
    along = drift_mps * np.cos(angles)  # d.n over every direction of the circle
    across2 = drift_mps ** 2 - along ** 2
    if fixed:
        airspeed = np.full_like(angles, v.airspeed_mps)
        s = along + np.sqrt(np.maximum(airspeed ** 2 - across2, 0.0))
    else:
        s = np.full_like(angles, v.airspeed_mps)
        lo, hi = v.airspeed_band_mps or (v.airspeed_mps, v.airspeed_mps)
        airspeed = np.clip(np.sqrt(s ** 2 - 2 * s * along + drift_mps ** 2), lo, hi)
        s = along + np.sqrt(np.maximum(airspeed ** 2 - across2, 0.0))
    turn = s ** 2 * (s - along) / (v.orbit_m * airspeed ** 2)
    return float(np.degrees(np.arctan(airspeed * turn / (G_MPS2 * v.airframe.turn_efficiency))).max())


def _check_target_slower(source: str, path: str, target: Target, vehicles: tuple[Vehicle, ...]) -> None:
    """The laws assume V >> Vt: every segment slower than the slowest vehicle."""
    slowest = min(vehicles, key=lambda v: v.airspeed_mps)
    for i, seg in enumerate(target.segments):
        if seg.speed_mps >= slowest.airspeed_mps:
            raise MissionError(source, f"{path}.motion[{i}].speed_mps",
                               f"{seg.speed_mps:g} m/s: the target must be slower than every vehicle "
                               f"(vehicle {slowest.id} flies {slowest.airspeed_mps:g} m/s; the laws assume V >> Vt)")


def _check_orbit_rates(root: _Node, vehicles: list[Vehicle], orbit_rate: float | None) -> None:
    """Eq. (10): every vehicle at the same V/rho (and at orbit_rate_rps, if given)."""
    rates = [v.airspeed_mps / v.orbit_m for v in vehicles]
    for i, (v, rate) in enumerate(zip(vehicles, rates)):
        if abs(rate - rates[0]) > 1e-6 * rates[0]:
            raise MissionError(root.source, f"vehicles[{i}].airspeed_mps",
                               f"breaks eq. (10) V_i/rho_i = V_j/rho_j: {v.airspeed_mps:g}/{v.orbit_m:g} = "
                               f"{rate:.4f} rad/s but vehicle {vehicles[0].id} has {rates[0]:.4f} rad/s "
                               f"(use {rates[0] * v.orbit_m:.4g} m/s, or omit airspeeds and set orbit_rate_rps)")
    if orbit_rate is not None and abs(rates[0] - orbit_rate) > 1e-6 * orbit_rate:
        raise root.error("orbit_rate_rps", f"is {orbit_rate:g} but the vehicles' V/rho is {rates[0]:.4f}")


def _check_one_target(ln: _Node, layer: Layer, tracks: dict[int, tuple[int, str]], targets: tuple[str, ...]) -> None:
    """A vehicle tracks one target: every layer it is in names the same one."""
    ln.used.add("target")
    for m in layer.members:
        k, where = tracks.setdefault(m, (layer.target, layer.name))
        if k != layer.target:
            raise ln.error("target", f"vehicle {m} tracks {targets[k]} in layer '{where}'; a vehicle tracks "
                           "one target, so its layers must name the same one")


def _check_beta0_reachable(ln: _Node, beta0_deg: float, orbits: list[float]) -> None:
    """Without virtual agents a seeker on another orbit sees its leader at beta0 only for some
    beta0: every pair of orbits the chain may link must have a separation angle for it."""
    for a in orbits:
        for b in orbits:
            if a == b:
                continue
            try:
                intended_angle_for_beta0(math.radians(beta0_deg), a, b)
            except ValueError:
                raise ln.error("beta0_deg", f"{beta0_deg:g} deg cannot be held between the {a:g} m and {b:g} m "
                               "orbits without virtual agents; set virtual_agents: true or another "
                               "beta0_deg") from None


def _check_phase_rates(node: _Node, vehicles: list[Vehicle]) -> None:
    """Eq. (10) in a phase: its orbits keep every vehicle's V/rho equal (airspeeds do not change)."""
    rates = [v.airspeed_mps / v.orbit_m for v in vehicles]
    for v, rate in zip(vehicles, rates):
        if abs(rate - rates[0]) > 1e-6 * rates[0]:
            raise node.error(f"orbits_m.{v.id}", f"breaks eq. (10): V/rho {v.airspeed_mps:g}/{v.orbit_m:g} = "
                             f"{rate:.4f} rad/s but vehicle {vehicles[0].id} has {rates[0]:.4f} rad/s (airspeeds "
                             f"stay; use {v.airspeed_mps / rates[0]:.4g} m)")


def _check_system_ids(vehicles: tuple[Vehicle, ...], links: dict[int, str]) -> list[str]:
    """What `run` would refuse of the vehicles' MAVLink ids: a system id past one byte, two of one
    id on one of the mission's own links (docs/networks.md). Simulate flies them all."""
    out = []
    past = [v.id for v in vehicles if v.system_id > 254]
    if past:
        shown = ", ".join(map(str, past[:5])) + (f" and {len(past) - 5} more" if len(past) > 5 else "")
        out.append(f"vehicle(s) {shown}: system id past MAVLink's 1..254; `run` needs a sysid for each")
    seen: dict[tuple[str, int], int] = {}
    for v in vehicles:
        if v.id in links:
            other = seen.setdefault((links[v.id], v.system_id), v.id)
            if other != v.id:
                out.append(f"vehicles {other} and {v.id} both fly as system id {v.system_id} on "
                           f"{links[v.id]}; `run` refuses two of one id on a link")
    return out
