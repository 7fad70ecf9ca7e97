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

from dataclasses import dataclass, replace
from enum import Enum
from functools import lru_cache
from typing import Literal

import numpy as np

from .laws.formation import (beta0_from_distance_rad, cyclic_cos_beta0)
from .laws.geometry import TWO_PI, compass_bearing_rad
from .mission import BALANCED_LAWS, Avoidance, LawName, Layer, Mission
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
    layer_orders: dict
    active: np.ndarray  # per agent: flying in this plan (False: lost, left out of every link and check)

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


@lru_cache(maxsize=4096)
def intended_angle_for_beta0(beta0_rad: float, seeker_orbit_m: float, sought_orbit_m: float) -> float:
    """Separation angle at the target where a tangent-flying seeker sees |beta| = beta0.

    The seeker flies its orbit clockwise, the sought agent is phi ahead on its own
    orbit. cos(beta) has two roots over a turn (the two branches of eq. (9), or a
    radial line and its mirror through the target when beta0 = pi/2); the
    intended one is the smaller.
    """
    if seeker_orbit_m == sought_orbit_m:
        return 2.0 * beta0_rad  # one orbit: the tangent-chord angle, eq. (9)
    phi = np.linspace(0.0, TWO_PI, 7201)
    dx = sought_orbit_m * np.sin(phi)
    dy = sought_orbit_m * np.cos(phi) - seeker_orbit_m
    with np.errstate(invalid="ignore"):
        f = np.where(np.hypot(dx, dy) < 1e-9, np.nan, np.cos(np.arctan2(dy, dx)) - np.cos(beta0_rad))
    a, b = f[:-1], f[1:]
    exact = np.nonzero(a == 0.0)[0]
    crossing = np.nonzero(a * b < 0)[0]  # NaN compares false: the singular point is skipped
    candidates = []
    if len(exact):
        candidates.append(float(phi[exact[0]]))
    if len(crossing):
        k = crossing[0]
        candidates.append(float(phi[k] + (phi[k + 1] - phi[k]) * a[k] / (a[k] - b[k])))
    if not candidates:
        raise ValueError(f"no separation angle gives beta0 = {np.degrees(beta0_rad):.1f} deg")
    return min(candidates)


def _chord_m(angle_rad: float, r1: float, r2: float) -> float:
    return float(np.sqrt(max(r1 * r1 + r2 * r2 - 2 * r1 * r2 * np.cos(angle_rad), 0.0)))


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
              target_x_m: float, target_y_m: float, without: frozenset[int] = frozenset()) -> Plan:
    """Compile the mission's layers for vehicles at (x_m, y_m) as the formation engages.

    Vehicles in ``without`` (lost) keep their place in the arrays but are in no
    link, layer or check: the others re-form among themselves.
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

    rows: dict[FamilyKind, list[tuple]] = {FamilyKind.COSINE: [], FamilyKind.DISTANCE: [], FamilyKind.PHASE: []}
    links: list[Link] = []
    balanced: list[BalancedCheck] = []
    groups: list[AllToAllGroup] = []
    orders: dict[str, tuple[int, ...]] = {}
    for li, layer in enumerate(layers):
        head_is_leader = any(layer.members[0] in other.members
                             for other in layers[:li] + layers[li + 1:])
        members = resolve_order(layer, bearing_by_id, head_is_leader)
        orders[layer.name] = members
        n = len(members)
        if layer.law in BALANCED_LAWS:
            balanced.append(BalancedCheck(layer.name, np.array([index[m] for m in members])))
        pairs: list[tuple[int, int, float | None]] = []  # (seeker, sought, cos_beta0)
        if layer.law == "all_to_all":
            idx = np.array([index[m] for m in members])
            groups.append(AllToAllGroup(idx, layer.kappa,
                                        bool(layer.virtual_agents and np.ptp(orbit[idx]) > 0)))
            if n <= REPORTED_ALL_TO_ALL_MAX:  # pairs for the report only
                for a in members:
                    for b in members:
                        if a != b:
                            links.append(Link(layer.name, layer.law, a, b, "none", None, None))
            continue
        elif layer.law == "ring":
            for k, m in enumerate(members):
                pairs += [(m, members[k - 1], 0.0), (m, members[(k + 1) % n], 0.0)]
        elif layer.law == "cyclic":
            pairs = [(m, members[k - 1], cyclic_cos_beta0(n)) for k, m in enumerate(members)]
        else:
            pairs = [(members[k], members[k - 1], None) for k in range(1, n)]
        for seeker, sought, cos_beta0 in pairs:
            ri, rj = orbit[index[seeker]], orbit[index[sought]]
            virtual = bool(layer.virtual_agents and ri != rj)
            r_seen = ri if virtual else rj  # the orbit of what the seeker steers on
            gain = layer.kappa
            check: LinkCheck = "angle"
            angle, dist = None, None
            if layer.law in ("ring", "cyclic"):
                ahead = members.index(sought) == (members.index(seeker) - 1) % n
                angle = TWO_PI / n if ahead else TWO_PI - TWO_PI / n
            elif layer.law == "chain_distance":
                kind, setpoint, gain, check = FamilyKind.DISTANCE, layer.separation_m, layer.kv, "distance"
                dist = layer.separation_m
                cos_a = (ri**2 + rj**2 - dist**2) / (2 * ri * rj)
                angle = float(np.arccos(np.clip(cos_a, -1, 1)))
            else:
                if layer.separation_deg is not None:
                    beta0 = np.radians(layer.separation_deg) / 2  # (17): beta0 = phi_s / 2
                elif layer.separation_m is not None:
                    beta0 = float(beta0_from_distance_rad(layer.separation_m, ri))  # (8)
                else:
                    beta0 = np.radians(layer.beta0_deg)
                angle = intended_angle_for_beta0(beta0, ri, r_seen)
                cos_beta0 = float(np.cos(beta0))
            if angle is not None and dist is None:
                dist = _chord_m(angle, ri, rj)
            if layer.law != "chain_distance":
                if layer.variant == "phase":
                    kind, setpoint = FamilyKind.PHASE, angle
                else:
                    kind, setpoint = FamilyKind.COSINE, cos_beta0
            rows[kind].append((index[seeker], index[sought], virtual, gain, setpoint, layer.cv))
            links.append(Link(layer.name, layer.law, seeker, sought, check,
                              None if angle is None else float(np.degrees(angle)), dist))
    families = []
    for kind, r in rows.items():
        if r:
            cols = list(zip(*r))
            seeker, sought = np.array(cols[0], dtype=np.intp), np.array(cols[1], dtype=np.intp)
            virtual = np.array(cols[2], dtype=bool)
            scale = np.where(virtual, orbit[seeker] / orbit[sought], 1.0) if virtual.any() else None
            families.append(LinkFamily(kind, seeker, sought, virtual, np.array(cols[3], float),
                                       np.array(cols[4], float), np.array(cols[5], float), scale))
    return Plan(ids, orbit, airspeed, turn_eff * max_yaw_rate_rps(airspeed, roll),
                mission.gains.k1, mission.gains.k2, tuple(families), tuple(groups), tuple(links),
                np.array([index[l.seeker_id] for l in links], dtype=np.intp),
                np.array([index[l.sought_id] for l in links], dtype=np.intp),
                tuple(balanced), mission.avoidance, orders,
                np.array([vid not in without for vid in ids], dtype=bool))
