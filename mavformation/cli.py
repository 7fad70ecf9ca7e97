"""The ``mavformation`` command: check, simulate and sweep missions."""
from __future__ import annotations

import argparse
import math
import os
import traceback
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, TypeAlias, TypeVar

from .mission import VARIANTS, Mission, MissionError, Tolerances, Variant, load_mission

if TYPE_CHECKING:  # the run's modules load only when a run is asked for
    from .plot import PlotSpec
    from .report import InitialState
    from .runtime.controller import Controller, RunOptions
    from .runtime.sitl import ShimProcess
    from .runtime.view import ViewStyle
    from .web.server import MapServer

T = TypeVar("T")
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
Outage = tuple[int, float, float]   # (vehicle, from, until): seconds of the mission
HistorySource: TypeAlias = "tuple[dict, PlotSpec, dict, bool]"  # arrays, plan, report, target as reported


INTERNAL_ERROR = 70  # EX_SOFTWARE: a fault of ours, not of the input
MAX_ANSWER_TIMEOUT_S = 10.0  # --answer-timeout: the hand-back tries 30 times, a vehicle that never answers is 5 min


def _load(path: str) -> Mission:
    return load_mission(path)


def cmd_check(args: argparse.Namespace) -> int:
    failed = 0
    for path in args.missions:
        try:
            m = _load(path)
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
        for text in m.warnings:  # flyable, but thin on margin (mission._check_drift)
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
    from .report import write_report
    from .simulate import EngineError, simulate

    m = _apply_variant(_load(args.mission), args.variant)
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
        from .plot import history_path, save_history
        write_report(rep, args.report)
        save_history(history_path(args.report), result.history, result.plan)
    if args.plot:
        from .plot import plot_run
        plot_run(result.history, result.plan, rep, args.plot)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        _print_simulation(args, m, rep, seed, starts)
    return 0


def _simulate_inputs(args: argparse.Namespace, m: Mission) -> tuple[InitialState | None, list[Outage]] | None:
    """The state to start from (--starts-from) and the radio outages (--outage); None after an
    error line naming the bad one."""
    from .report import ReportError, load_initial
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
    from .report import formation_problems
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
    from .sweep import sweep, sweep_on_ray
    from tqdm import tqdm

    m = _apply_variant(_load(args.mission), args.variant)
    seeds = range(args.first, args.first + args.seeds)
    rows = []
    if args.ray and (args.serial or args.jobs):
        print("error: --ray spreads the batches over the cluster's CPUs: not with --serial or --jobs", file=sys.stderr)
        return 2
    flown = sweep_on_ray(m, seeds, args.ray) if args.ray else sweep(m, seeds, args.jobs, batched=not args.serial)
    for s, problems in tqdm(flown, total=len(seeds), desc=m.name, unit="seed",
                            file=sys.stderr, disable=args.quiet, leave=False):
        rows.append((s, problems))
        if problems and not args.quiet:
            tqdm.write(f"  seed {s}: {problems[0]}" + (f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""),
                       file=sys.stderr)
    ok = sum(1 for _, p in rows if not p)
    variant = args.variant or "as in the mission"
    print(f"{m.name}: formation reached from random starts in {ok}/{len(rows)} seeds "
          f"({100 * ok / len(rows):.0f} %), seeds {seeds.start}-{seeds.stop - 1}, variant {variant}")
    return 0 if ok == len(rows) or not args.strict else 1


def _parse_connect(items: list[str], vehicle_ids: tuple[int, ...]) -> dict[int, str]:
    """``--connect SYSID=CONN ...`` as {sysid: connection}; ValueError names the bad entry."""
    out: dict[int, str] = {}
    for item in items:
        sysid, sep, conn = item.partition("=")
        if not sep or not sysid.strip().isdigit() or not conn:
            raise ValueError(f"--connect {item!r}: expected SYSID=CONNECTION, e.g. 1=tcp:127.0.0.1:5762")
        if int(sysid) not in vehicle_ids:
            raise ValueError(f"--connect {item!r}: {sysid} is not a vehicle of the mission "
                             f"(vehicles: {', '.join(map(str, vehicle_ids))})")
        out[int(sysid)] = conn
    return out


def _lockstep_address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or host not in ("127.0.0.1", "localhost"):
        raise ValueError(f"--lockstep {text!r}: expected 127.0.0.1:PORT, the address a `sitl_shim --lockstep` printed")
    return "127.0.0.1", int(port)


def cmd_run(args: argparse.Namespace) -> int:
    from .mav import load_key
    from .mav.links import LinkError
    from .runtime.controller import Controller
    from .verdict import ExitCode

    m = _load(args.mission)
    problem = _run_sources_problem(args, m)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    shim = None
    mapper = None
    try:
        key = load_key(args.key) if args.key else None
        problem = _run_sitl_problem(args)
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return ExitCode.BAD_INPUT
        external_step = _lockstep_address(args.lockstep) if isinstance(args.lockstep, str) else None
        mapper = _start_map(args.map, "--map") if args.map is not None else None  # its URL before preflight
        target_link: str | dict[int, str]
        if args.sitl:
            shim = _start_run_shim(args, m)
            vehicle_links, target_link = shim.vehicles, shim.targets or {shim.target[0]: shim.target[1]}
        else:
            vehicle_links, target_link = _connected_links(args, m)
        ctl = Controller(m, vehicle_links, target_link,
                         _run_options(args, key, shim.lockstep if shim is not None else external_step),
                         _run_log(args))
        ctl.map = mapper
        flown = _fly(ctl)
        if not isinstance(flown, dict):
            return flown
    except (LinkError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    finally:
        if shim is not None:
            shim.stop()
        if mapper is not None:
            mapper.stop()
    return _finish_run(args, m, ctl, flown)


def _run_sources_problem(args: argparse.Namespace, m: Mission) -> str | None:
    """What is wrong with where the vehicles are to be found or how the run is to go, or None
    (checked before the key is read)."""
    if not args.sitl and not args.connect and not m.links:
        return ("give --sitl, or --connect SYSID=CONNECTION for every vehicle and --target CONNECTION "
                "(or a links: section in the mission)")
    if args.speedup <= 0:
        return f"--speedup {args.speedup:g}: expected a number > 0"
    if not 0 < args.answer_timeout <= MAX_ANSWER_TIMEOUT_S:  # NaN fails this too
        return f"--answer-timeout {args.answer_timeout:g}: expected seconds > 0 and at most {MAX_ANSWER_TIMEOUT_S:g}"
    if args.realtime:
        from .runtime import realtime
        return realtime.problem(realtime.PRIORITY)
    return None


def _run_sitl_problem(args: argparse.Namespace) -> str | None:
    """An option that needs the SITL shim (or must not have it) given the other way, or None."""
    if args.impair and not args.sitl:
        return "--impair emulates a radio in the SITL shim: it needs --sitl"
    if args.link_loss and not args.sitl:
        return "--link-loss rehearses a radio loss on the SITL shim: it needs --sitl"
    if args.sitl and args.companion is not None:
        return ("--companion flies one vehicle among others: start the shim with "
                "`mavformation sitl` and give --connect for every vehicle")
    if args.lockstep is True and not args.sitl:
        return ("--lockstep steps the SITL shim's time from the controller: give --sitl, or the "
                "STEP address a `sitl_shim --lockstep` printed (--lockstep 127.0.0.1:PORT)")
    return None


def _start_run_shim(args: argparse.Namespace, m: Mission) -> ShimProcess:
    """The bundled SITL shim for the mission, started with the run's speedup, key and radio rehearsals."""
    from .runtime.sitl import start_shim
    shim_args = ["--speedup", str(args.speedup)] + (["--key", args.key] if args.key else [])
    shim_args += ["--lockstep"] if args.lockstep is True else []
    shim_args += [f"--link-loss={spec}" for spec in args.link_loss]
    shim_args += [f"--impair={args.impair}"] if args.impair else []
    return start_shim(m.source, *shim_args, targets=len(m.all_targets))


def _connected_links(args: argparse.Namespace, m: Mission) -> tuple[dict[int, str], str | dict[int, str]]:
    """(vehicle links, target link(s)) from the mission's links: section and --connect/--target over it;
    ValueError if a vehicle or a target has none. With several targets, --target NAME=CONNECTION."""
    targets = {t.sysid for t in m.all_targets}
    vehicle_links = {k: v for k, v in m.links.items() if k not in targets}
    vehicle_links.update(_parse_connect(args.connect, m.vehicle_ids))
    missing = set(m.vehicle_ids) - set(vehicle_links)
    if missing:
        raise ValueError(f"no --connect for vehicle(s) {sorted(missing)}")
    if len(targets) > 1:
        return vehicle_links, _target_links(args.target, m)
    if args.target and len(args.target) > 1:
        raise ValueError(f"--target given {len(args.target)} times: the mission has one target")
    target_link = args.target[0] if args.target else m.links.get(m.target.sysid)
    if not target_link:
        raise ValueError("--target CONNECTION is needed")
    return vehicle_links, target_link


def _target_links(given: list[str] | None, m: Mission) -> dict[int, str]:
    """Several targets' links: the mission's, then each ``--target NAME=CONNECTION`` over them."""
    by_name = {t.name: t.sysid for t in m.all_targets}
    links = {sysid: m.links[sysid] for sysid in by_name.values() if sysid in m.links}
    for spec in given or []:
        name, sep, conn = spec.partition("=")
        if not sep or name not in by_name:
            raise ValueError(f"--target {spec!r}: expected NAME=CONNECTION, NAME one of {', '.join(by_name)}")
        links[by_name[name]] = conn
    missing = [name for name, sysid in by_name.items() if sysid not in links]
    if missing:
        raise ValueError(f"no --target NAME=CONNECTION for target(s) {', '.join(missing)}")
    return links


def _run_options(args: argparse.Namespace, key: bytes | None, lockstep: tuple[str, int] | None) -> RunOptions:
    from .runtime.controller import RunOptions
    view: ViewStyle = "quiet" if args.quiet else ("json" if args.json_lines else "table")
    return RunOptions(speedup=args.speedup, key=key, tlog_path=args.tlog, companion=args.companion,
                      view=view, preflight_timeout_s=args.preflight_timeout, answer_timeout_s=args.answer_timeout,
                      peer_policy=args.peer, require_signing=args.require_signing, lockstep=lockstep,
                      outputs=tuple(args.out), realtime_priority=_realtime_priority(args))


def _realtime_priority(args: argparse.Namespace) -> int | None:
    from .runtime import realtime
    return realtime.PRIORITY if args.realtime else None


def _run_log(args: argparse.Namespace) -> Callable[[str], None]:
    """Progress lines to stderr as they happen; nothing with --quiet."""
    if args.quiet:
        return lambda msg: None
    return lambda msg: print(msg, file=sys.stderr, flush=True)


def _fly(ctl: Controller) -> dict | int:
    """The run's report (a partial one if it was aborted after the first tick), or the exit code
    when there is none: preflight refused, or aborted before a tick."""
    from .runtime.controller import PreflightError
    from .verdict import ExitCode
    try:
        return ctl.run()
    except PreflightError as exc:
        print(f"error: preflight: {exc} (nothing was commanded)", file=sys.stderr)
        return ExitCode.PREFLIGHT
    except (RuntimeError, OSError) as exc:
        print(f"error: run aborted: {exc}", file=sys.stderr)
        return ctl.partial_report if ctl.partial_report is not None else ExitCode.ABORTED


def _finish_run(args: argparse.Namespace, m: Mission, ctl: Controller, rep: dict) -> int:
    """The verdict into the report, the outputs written, a summary printed; the exit code."""
    from .verdict import exit_code, not_handed_back, verdict_problems

    rep["disengage"] = {str(k): v for k, v in ctl.disengage_outcome.items()}
    problems = verdict_problems(rep, m)
    rep["formation_reached"] = not problems
    rep["verdict_problems"] = problems
    code = exit_code(rep)
    rep["exit_code"] = int(code)
    _write_run_outputs(args, ctl, rep)
    unsafe = not_handed_back(rep)
    if args.json_lines:
        print(json.dumps({"result": "formation reached" if not problems else "formation not reached",
                          "problems": problems, "lost": rep.get("lost", {}), "not_handed_back": unsafe,
                          "exit_code": int(code), "report": args.report}))
        return code
    worst = max((v["max"] for v in rep["range_error_m"].values() if v["max"] is not None), default=float("nan"))
    who = f" (companion of vehicle {args.companion})" if args.companion is not None else ""
    print(f"{m.name} over MAVLink{who}: {rep['duration_s']:g} s; range error max {worst:.2f} m; "
          f"missed ticks {rep['missed_ticks']}; tick p99 {rep['tick_latency_ms']['p99']:.2f} ms")
    print("  formation reached" if not problems else "  formation NOT reached: " + "; ".join(problems))
    if rep.get("lost"):
        print("  lost during the run: " + ", ".join(
            f"vehicle {vid} at {t:g} s, then {rep['disengage'].get(vid, '?')}" for vid, t in rep["lost"].items()))
    if unsafe:
        print("  NOT confirmed in a safe mode: " + ", ".join(f"vehicle {vid} ({o})" for vid, o in unsafe.items()))
    if args.report:
        print(f"  report: {args.report}")
    return code


def _write_run_outputs(args: argparse.Namespace, ctl: Controller, rep: dict) -> None:
    from .report import write_report
    recorder = ctl.recorder
    assert recorder is not None  # a report comes from the recorder made at the first tick
    if args.report:
        from .plot import history_path, save_history
        write_report(rep, args.report)
        save_history(history_path(args.report), recorder.history, recorder.plan)
    if args.plot:
        from .plot import plot_run
        plot_run(recorder.history, recorder.plan, rep, args.plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from .plot import plot_arrays
    path = Path(args.source)
    out = args.output or str(path.with_suffix(".png"))
    source = _history_source(args, "plotting")
    if source is None:
        return 2
    arrays, spec, report, _ = source
    plot_arrays(arrays, spec, report, out)
    print(f"plot: {out}")
    return 0


def _history_source(args: argparse.Namespace, doing: str) -> HistorySource | None:
    """A flight's history arrays, plan and report, from R.json (its .history.npz beside it) or a
    .tlog (with --mission), and whether its target is the target's own reports (a .tlog's); None
    after one line saying what is wrong."""
    from .plot import PlotSpec, history_path, load_history
    path = Path(args.source)
    if path.suffix == ".tlog":
        if not args.mission:
            print(f"error: {doing} a .tlog needs --mission MISSION.yaml (the log has no set-points)", file=sys.stderr)
            return None
        from .replay import replay_tlog
        m = _load(args.mission)
        read = _read_input(path, "a .tlog of this mission", lambda: replay_tlog(str(path), m))
        if read is None:
            return None
        rec, plan = read
        report = rec.report("replay")  # first: it flushes the last ticks into the history
        return rec.history.arrays(plan), PlotSpec.from_plan(plan), report, True
    hist = history_path(path)
    report = _read_input(path, "a report JSON", lambda: json.loads(path.read_text(encoding="utf-8")))
    if report is None:
        return None
    if not isinstance(report, dict):
        print(f"error: {path}: not a report JSON (expected an object)", file=sys.stderr)
        return None
    if not hist.exists():
        print(f"error: {hist}: no history beside the report (simulate/run --report write it)", file=sys.stderr)
        return None
    loaded = _read_input(hist, "a history (.history.npz)", lambda: load_history(hist))
    if loaded is None:
        return None
    arrays, spec = loaded
    return arrays, spec, report, False


def cmd_view(args: argparse.Namespace) -> int:
    """A flown mission in the map page, with a time slider, until Ctrl+C or SIGTERM."""
    import signal
    import threading
    from .runtime.mapfeed import replay_frames
    source = _history_source(args, "viewing")
    if source is None:
        return 2
    arrays, spec, report, reported = source
    tolerances = _load(args.mission).tolerances if args.mission else Tolerances()
    frames = replay_frames(arrays, spec, report, tolerances, target_reported=reported)
    try:
        server = _start_map(args.port, "--port", {"mission": report.get("mission"), "source": args.source,
                                                  "frames": frames})
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()
    old = {s: signal.signal(s, lambda *_: done.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    print(f"view: {len(frames)} frames of {report.get('mission')}, {frames[-1]['t_s'] if frames else 0:g} s; "
          "Ctrl+C ends it", file=sys.stderr, flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.stop()
    return 0


def _start_map(port: int, option: str, replay: dict | None = None) -> MapServer:
    """The map page's server, listening on 127.0.0.1 (port 0: a free one); its URL on stderr.
    ValueError if the port cannot be had."""
    from .web.server import MapServer
    server = MapServer(port, replay=replay)
    try:
        url = server.start()
    except OSError as exc:
        raise ValueError(f"{option} {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})") from None
    print(f"map: {url}", file=sys.stderr, flush=True)
    return server


def _port(text: str) -> int:
    if not text.isdigit() or int(text) > 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a TCP port, 0-65535 (0: a free one)")
    return int(text)


def _read_input(path: Path, what: str, read: Callable[[], T]) -> T | None:
    """``read()``, or None after one line saying ``path`` is not ``what`` (whatever the bytes were)."""
    try:
        return read()
    except MissionError:
        raise
    except OSError as exc:
        print(f"error: {path}: cannot read it ({exc.strerror or exc})", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001  -- a corrupt file can fail any parser in any way
        detail = str(exc).splitlines()[0][:80] if str(exc) else type(exc).__name__
        print(f"error: {path}: not {what} ({detail})", file=sys.stderr)
    return None


def cmd_sitl(args: argparse.Namespace) -> int:
    from sitl_shim.__main__ import main as shim_main  # the shim is its own package
    return shim_main([args.mission, *args.shim_args])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mavformation", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="validate mission files")
    c.add_argument("missions", nargs="+")
    c.set_defaults(func=cmd_check)
    _add_simulate(sub)
    _add_sweep(sub)
    _add_run(sub)
    pl = sub.add_parser("plot", help="draw the panels again from a report (and its .history.npz) or a .tlog")
    pl.add_argument("source", help="R.json written by simulate/run, or a .tlog")
    pl.add_argument("--mission", help="with a .tlog: the mission that was flown")
    pl.add_argument("-o", "--output", help="PNG to write (default: beside the source)")
    pl.set_defaults(func=cmd_plot)
    vw = sub.add_parser("view", help="replay a flight in the map page (a browser), from a report or a .tlog")
    vw.add_argument("source", help="R.json written by simulate/run (its .history.npz beside it), or a .tlog")
    vw.add_argument("--mission", help="the mission flown: needed with a .tlog; with a report, its tolerances "
                    "colour the links")
    vw.add_argument("--port", type=_port, default=8765, help="port on 127.0.0.1 (default 8765; 0: a free one)")
    vw.set_defaults(func=cmd_view)
    t = sub.add_parser("sitl", help="run the SITL shim for a mission's vehicles (see python -m sitl_shim -h)")
    t.add_argument("mission")
    t.add_argument("shim_args", nargs=argparse.REMAINDER, help="--speedup K, --base-port P, --key F, ...")
    t.set_defaults(func=cmd_sitl)
    return p


def _add_simulate(sub: Subparsers) -> None:
    s = sub.add_parser("simulate", help="fly a mission offline")
    s.add_argument("mission")
    s.add_argument("--report", help="write the report JSON here")
    s.add_argument("--plot", help="write the figure panels (PNG) here")
    s.add_argument("--seed", type=int, help="noise seed (default: the spawn seed, else 0)")
    s.add_argument("--spawn-seed", type=int, help="random starts from this seed for every vehicle")
    s.add_argument("--variant", choices=VARIANTS, help="override chain_angle layers' variant")
    s.add_argument("--starts-from", metavar="R.json",
                   help="start from the initial state a run's (or simulate's) report recorded")
    s.add_argument("--outage", action="append", default=[], metavar="SYSID@FROM-UNTIL",
                   help="vehicle SYSID's radio out (it hears nobody, nobody hears it) over that span of "
                        "mission seconds; each side flies on its prediction (formation.predict_neighbours_s)")
    s.add_argument("--engine", choices=("numpy", "compiled"), default="numpy",
                   help="compiled: the loop as machine code, 10-22x faster (numba: pip install 'mavformation[fast]'); "
                        "the same laws, not bit-equal to numpy's (docs/speed.md)")
    s.add_argument("--json", action="store_true", help="print the report JSON instead of a summary")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)


def _add_sweep(sub: Subparsers) -> None:
    w = sub.add_parser("sweep", help="success rate of a mission's formation from random starts")
    w.add_argument("mission")
    w.add_argument("--seeds", type=int, default=20)
    w.add_argument("--first", type=int, default=0, help="first seed")
    w.add_argument("--variant", choices=VARIANTS, help="override chain_angle layers' variant")
    w.add_argument("--strict", action="store_true", help="exit 1 unless every seed succeeds")
    w.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="processes to fly the seeds in (default: every core); the results do not depend on it")
    w.add_argument("--serial", action="store_true",
                   help="fly each seed as its own simulate, not in batches of seeds (the same results, slower)")
    w.add_argument("--ray", metavar="ADDRESS",
                   help="fly the batches as tasks of a Ray cluster (auto, ray://HOST:10001, or local); "
                        "pip install 'mavformation[ray]'")
    w.add_argument("--quiet", action="store_true")
    w.set_defaults(func=cmd_sweep)


def _add_run(sub: Subparsers) -> None:
    r = sub.add_parser("run", help="fly a mission over MAVLink (the bundled shim with --sitl, or real vehicles)")
    r.add_argument("mission")
    r.add_argument("--sitl", action="store_true", help="start the SITL shim for the mission and fly it")
    r.add_argument("--speedup", type=float, default=1.0, help="with --sitl: the shim's speedup")
    r.add_argument("--lockstep", nargs="?", const=True, default=None, metavar="HOST:PORT",
                   help="with --sitl: the shim's time moves only when the controller's tick is done: "
                        "deterministic, and as fast as the CPU allows (--speedup is then ignored); "
                        "with --connect: the STEP address of a shim started with --lockstep")
    r.add_argument("--link-loss", action="append", default=[], metavar="SYSID@FROM[-UNTIL]",
                   help="with --sitl: rehearse a radio loss of vehicle SYSID (simulated seconds); repeatable")
    r.add_argument("--impair", metavar="LOSS_PCT,LATENCY_MS",
                   help="with --sitl, not --lockstep: every radio loses LOSS_PCT %% of messages each way and "
                        "delays the rest LATENCY_MS (simulated time)")
    _add_run_links(r)
    r.add_argument("--companion", type=int, metavar="ID",
                   help="companion mode: fly vehicle ID only, its neighbours known from their telemetry")
    r.add_argument("--report", help="write the report JSON here")
    r.add_argument("--plot", help="write the figure panels (PNG) here")
    r.add_argument("--tlog", help="write a MAVLink .tlog of everything sent and received here")
    r.add_argument("--quiet", action="store_true", help="no live view, no progress lines")
    r.add_argument("--json-lines", action="store_true", help="the live view as one JSON object a line on stdout")
    r.add_argument("--map", nargs="?", type=_port, const=8765, default=None, metavar="PORT",
                   help="serve a live map on http://127.0.0.1:PORT/ while flying (default 8765; 0: a free one)")
    r.set_defaults(func=cmd_run)


def _add_run_links(r: argparse.ArgumentParser) -> None:
    """run's options for real links: where each system is, the key, whom to trust, how long to wait."""
    r.add_argument("--connect", nargs="*", default=[], metavar="SYSID=CONN",
                   help="per-vehicle pymavlink connection strings (udpout:, udpin:, tcp:, serial)")
    r.add_argument("--target", action="append",
                   help="connection on which the target's GLOBAL_POSITION_INT arrives; with several "
                        "targets, NAME=CONNECTION, once for each")
    r.add_argument("--key", help="MAVLink 2 signing key file")
    r.add_argument("--require-signing", action="store_true",
                   help="refuse to fly (preflight) a vehicle whose frames are not signed with --key")
    r.add_argument("--peer", choices=("first", "latest"), default="first",
                   help="udpin links: answer each system at the first address it was heard from "
                        "(default), or follow its latest address")
    r.add_argument("--preflight-timeout", type=float, default=20.0, metavar="S",
                   help="wall seconds to wait for every vehicle and the target to be heard (default 20)")
    r.add_argument("--answer-timeout", type=float, default=1.0, metavar="S",
                   help="wall seconds a command or parameter read waits for its answer before it is sent "
                        "again (default 1, at most 10; a late answer still counts)")
    r.add_argument("--realtime", action="store_true",
                   help="schedule the controller's threads SCHED_FIFO (Linux; needs root or CAP_SYS_NICE): "
                        "another job on the machine then cannot delay a tick")
    r.add_argument("--out", action="append", default=[], metavar="CONN",
                   help="another ground station (as MAVProxy's --out: udpout:/udp:/udpin:/tcpin:/tcp:HOST:PORT): "
                        "every vehicle's and the target's frames relayed to it, what it sends to the vehicle "
                        "it addresses; repeatable")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except MissionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename or ''}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001  -- a fault of ours: one line, the trace on request
        if os.environ.get("MAVFORMATION_DEBUG"):
            raise
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(f"error: internal error: {type(exc).__name__}: {str(exc)[:120]} (at {Path(where.filename).name}:"
              f"{where.lineno}; MAVFORMATION_DEBUG=1 shows the trace; please report it)", file=sys.stderr)
        return INTERNAL_ERROR


if __name__ == "__main__":
    sys.exit(main())
