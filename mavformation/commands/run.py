"""The ``run`` command: a mission flown over MAVLink, against the bundled shim (``--sitl``) or
the vehicles given (``--connect``, the mission's ``links:``); the verdict, the outputs, the exit code."""
from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Callable

from ..mission import Mission
from .common import load, start_map

if TYPE_CHECKING:  # the run's modules load only when a run is asked for
    from ..plot import PlotSpec
    from ..runtime.controller import Controller, RunOptions
    from ..runtime.sitl import ShimProcess
    from ..runtime.view import ViewStyle

MAX_ANSWER_TIMEOUT_S = 10.0  # --answer-timeout: the hand-back tries 30 times, a vehicle that never answers is 5 min


def _parse_connect(items: list[str], vehicle_ids: tuple[int, ...]) -> dict[int, str]:
    """``--connect ID=CONN ...`` as {vehicle id: connection}; ValueError names the bad entry."""
    out: dict[int, str] = {}
    for item in items:
        sysid, sep, conn = item.partition("=")
        if not sep or not sysid.strip().isdigit() or not conn:
            raise ValueError(f"--connect {item!r}: expected ID=CONNECTION (the mission's vehicle id), "
                             "e.g. 1=tcp:127.0.0.1:5762")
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
    from ..mav import load_key
    from ..mav.links import LinkError
    from ..runtime.controller import Controller
    from ..verdict import ExitCode

    m = load(args.mission)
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
        mapper = start_map(args.map, "--map") if args.map is not None else None  # its URL before preflight
        target_link: str | dict[int, str]
        if args.sitl:
            shim = _start_run_shim(args, m)
            vehicle_links, target_link = shim.vehicles, shim.targets or {shim.target[0]: shim.target[1]}
        else:
            vehicle_links, target_link = _connected_links(args, m)
        ctl = Controller(m, vehicle_links, target_link,
                         _run_options(args, m, key, shim.lockstep if shim is not None else external_step),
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
        return ("give --sitl, or --connect ID=CONNECTION for every vehicle and --target CONNECTION "
                "(or a links: section in the mission)")
    if args.speedup is not None and not args.speedup > 0:  # NaN too
        return f"--speedup {args.speedup:g}: expected a number > 0"
    if not 0 < args.answer_timeout <= MAX_ANSWER_TIMEOUT_S:  # NaN fails this too
        return f"--answer-timeout {args.answer_timeout:g}: expected seconds > 0 and at most {MAX_ANSWER_TIMEOUT_S:g}"
    if args.realtime:
        from ..runtime import realtime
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
    from ..runtime.sitl import start_shim
    shim_args = ["--speedup", str(_shim_speedup(args))] + (["--key", args.key] if args.key else [])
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


def _shim_speedup(args: argparse.Namespace) -> float:
    """The shim's --speedup: the run's, 1 by default. In lock-step the shim's clock is stepped, not
    the wall's, and the run's --speedup is the pace instead (RunOptions.lockstep_pace)."""
    return 1.0 if args.speedup is None or args.lockstep else args.speedup


def _run_options(args: argparse.Namespace, m: Mission, key: bytes | None,
                 lockstep: tuple[str, int] | None) -> RunOptions:
    from ..runtime.controller import RunOptions
    view: ViewStyle = "quiet" if args.quiet else ("json" if args.json_lines else "table")
    return RunOptions(speedup=_shim_speedup(args), lockstep_pace=args.speedup if lockstep else None, key=key,
                      tlog_path=args.tlog, companion=args.companion, view=view,
                      preflight_timeout_s=args.preflight_timeout, answer_timeout_s=args.answer_timeout,
                      peer_policy=args.peer, require_signing=args.require_signing, lockstep=lockstep,
                      outputs=tuple(args.out), realtime_priority=_realtime_priority(args),
                      checkpoint=_checkpoint_writer(args.report, m) if args.report else None)


def _checkpoint_writer(report_path: str, m: Mission) -> Callable[[dict, dict, PlotSpec], None]:
    """What a run hands over while flying, written where its report goes: the history first, then
    the report (interrupted, not judged, no vehicle confirmed handed back); the run's end replaces both."""
    from ..plot import history_path, save_arrays
    from ..report import write_report
    from ..verdict import INTERRUPTED_PROBLEM
    warned: list[OSError] = []

    def write(report: dict, arrays: dict, spec: PlotSpec) -> None:
        report["disengage"] = {str(vid): "unknown: written while flying" for vid in m.vehicle_ids}
        report.update(formation_reached=False, verdict_problems=[INTERRUPTED_PROBLEM, "not judged: written while flying"])
        try:
            save_arrays(history_path(report_path), arrays, spec)
            write_report(report, report_path)
        except OSError as exc:  # the flight goes on; its end tries again and says so
            if not warned:
                warned.append(exc)
                print(f"warning: --report {report_path}: could not write while flying: {exc}",
                      file=sys.stderr, flush=True)
    return write


def _realtime_priority(args: argparse.Namespace) -> int | None:
    from ..runtime import realtime
    return realtime.PRIORITY if args.realtime else None


def _run_log(args: argparse.Namespace) -> Callable[[str], None]:
    """Progress lines to stderr as they happen; nothing with --quiet."""
    if args.quiet:
        return lambda msg: None
    return lambda msg: print(msg, file=sys.stderr, flush=True)


def _fly(ctl: Controller) -> dict | int:
    """The run's report (a partial one if it was aborted after the first tick), or the exit code
    when there is none: preflight refused, or aborted before a tick."""
    from ..runtime.controller import PreflightError
    from ..verdict import ExitCode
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
    from ..verdict import exit_code, not_handed_back, verdict_problems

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
    from ..report import write_report
    recorder = ctl.recorder
    assert recorder is not None  # a report comes from the recorder made at the first tick
    if args.report:
        from ..plot import history_path, save_history
        write_report(rep, args.report)
        save_history(history_path(args.report), recorder.history, recorder.plan)
    if args.plot:
        from ..plot import plot_run
        plot_run(recorder.history, recorder.plan, rep, args.plot)
