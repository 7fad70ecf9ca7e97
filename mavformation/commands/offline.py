"""The offline commands: ``check`` (mission files validated), ``simulate`` (one flight, numpy or
compiled) and ``sweep`` (many random starts)."""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from typing import TYPE_CHECKING

from ..mission import Mission, MissionError, Variant
from ..mission.budget import budget_line, over_budget
from .common import load

if TYPE_CHECKING:
    from ..report import InitialState

Outage = tuple[int, float, float]   # (vehicle, from, until): seconds of the mission


def cmd_check(args: argparse.Namespace) -> int:
    failed = 0
    for path in args.missions:
        try:
            m = load(path)
        except MissionError as exc:
            print(f"error: {exc}", file=sys.stderr)
            failed += 1
            continue
        laws = ", ".join(f"{l.name}: {l.law}{'' if l.variant == 'paper' else f' ({l.variant})'}"
                         for l in m.layers) or "tracking only"
        air = "" if m.tracking.law == "paper" else f"; range law {m.tracking.law}"
        if not m.wind.calm:
            air += f", wind {m.wind.speed_mps:.3g} m/s" + (f" gusting {m.wind.gust_sd_mps:g}" if m.wind.gust_sd_mps else "")
        print(f"ok: {path}: {len(m.vehicles)} vehicles, {m.duration_s:g} s at {1 / m.step_s:g} Hz; {laws}{air}")
        print(f"   {budget_line(m)}")
        for text in (*m.warnings, *filter(None, [over_budget(m)])):  # flyable, but thin on margin or radio
            print(f"warning: {path}: {text}", file=sys.stderr)
    return 2 if failed else 0   # bad input, as everywhere


def _apply_variant(m: Mission, variant: Variant | None) -> Mission:
    if variant is None:
        return m
    layers = tuple(replace(l, variant=variant) if l.law == "chain_angle" else l for l in m.layers)
    return replace(m, layers=layers)


def _parse_outage(spec: str, ids: tuple[int, ...]) -> Outage:
    """``2@150-160``: vehicle (or target) 2 silent from 150 s until 160 s of the mission."""
    try:
        sysid, _, span = spec.partition("@")
        start, _, end = span.partition("-")
        out = (int(sysid), float(start), float(end))
    except ValueError:
        raise ValueError(f"--outage {spec!r}: expected SYSID@FROM-UNTIL (seconds)") from None
    if out[0] not in ids:
        raise ValueError(f"--outage {spec!r}: no vehicle or target {out[0]} (systems: {list(ids)})")
    if not (math.isfinite(out[1]) and math.isfinite(out[2]) and out[1] < out[2]):
        raise ValueError(f"--outage {spec!r}: expected FROM < UNTIL, both finite")
    return out


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..heap import keep_freed_memory
    from ..report import write_report
    from ..simulate import EngineError, simulate

    keep_freed_memory()  # the compiled engine's threads: no page faults and TLB flushes for temporaries
    m = _apply_variant(load(args.mission), args.variant)
    if args.spawn_seed is not None:
        m = m.with_seed(args.spawn_seed)
    seed = args.seed if args.seed is not None else (m.spawn.seed if m.spawn else 0)
    inputs = _simulate_inputs(args, m)
    if inputs is None:
        return 2
    starts, outages = inputs
    try:
        result = simulate(m, seed=seed, progress=not args.quiet, starts_from=starts, outages=outages,
                          engine=args.engine)
    except EngineError as exc:
        print(f"error: --engine {args.engine}: {exc}", file=sys.stderr)
        return 2
    rep = result.report
    if starts is not None:
        rep["starts_from"] = str(args.starts_from)
    if args.report:
        from ..plot import history_path, save_history
        write_report(rep, args.report)
        save_history(history_path(args.report), result.history, result.plan)
    if args.plot:
        from ..plot import plot_run
        plot_run(result.history, result.plan, rep, args.plot)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        _print_simulation(args, m, rep, seed, starts)
    return 0


def _simulate_inputs(args: argparse.Namespace, m: Mission) -> tuple[InitialState | None, list[Outage]] | None:
    """The state to start from (--starts-from) and the radio outages (--outage); None after an
    error line naming the bad one."""
    from ..report import ReportError, load_initial
    try:
        starts = load_initial(args.starts_from, m) if args.starts_from else None
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    try:
        systems = (*m.vehicle_ids, *(t.sysid for t in m.all_targets))
        outages = [_parse_outage(spec, systems) for spec in args.outage]
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
    return starts, outages


def _print_judged(judged: dict, indent: str, what: str) -> None:
    """A window's range error, each link against its set-points and each balanced layer's gaps."""
    worst = max((v["max"] for v in judged["range_error_m"].values() if v["max"] is not None), default=0.0)
    print(f"{indent}{what}: max {worst:.2f} m")
    for link in judged["links"]:
        if link["check"] == "none":
            continue
        print(f"{indent}link {link['from']}->{link['to']} ({link['layer']}): angle {link['angle_deg']['mean']:.1f} deg "
              f"(intended {link['intended_angle_deg']:.1f}, worst live {_off(link['worst_off_deg'], 1)} off), "
              f"distance {link['distance_m']['mean']:.2f} m (intended {link['intended_distance_m']:.2f}, "
              f"worst live {_off(link['worst_off_m'], 2)} off)")
    for layer in judged["balanced_layers"]:
        live = layer["live_gaps_deg"]
        print(f"{indent}layer {layer['name']}: mean gaps {', '.join(f'{g:.1f}' for g in layer['gaps_deg'])} deg; "
              f"live gaps {_off(live['min'], 1)}-{_off(live['max'], 1)} deg, worst live "
              f"{_off(layer['live_gap_error_deg'], 1)} off 360/{len(layer['members'])}")


def _off(value: float | None, digits: int) -> str:
    """A judged value as the summary prints it; "-" for none over the window."""
    return "-" if value is None else f"{value:.{digits}f}"


def _print_simulation(args: argparse.Namespace, m: Mission, rep: dict, seed: int,
                      starts: InitialState | None) -> None:
    """The summary of a simulation: errors over the final window, each link and layer, the verdict."""
    from ..report import formation_problems
    problems = formation_problems(rep, m)
    settle = rep["settle_time_s"]
    print(f"{m.name}: {rep['duration_s']:g} s simulated, seed {seed}")
    if starts is not None:
        print(f"  started from {args.starts_from}'s initial state (target motion "
              f"{starts.target_motion_t_s or 0.0:g} s in)")
    if rep.get("phases"):
        for ph in rep["phases"]:
            print(f"  phase {ph['name']}, {ph['from_s']:g}-{ph['to_s']:g} s (ended: {ph['ended_by']}):")
            _print_judged(ph, "    ", "range error over its judged window")
    else:
        _print_judged(rep, "  ", f"range error over the last {m.window_s:g} s")
    closest = ("no pair of vehicles" if rep["min_separation_m"] is None else
               f"{rep['min_separation_m']:.2f} m at {rep['min_separation_t_s']:.1f} s")
    print(f"  closest approach {closest}; "
          f"settled {'at %.1f s' % settle if settle is not None else 'never (inside tolerances at every tick from then on)'}")
    print("  formation reached" if not problems else "  formation NOT reached: " + "; ".join(problems))
    for what, path in (("report", args.report), ("plot", args.plot)):
        if path:
            print(f"  {what}: {path}")


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..sweep import sweep, sweep_on_ray
    from tqdm import tqdm

    m = _apply_variant(load(args.mission), args.variant)
    seeds = range(args.first, args.first + args.seeds)
    rows = []
    if args.ray and (args.serial or args.jobs):
        print("error: --ray spreads the batches over the cluster's CPUs: not with --serial or --jobs", file=sys.stderr)
        return 2
    flown = sweep_on_ray(m, seeds, args.ray) if args.ray else sweep(m, seeds, args.jobs, batched=not args.serial)
    # a bar on a terminal (left there at its end: how many seeds, how long); into a pipe or a file
    # nothing (disable=None: tqdm asks the stream), the summary line says it all
    for s, problems in tqdm(flown, total=len(seeds), desc=m.name, unit="seed",
                            file=sys.stderr, disable=True if args.quiet else None, leave=True):
        rows.append((s, problems))
        if problems and not args.quiet:
            tqdm.write(f"  seed {s}: {problems[0]}" + (f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""),
                       file=sys.stderr)
    ok = sum(1 for _, p in rows if not p)
    variant = args.variant or "as in the mission"
    print(f"{m.name}: formation reached from random starts in {ok}/{len(rows)} seeds "
          f"({100 * ok / len(rows):.0f} %), seeds {seeds.start}-{seeds.stop - 1}, variant {variant}")
    return 0 if ok == len(rows) or not args.strict else 1
