"""A mission's formation read from its YAML: the layers (law, members, set-points) and the
phases of a mission that changes formation in flight.

Imports the typed model, the YAML node and the checks.
"""
from __future__ import annotations

import math
from dataclasses import replace

from ..model import G_MPS2
from .checks import _check_beta0_reachable, _check_one_target, _check_phase_rates
from .node import _Node, _finite, _kind, _short
from .spec import (BALANCED_LAWS, CHAIN_LAWS, LAW_NAMES, ORDERS, VARIANTS, Layer, LawName, Order, Phase,
                   PhaseStart, Variant, Vehicle)


def _layers(node: _Node, vehicles: dict[int, Vehicle], targets: tuple[str, ...] = ("target",)) -> tuple[Layer, ...]:
    layers: list[Layer] = []
    seeks_in: dict[int, str] = {}  # vehicle id -> the one layer it seeks others in
    tracks: dict[int, tuple[int, str]] = {}  # vehicle id -> (its target, the layer that says so)
    raw = node.raw("layers", [])
    if not isinstance(raw, list):
        raise node.error("layers", f"expected a list, got {_kind(raw)}")
    for i, item in enumerate(raw):
        path = f"{node.path}.layers[{i}]" if node.path else f"layers[{i}]"
        ln = _Node(node.source, path, item)
        layer = _layer(ln, f"layer{i + 1}", layers, seeks_in, vehicles)
        if ln.has("target"):
            layer = replace(layer, target=_target_index(ln, targets))
        _check_one_target(ln, layer, tracks, targets)
        layers.append(layer)
        ln.done()
    if len({l.name for l in layers}) != len(layers):
        raise node.error("layers", "layer names must be unique")
    node.done()
    return tuple(layers)


def _layer(ln: _Node, default_name: str, earlier: list[Layer], seeks_in: dict[int, str],
           vehicles: dict[int, Vehicle]) -> Layer:
    """One layer, checked against the layers before it (a vehicle seeks in one layer only)."""
    lname = ln.string("name", default_name)
    law = ln.choice("law", LAW_NAMES)
    members = _members(ln, vehicles)
    seekers = members if law in BALANCED_LAWS else members[1:]
    for m in seekers:
        if m in seeks_in:
            raise ln.error(f"members[{members.index(m)}]",
                           f"vehicle {m} already follows layer '{seeks_in[m]}'; a vehicle seeks "
                           "others in one layer only (it may lead a chain in another)")
        seeks_in[m] = lname
    if law == "ring" and len(members) < 3:
        raise ln.error("members", "a ring needs at least three members")
    default_order: Order = "angular"
    if law in CHAIN_LAWS and any(members[0] in l.members for l in earlier):
        default_order = "listed"  # a subgroup keeps its leader at its head
    order = ln.choice("order", ORDERS, default_order)
    variant = ln.choice("variant", VARIANTS, "paper")
    sep_m, sep_deg, beta0_deg = _setpoints(ln, law, variant, seekers, vehicles)
    virtual = ln.boolean("virtual_agents", True)
    if law == "chain_angle" and beta0_deg is not None and not virtual:
        _check_beta0_reachable(ln, beta0_deg, sorted({vehicles[m].orbit_m for m in members}))
    return Layer(lname, law, members, order, virtual, variant,
                 ln.number("kappa", 1.0, lo=0, lo_open=True),
                 ln.number("kv", 1.0, lo=0, lo_open=True),
                 ln.number("cv", 2.0, lo=1, lo_open=True),
                 sep_m, sep_deg, beta0_deg)


def _target_index(ln: _Node, targets: tuple[str, ...]) -> int:
    name = ln.string("target")
    if name not in targets:
        raise ln.error("target", f"{name!r} is not a target (targets: {', '.join(targets)})")
    return targets.index(name)


def _members(ln: _Node, vehicles: dict[int, Vehicle]) -> tuple[int, ...]:
    """At least two distinct vehicle ids, front to back."""
    members_raw = ln.raw("members")
    if not isinstance(members_raw, list) or len(members_raw) < 2:
        raise ln.error("members", f"expected a list of at least two vehicle ids, got {_short(members_raw)}")
    listed: set[int] = set()
    for k, m in enumerate(members_raw):
        if isinstance(m, bool) or not isinstance(m, int) or m not in vehicles:
            raise ln.error(f"members[{k}]", f"{_short(m)} is not a vehicle id "
                           f"(vehicles: {', '.join(map(str, vehicles))})")
        if m in listed:
            raise ln.error(f"members[{k}]", f"vehicle {m} is listed twice")
        listed.add(m)
    return tuple(members_raw)


def _setpoints(ln: _Node, law: LawName, variant: Variant, seekers: tuple[int, ...],
               vehicles: dict[int, Vehicle]) -> tuple[float | None, float | None, float | None]:
    """(separation_m, separation_deg, beta0_deg): the ones this law takes, each in its range."""
    sep_m, sep_deg, beta0_deg = (ln.optional_number(k) for k in ("separation_m", "separation_deg", "beta0_deg"))
    given = [k for k, v in (("separation_m", sep_m), ("separation_deg", sep_deg), ("beta0_deg", beta0_deg))
             if v is not None]
    if law in BALANCED_LAWS and given:
        raise ln.error(given[0], f"law {law} spreads members evenly and takes no set-point")
    if law == "chain_distance" and given != ["separation_m"]:
        raise ln.error("separation_m" if not given else given[0],
                       "law chain_distance takes exactly one set-point, separation_m")
    if law == "chain_angle" and len(given) != 1:
        raise ln.error("separation_deg", "law chain_angle takes exactly one of separation_deg, "
                       f"separation_m, beta0_deg (got {', '.join(given) or 'none'})")
    if variant == "phase" and law != "chain_angle":
        raise ln.error("variant", "variant phase exists for law chain_angle only")
    if sep_m is not None:
        if sep_m <= 0:
            raise ln.error("separation_m", f"expected a distance > 0, got {sep_m:g}")
        if law == "chain_angle":
            for m in seekers:
                if sep_m > 2 * vehicles[m].orbit_m:
                    raise ln.error("separation_m", f"{sep_m:g} m is more than the "
                                   f"diameter of vehicle {m}'s {vehicles[m].orbit_m:g} m orbit (eq. (8))")
    if sep_deg is not None and not 0 < sep_deg < 360:
        raise ln.error("separation_deg", f"expected an angle in (0, 360), got {sep_deg:g}: "
                       "0 would put the seeker on its leader")
    if beta0_deg is not None and not 0 <= beta0_deg <= 180:
        raise ln.error("beta0_deg", f"expected an angle in [0, 180], got {beta0_deg:g}")
    return sep_m, sep_deg, beta0_deg


def _phases(root: _Node, vehicles: dict[int, Vehicle], targets: tuple[str, ...]) -> tuple[Phase, ...]:
    """The ``phases`` list: the first flies from the start, each later one starts when it says."""
    out: list[Phase] = []
    for k, (path, item) in enumerate(root.items("phases")):
        out.append(_phase(_Node(root.source, path, item), k, out, vehicles, targets))
    if len({p.name for p in out}) != len(out):
        raise root.error("phases", "phase names must be unique")
    return tuple(out)


def _phase(node: _Node, k: int, earlier: list[Phase], vehicles: dict[int, Vehicle], targets: tuple[str, ...]) -> Phase:
    name = node.string("name", f"phase{k + 1}")
    transition = node.number("transition_s", 5.0, lo=0)
    start_node = node.optional_child("start")
    if k == 0 and start_node is not None:
        raise node.error("start", "the first phase starts with the mission; only later phases take a start")
    start: PhaseStart = "at"
    at_s, settled_for, timeout = 0.0, 10.0, None
    if k > 0:
        if start_node is None:
            raise node.error("start", "missing; expected {at_s: T} or {settled_for_s: S[, timeout_s: T]}")
        start, at_s, settled_for, timeout = _phase_start(start_node, earlier[-1])
    orbits = _phase_orbits(node, k, vehicles)
    own = {vid: replace(v, orbit_m=dict(orbits).get(vid, v.orbit_m)) for vid, v in vehicles.items()}
    _check_phase_rates(node, list(own.values()))
    layers = _layers(node, own, targets)  # checks (and closes) the node
    return Phase(name, layers, orbits, start, at_s, settled_for, timeout, transition)


def _phase_start(node: _Node, before: Phase) -> tuple[PhaseStart, float, float, float | None]:
    """(start, at_s, settled_for_s, timeout_s) of a later phase's ``start`` block."""
    if node.has("at_s") == node.has("settled_for_s"):
        raise node.error("at_s", "expected exactly one of at_s (a time) or settled_for_s (once the "
                         "phase before has held its tolerances this long)")
    if node.has("at_s"):
        at = node.number("at_s", lo=0, lo_open=True)
        if before.start == "at" and at <= before.at_s:
            raise node.error("at_s", f"expected a time after the phase before starts ({before.at_s:g} s), got {at:g}")
        node.done()
        return "at", at, 10.0, None
    settled_for = node.number("settled_for_s", lo=0, lo_open=True)
    timeout = node.optional_number("timeout_s", lo=0, lo_open=True)
    node.done()
    return "settled", 0.0, settled_for, timeout


def _phase_orbits(node: _Node, k: int, vehicles: dict[int, Vehicle]) -> tuple[tuple[int, float], ...]:
    """A phase's changed orbits, ``orbits_m: {id: metres}``, each flyable inside its vehicle's roll limit."""
    raw = node.raw("orbits_m", {})
    if not isinstance(raw, dict):
        raise node.error("orbits_m", f"expected a mapping of vehicle id to orbit radius, got {_kind(raw)}")
    if raw and k == 0:
        raise node.error("orbits_m", "the first phase flies the vehicles' own orbit_m; change orbits in later phases")
    out = []
    for vid, orbit in raw.items():
        if isinstance(vid, bool) or vid not in vehicles:
            raise node.error(f"orbits_m.{vid}", f"{_short(vid)} is not a vehicle id")
        if isinstance(orbit, bool) or not isinstance(orbit, (int, float)) or not _finite(orbit) or orbit <= 0:
            raise node.error(f"orbits_m.{vid}", f"expected an orbit radius > 0 in metres, got {_short(orbit)}")
        v = vehicles[vid]
        needed = math.degrees(math.atan(v.airspeed_mps**2 / (G_MPS2 * orbit * v.airframe.turn_efficiency)))
        if needed >= v.roll_limit_deg:
            raise node.error(f"orbits_m.{vid}", f"a {orbit:g} m orbit at {v.airspeed_mps:g} m/s needs "
                             f"{needed:.1f} deg of bank, more than roll_limit_deg {v.roll_limit_deg:g}")
        out.append((vid, float(orbit)))
    return tuple(out)
