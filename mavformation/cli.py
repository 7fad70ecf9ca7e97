"""The mavformation command: the parser of every subcommand, and main."""
from __future__ import annotations

import argparse
import os
import traceback
import sys
from pathlib import Path
from typing import TypeAlias

from .commands.offline import cmd_check, cmd_simulate, cmd_sweep
from .commands.replay import cmd_plot, cmd_view
from .commands.run import cmd_run
from .mission import VARIANTS, MissionError

Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


INTERNAL_ERROR = 70  # EX_SOFTWARE: a fault of ours, not of the input


def _port(text: str) -> int:
    if not text.isdigit() or int(text) > 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a TCP port, 0-65535 (0: a free one)")
    return int(text)


def cmd_sitl(args: argparse.Namespace) -> int:
    from sitl_shim.__main__ import main as shim_main  # the shim is its own package
    return shim_main([args.mission, *args.shim_args])


DESCRIPTION = ("Fly a team of fixed-wing UAVs in concentric formations around a moving target,\n"
               "offline or over MAVLink (ArduPlane in GUIDED, PX4 in OFFBOARD, or the bundled SITL shim).")
# one example a command, shown under its own --help and listed under the top-level one
EXAMPLES = {
    "check": "mavformation check missions/fixed-wing/cyclic-three.yaml",
    "simulate": "mavformation simulate missions/paper/fig6-uniform-angle-two-orbits.yaml --plot fig6.png",
    "sweep": "mavformation sweep missions/paper/fig8a-balanced-line.yaml --seeds 20",
    "run": "mavformation run missions/fixed-wing/cyclic-three.yaml --sitl --lockstep --report out/run.json",
    "plot": "mavformation plot out/run.json -o out/run.png",
    "view": "mavformation view out/run.json",
    "sitl": "mavformation sitl missions/fixed-wing/cyclic-three.yaml --speedup 1",
}


def version() -> str:
    """The installed distribution's version (the package's own where it is not installed)."""
    from importlib.metadata import PackageNotFoundError, version as dist_version
    try:
        return dist_version("mavformation")
    except PackageNotFoundError:
        from . import __version__
        return __version__


class _Version(argparse.Action):
    """--version, the distribution read only when asked: importlib.metadata and the lookup of the
    installed distribution took 28 ms of every command's start."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kwargs: object):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the installed version and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        print(f"mavformation {version()}")   # on stdout, as argparse's own version action prints
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mavformation", description=DESCRIPTION,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="examples:\n" + "\n".join(f"  {e}" for e in EXAMPLES.values()))
    p.add_argument("--version", action=_Version)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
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
    for name, cmd in sub.choices.items():
        cmd.epilog = f"example:\n  {EXAMPLES[name]}"
        cmd.formatter_class = argparse.RawDescriptionHelpFormatter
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
    r.add_argument("--speedup", type=float, default=None,
                   help="with --sitl: the shim's speedup (default 1); with --lockstep: at most this many "
                        "times real time, a flight to watch on --map (default: as fast as the CPU allows)")
    r.add_argument("--lockstep", nargs="?", const=True, default=None, metavar="HOST:PORT",
                   help="with --sitl: the shim's time moves only when the controller's tick is done: "
                        "deterministic, and as fast as the CPU allows (or --speedup); "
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
    r.add_argument("--connect", nargs="*", default=[], metavar="ID=CONN",
                   help="per-vehicle pymavlink connection strings (udpout:, udpin:, tcp:, serial), by the "
                        "mission's vehicle id (its system id unless it gives a sysid)")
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
