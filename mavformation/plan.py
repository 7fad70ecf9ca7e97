"""Who seeks whom, with which law: a mission's layers compiled to index arrays.

A topology is a set of directed links (seeker -> sought, the sought agent ahead
in the direction of travel). Links of one law family share one vectorised
evaluation in :mod:`mavformation.step`, whatever layer they come from, so a
two-layer hierarchy costs no more than a flat formation.

Member lists are written front to back: each member seeks the one listed before
it; a chain's first member (its head, or a subgroup's leader) seeks no one, and
in a cyclic pursuit or ring the first member closes the loop on the last.
With ``order: angular`` the list is re-sorted from the vehicles' places around
the target when the formation engages: cyclic pursuit keeps the winding number
of its starting order (CONVENTIONS.md trap 3), so the order must follow the
vehicles, not the file.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable, Literal

import numpy as np

from .chain_angle import intended_angle_for_beta0
from .laws.formation import (beta0_from_distance_rad, cyclic_cos_beta0)
from .laws.geometry import TWO_PI, compass_bearing_rad
from .laws.safety import altitude_bands
from .mission import BALANCED_LAWS, Avoidance, LawName, Layer, Mission, Tracking
from .model import max_yaw_rate_rps


class FamilyKind(str, Enum):
    """The per-link formulas; a plan's own (never read from a file), so an Enum."""
    COSINE = "cosine"      # (7), (13)-(15), (17)
    DISTANCE = "distance"  # (6), (16)
    PHASE = "phase"        # not in the paper: on the angle at the target


# how a link is judged: by its angle at the target, its distance, or not at all (all-to-all pairs)
LinkCheck = Literal["angle", "distance", "none"]


@dataclass(frozen=True)
class LinkFamily:
    """Links evaluated by one per-link formula (see :mod:`mavformation.laws.formation`).

    ``setpoint`` is cos(beta0) for COSINE, d_s in metres for DISTANCE and the
    separation angle phi_s in radians for PHASE; ``gain`` is kappa or k_v.
    """
    kind: FamilyKind
    seeker: np.ndarray
    sought: np.ndarray
    virtual: np.ndarray
    gain: np.ndarray
    setpoint: np.ndarray
    cv: np.ndarray
    virtual_scale: np.ndarray | None  # eq. (11) rho_i / rho_j where virtual, else 1; None: no virtual link


@dataclass(frozen=True)
class AllToAllGroup:
    """An all-to-all layer (13), evaluated densely rather than as n (n - 1) links."""
    members: np.ndarray
    kappa: float
    virtual: bool


REPORTED_ALL_TO_ALL_MAX = 16  # larger all-to-all layers report their shape, not every pair


@dataclass(frozen=True)
class Link:
    """One formation link for reports and checks (ids, not indices)."""
    layer: str
    law: LawName
    seeker_id: int
    sought_id: int
    check: LinkCheck
    intended_angle_deg: float | None
    intended_distance_m: float | None


@dataclass(frozen=True)
class BalancedCheck:
    """Members of a balanced layer: their gaps around the target should be 360/n."""
    layer: str
    members: np.ndarray


@dataclass(frozen=True)
class Plan:
    ids: tuple[int, ...]
    orbit_m: np.ndarray
    airspeed_mps: np.ndarray
    max_yaw_rate_rps: np.ndarray
    k1: float
    k2: float
    families: tuple[LinkFamily, ...]
    all_to_all: tuple[AllToAllGroup, ...]
    links: tuple[Link, ...]
    link_seeker: np.ndarray
    link_sought: np.ndarray
    balanced: tuple[BalancedCheck, ...]
    avoidance: Avoidance
    layer_orders: dict[str, tuple[int, ...]]
    active: np.ndarray  # per agent: flying in this plan (False: lost, left out of every link and check)
    band: np.ndarray    # per agent: altitude band (laws/safety.py); pairs in different bands never conflict
    target_of: np.ndarray  # per agent: the target it tracks (an index into Mission.all_targets)
    tracking: Tracking = Tracking()  # the range law, and how the formation acts on airspeed
    # per agent, the airspeeds the standoff law may command (both the nominal where there is no band)
    airspeed_lo_mps: np.ndarray | None = None
    airspeed_hi_mps: np.ndarray | None = None
    # per agent, the phase channel's integral (tracking.phase_trim_s; lifecycle.PhaseTrim): flown,
    # not planned, so the formation's life puts it in each tick
    phase_trim_rps: np.ndarray | None = None

    @property
    def airspeed_band_mps(self) -> tuple[np.ndarray, np.ndarray]:
        """Per agent, (lowest, highest) airspeed the standoff law may command: the nominal where
        there is no band."""
        lo = self.airspeed_mps if self.airspeed_lo_mps is None else self.airspeed_lo_mps
        hi = self.airspeed_mps if self.airspeed_hi_mps is None else self.airspeed_hi_mps
        return lo, hi

    def inside_band(self, airspeed_mps: np.ndarray) -> np.ndarray:
        """Per agent, whether an airspeed command is off both edges of its band: free to move
        either way (on an edge it is the band's, not the law's)."""
        lo, hi = self.airspeed_band_mps
        inside: np.ndarray = (airspeed_mps > lo + 1e-6) & (airspeed_mps < hi - 1e-6)
        return inside

    @property
    def turn_accel_mps2(self) -> np.ndarray:
        """The lateral acceleration of a turn at the roll limit: the yaw-rate limit is this / V."""
        accel: np.ndarray = self.max_yaw_rate_rps * self.airspeed_mps
        return accel

    @property
    def n(self) -> int:
        return len(self.ids)


def resolve_order(layer: Layer, bearing_by_id: dict[int, float], head_is_leader: bool) -> tuple[int, ...]:
    """Members front to back, following their angular order when asked to.

    Vehicles orbit clockwise, so the one ahead has the larger compass bearing.
    A chain not led from another layer is opened at the widest gap, its head the
    member with nothing close ahead; a subgroup keeps its leader as head.
    """
    members = layer.members
    if layer.order == "listed":
        return members
    if layer.law in BALANCED_LAWS:
        return tuple(sorted(members, key=lambda m: -bearing_by_id[m]))
    if head_is_leader:
        head = members[0]
        behind = lambda m: (bearing_by_id[head] - bearing_by_id[m]) % TWO_PI
        return (head,) + tuple(sorted(members[1:], key=behind))
    ring = sorted(members, key=lambda m: -bearing_by_id[m])
    gaps = [(bearing_by_id[ring[k - 1]] - bearing_by_id[ring[k]]) % TWO_PI for k in range(len(ring))]
    start = int(np.argmax(gaps))
    return tuple(ring[start:] + ring[:start])


@functools.lru_cache(maxsize=4096)   # a pure function of three floats; a layer's links share theirs
def _chord_m(angle_rad: float, r1: float, r2: float) -> float:
    return math.sqrt(max(r1 * r1 + r2 * r2 - 2 * r1 * r2 * np.cos(angle_rad), 0.0))  # sqrt: IEEE's, numpy's too


def surviving_layers(layers: tuple[Layer, ...], without: frozenset[int]) -> tuple[Layer, ...]:
    """The layers with the vehicles in ``without`` taken out; a layer left with one member goes.

    A lost subgroup leader takes its subgroup's head with it: the next member
    becomes the head of a chain of its own, no longer led from the leaders' layer.
    """
    if not without:
        return layers
    out = []
    for layer in layers:
        members = tuple(m for m in layer.members if m not in without)
        if len(members) >= 2:
            out.append(replace(layer, members=members))
    return tuple(out)


def make_plan(mission: Mission, x_m: np.ndarray, y_m: np.ndarray,
              target_x_m: float | np.ndarray, target_y_m: float | np.ndarray,
              without: frozenset[int] = frozenset(), target_of: tuple[int, ...] | None = None) -> Plan:
    """Compile the mission's layers for vehicles at (x_m, y_m) as the formation engages.

    Vehicles in ``without`` (lost) keep their place in the arrays but are in no
    link, layer or check: the others re-form among themselves. The target position is
    each vehicle's own (an array) when there are several; ``target_of`` overrides which
    target each vehicle tracks (a lost target's group joining another), else the layers say.
    """
    ids = mission.vehicle_ids
    layers = surviving_layers(mission.layers, frozenset(without))
    index = {vid: k for k, vid in enumerate(ids)}
    orbit = np.array([v.orbit_m for v in mission.vehicles])
    airspeed = np.array([v.airspeed_mps for v in mission.vehicles])
    roll = np.radians([v.roll_limit_deg for v in mission.vehicles])
    # an airframe that turns at e of the coordinated rate reaches only e of it at the roll limit
    turn_eff = np.array([v.airframe.turn_efficiency for v in mission.vehicles])
    bearings = compass_bearing_rad(target_x_m, target_y_m, x_m, y_m)
    bearing_by_id = {vid: float(bearings[index[vid]]) for vid in ids}

    c = _Compiler(index, orbit)
    for li, layer in enumerate(layers):
        head_is_leader = any(layer.members[0] in other.members
                             for other in layers[:li] + layers[li + 1:])
        members = resolve_order(layer, bearing_by_id, head_is_leader)
        c.orders[layer.name] = members
        if layer.law in BALANCED_LAWS:
            c.balanced.append(BalancedCheck(layer.name, np.array([index[m] for m in members])))
        _LAYER_COMPILERS[layer.law](c, layer, members)
    links = tuple(c.links)
    return Plan(ids, orbit, airspeed, turn_eff * max_yaw_rate_rps(airspeed, roll),
                mission.gains.k1, mission.gains.k2, c.families(), tuple(c.groups), links,
                np.array([index[l.seeker_id] for l in links], dtype=np.intp),
                np.array([index[l.sought_id] for l in links], dtype=np.intp),
                tuple(c.balanced), mission.avoidance, c.orders,
                np.array([vid not in without for vid in ids], dtype=bool),
                altitude_bands(np.array([v.altitude_m for v in mission.vehicles]),
                               mission.avoidance.vertical_separation_m),
                np.array(mission.target_of() if target_of is None else target_of, dtype=np.intp),
                mission.tracking,
                np.array([v.slowest_mps for v in mission.vehicles]),
                np.array([v.fastest_mps for v in mission.vehicles]))


# one link's row of its family: seeker, sought (indices), virtual, gain, set-point, cv
_Row = tuple[int, int, bool, float, float, float]


class _Compiler:
    """What :func:`make_plan` gathers layer by layer: link rows by family, report links, checks."""

    def __init__(self, index: dict[int, int], orbit: np.ndarray):
        self.index, self.orbit = index, orbit
        self._orbit_of = dict(zip(index, orbit.tolist()))  # floats by id: a link reads four of them
        # one list per family, in the Enum's order: the order step() sums them in
        self.rows: dict[FamilyKind, list[_Row]] = {kind: [] for kind in FamilyKind}
        self.links: list[Link] = []
        self.balanced: list[BalancedCheck] = []
        self.groups: list[AllToAllGroup] = []
        self.orders: dict[str, tuple[int, ...]] = {}

    def orbits(self, seeker: int, sought: int) -> tuple[float, float]:
        return self._orbit_of[seeker], self._orbit_of[sought]

    def virtual(self, layer: Layer, seeker: int, sought: int) -> bool:
        """Eq. (11): the seeker steers on the sought agent projected onto its own orbit."""
        ri, rj = self.orbits(seeker, sought)
        return bool(layer.virtual_agents and ri != rj)

    def add(self, layer: Layer, seeker: int, sought: int, kind: FamilyKind, gain: float, setpoint: float,
            check: LinkCheck, angle_rad: float, distance_m: float) -> None:
        """One link: its row for the control step and its entry for the report."""
        self.rows[kind].append((self.index[seeker], self.index[sought], self.virtual(layer, seeker, sought),
                                gain, setpoint, layer.cv))
        self.links.append(Link(layer.name, layer.law, seeker, sought, check,
                               float(np.degrees(angle_rad)), distance_m))

    def add_angle_link(self, layer: Layer, seeker: int, sought: int, cos_beta0: float, angle_rad: float) -> None:
        """A link held at a separation angle: by (7) on cos(beta0), or by its phase variant."""
        ri, rj = self.orbits(seeker, sought)
        if layer.variant == "phase":
            kind, setpoint = FamilyKind.PHASE, angle_rad
        else:
            kind, setpoint = FamilyKind.COSINE, cos_beta0
        self.add(layer, seeker, sought, kind, layer.kappa, setpoint, "angle", angle_rad, _chord_m(angle_rad, ri, rj))

    def families(self) -> tuple[LinkFamily, ...]:
        return tuple(_family(kind, rows, self.orbit) for kind, rows in self.rows.items() if rows)


def _family(kind: FamilyKind, rows: list[_Row], orbit: np.ndarray) -> LinkFamily:
    """One family's rows as the index and parameter arrays step() evaluates at once."""
    seeker = np.array([r[0] for r in rows], dtype=np.intp)
    sought = np.array([r[1] for r in rows], dtype=np.intp)
    virtual = np.array([r[2] for r in rows], dtype=bool)
    scale = np.where(virtual, orbit[seeker] / orbit[sought], 1.0) if virtual.any() else None
    return LinkFamily(kind, seeker, sought, virtual, np.array([r[3] for r in rows], float),
                      np.array([r[4] for r in rows], float), np.array([r[5] for r in rows], float), scale)


def _all_to_all_layer(c: _Compiler, layer: Layer, members: tuple[int, ...]) -> None:
    """(13): one dense group; its pairs listed for the report only, and only for small layers."""
    idx = np.array([c.index[m] for m in members])
    c.groups.append(AllToAllGroup(idx, layer.kappa, bool(layer.virtual_agents and np.ptp(c.orbit[idx]) > 0)))
    if len(members) <= REPORTED_ALL_TO_ALL_MAX:
        c.links.extend(Link(layer.name, layer.law, a, b, "none", None, None)
                       for a in members for b in members if a != b)


def _ring_layer(c: _Compiler, layer: Layer, members: tuple[int, ...]) -> None:
    """(14): each member seeks both ring neighbours, cos(beta0) = 0."""
    n = len(members)
    for k, m in enumerate(members):
        _balanced_link(c, layer, members, m, members[k - 1], 0.0)
        _balanced_link(c, layer, members, m, members[(k + 1) % n], 0.0)


def _cyclic_layer(c: _Compiler, layer: Layer, members: tuple[int, ...]) -> None:
    """(15): each member seeks the one ahead, the first closing the loop on the last."""
    for k, m in enumerate(members):
        _balanced_link(c, layer, members, m, members[k - 1], cyclic_cos_beta0(len(members)))


def _balanced_link(c: _Compiler, layer: Layer, members: tuple[int, ...], seeker: int, sought: int,
                   cos_beta0: float) -> None:
    """A balanced layer's link: intended 360/n to the member ahead, 360 - 360/n to the one behind."""
    n = len(members)
    ahead = members.index(sought) == (members.index(seeker) - 1) % n
    c.add_angle_link(layer, seeker, sought, cos_beta0, TWO_PI / n if ahead else TWO_PI - TWO_PI / n)


def _chain_angle_layer(c: _Compiler, layer: Layer, members: tuple[int, ...]) -> None:
    """(7)/(17): each member behind the head holds beta0 on the one ahead of it."""
    set_for: dict[tuple[float, float], tuple[float, float]] = {}  # by orbits: most links share theirs
    for k in range(1, len(members)):
        seeker, sought = members[k], members[k - 1]
        ri, rj = c.orbits(seeker, sought)
        r_seen = ri if c.virtual(layer, seeker, sought) else rj  # the orbit of what the seeker steers on
        if (ri, r_seen) not in set_for:
            beta0 = _chain_beta0_rad(layer, ri)
            set_for[ri, r_seen] = float(np.cos(beta0)), intended_angle_for_beta0(beta0, ri, r_seen)
        c.add_angle_link(layer, seeker, sought, *set_for[ri, r_seen])


def _chain_beta0_rad(layer: Layer, seeker_orbit_m: float) -> float:
    """A chain_angle layer's beta0 from whichever set-point it gives."""
    if layer.separation_deg is not None:
        return float(np.radians(layer.separation_deg) / 2)  # (17): beta0 = phi_s / 2
    if layer.separation_m is not None:
        return float(beta0_from_distance_rad(layer.separation_m, seeker_orbit_m))  # (8)
    if layer.beta0_deg is not None:
        return float(np.radians(layer.beta0_deg))
    raise ValueError(f"layer {layer.name}: chain_angle needs separation_deg, separation_m or beta0_deg")


def _chain_distance_layer(c: _Compiler, layer: Layer, members: tuple[int, ...]) -> None:
    """(6)/(16): each member behind the head holds the distance d_s to the one ahead of it."""
    dist = layer.separation_m
    if dist is None:
        raise ValueError(f"layer {layer.name}: chain_distance needs separation_m")
    for k in range(1, len(members)):
        seeker, sought = members[k], members[k - 1]
        ri, rj = c.orbits(seeker, sought)
        cos_a = (ri**2 + rj**2 - dist**2) / (2 * ri * rj)  # the angle at the target the chord d_s spans
        angle = float(np.arccos(np.clip(cos_a, -1, 1)))
        c.add(layer, seeker, sought, FamilyKind.DISTANCE, layer.kv, dist, "distance", angle, dist)


_LAYER_COMPILERS: dict[LawName, Callable[[_Compiler, Layer, tuple[int, ...]], None]] = {
    "all_to_all": _all_to_all_layer,
    "ring": _ring_layer,
    "cyclic": _cyclic_layer,
    "chain_angle": _chain_angle_layer,
    "chain_distance": _chain_distance_layer,
}
