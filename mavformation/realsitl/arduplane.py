"""Start ArduPilot's own ArduPlane SITL (a binary built elsewhere) as a fleet, and take it off.

Nothing of ArduPilot is shipped here: the caller points at a built ``arduplane``
binary (``BUILD_ROOT/build/sitl/bin/arduplane``). Instance i runs in its own working
directory (its eeprom and logs live there) and its own session: a Ctrl+C or hang-up
sent to the launcher's terminal does not reach it, and :meth:`ArduPlaneFleet.stop`
ends it in order. SITL itself exits when the process that started it is gone (it
polls its parent's pid), so that process must outlive the fleet, and a killed
launcher leaves no instance behind. Instance i's ports are TCP 5760 + 10 i (SERIAL0,
used here for take-off) and 5762 + 10 i (SERIAL1, for the controller): each port
serves one client at a time; a second client is accepted only when the first leaves.

    python -m mavformation.realsitl.arduplane --binary PATH --count 3 --workdir DIR [--speedup K]
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported, or it speaks MAVLink 1
from pymavlink import mavutil  # type: ignore[import-untyped]  # noqa: E402

from ..mav.autopilots import ARDUPILOT_MODES  # noqa: E402
# the controller's own ids: 255 is ArduPilot's default MAV_GCS_SYSID (SYSID_MYGCS before 4.7), the GCS it heeds
from ..mav.links import GCS_COMPID, GCS_SYSID  # noqa: E402
from ..mav.vehicle import AUTOPILOT_COMPID  # noqa: E402

mavlink = mavutil.mavlink

CANBERRA_HOME = (-35.363261, 149.165230, 584.0)   # ArduPilot SITL's usual field
HOME_SPACING_M = 200.0         # default homes, east of each other: loiters (about 100 m radius) apart
ALTITUDE_STEP_M = 20.0         # vehicle i loiters i x this above the first: never two on one level
EARTH_M_PER_DEG = 111_320.0    # metres per degree of latitude (and of longitude at the equator)
SERIAL0_PORT, SERIAL1_PORT, PORTS_PER_INSTANCE = 5760, 5762, 10
HOST = "127.0.0.1"
MODE_LOITER, MODE_TAKEOFF = ARDUPILOT_MODES["LOITER"], ARDUPILOT_MODES["TAKEOFF"]
ARM = 1                   # MAV_CMD_COMPONENT_ARM_DISARM param1: 1 arms, 0 disarms
ALT_MARGIN_M = 3.0        # TAKEOFF levels off 2 m short of TKOFF_ALT: "climbed" is within this of it
ARM_RETRY_S = 3.0         # arming is refused until the EKF has GPS (about 24 s after start)
COMMAND_RETRY_S = 2.0     # a mode or parameter not confirmed by then is sent again
HEARTBEAT_PERIOD_S = 1.0
POSITION_RATE_HZ = 4.0    # GLOBAL_POSITION_INT on the take-off link, asked for, not assumed
READY_TIMEOUT_S = 30.0    # from exec to both TCP ports listening
STOP_TIMEOUT_S = 10.0     # SIGTERM, then SIGKILL


class TakeoffError(RuntimeError):
    """A vehicle did not get to loitering; the message says which and what did not happen."""


@dataclass(frozen=True)
class ArduPlaneFleet:
    """Running ArduPlane SITL instances; index i of every tuple is one instance."""
    processes: tuple[subprocess.Popen[bytes], ...]
    sysids: tuple[int, ...]
    controller_links: tuple[str, ...]   # SERIAL1: tcp:127.0.0.1:5762+10i
    takeoff_links: tuple[str, ...]      # SERIAL0: tcp:127.0.0.1:5760+10i
    workdirs: tuple[Path, ...]
    homes: tuple[tuple[float, float, float], ...]

    def vehicles(self) -> dict[int, str]:
        """System id -> the controller's connection string."""
        return dict(zip(self.sysids, self.controller_links))

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """SIGTERM every instance, SIGKILL what is still running after ``timeout_s``, reap all."""
        terminate_all(self.processes, timeout_s)


def terminate_all(processes: tuple[subprocess.Popen[bytes], ...], timeout_s: float) -> None:
    for proc in processes:
        if proc.poll() is None:
            proc.terminate()
    deadline = time.monotonic() + timeout_s
    for proc in processes:
        try:
            proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def default_defaults(binary: Path) -> Path:
    """The ``plane`` model's parameter file in the binary's build tree (BUILD_ROOT/build/sitl/bin/...)."""
    parents = binary.resolve().parents
    if len(parents) < 4:
        raise FileNotFoundError(f"{binary} is not in an ArduPilot build tree (BUILD_ROOT/build/sitl/bin/): pass defaults=")
    return parents[3] / "Tools" / "autotest" / "models" / "plane.parm"


def default_homes(count: int, origin: tuple[float, float, float] = CANBERRA_HOME,
                  spacing_m: float = HOME_SPACING_M) -> list[tuple[float, float, float]]:
    """``count`` homes in a line eastward from ``origin``, ``spacing_m`` apart."""
    lat_deg, lon_deg, alt_m = origin
    m_per_deg_lon = EARTH_M_PER_DEG * math.cos(math.radians(lat_deg))
    return [(lat_deg, lon_deg + i * spacing_m / m_per_deg_lon, alt_m) for i in range(count)]


def mission_homes(mission_path: Path, count: int) -> list[tuple[float, float, float]]:
    """Homes at a mission's vehicle starts (its home plus each start's east/north offset), so
    the aircraft loiter where the mission means them to begin: the first ``count`` vehicles."""
    from ..geo import LocalFrame
    from ..mission import load_mission
    m = load_mission(mission_path)
    frame = LocalFrame(m.home.lat_deg, m.home.lon_deg, m.home.alt_m)
    starts = [v.start for v in m.vehicles[:count] if v.start is not None]
    if len(starts) < count:
        raise ValueError(f"{mission_path}: needs a start for each of {count} vehicles to place their homes")
    homes = [frame.to_global(s.x_m, s.y_m) for s in starts]
    return [(float(lat), float(lon), m.home.alt_m) for lat, lon in homes]


def port_of(serial_port: int, instance: int) -> int:
    return serial_port + PORTS_PER_INSTANCE * instance


def instance_command(binary: Path, instance: int, sysid: int, home: tuple[float, float, float],
                     speedup: float, defaults: Path) -> list[str]:
    """One instance's command line; ``--serial0 tcp:0`` so it flies without waiting for a client."""
    lat_deg, lon_deg, alt_m = home
    return [str(binary), "-w", "-I", str(instance), "--model", "plane", "--speedup", f"{speedup:g}",
            "--defaults", str(defaults), "--home", f"{lat_deg:.7f},{lon_deg:.7f},{alt_m:g},0",
            "--serial0", "tcp:0", "--sysid", str(sysid)]


def launch_instance(command: list[str], workdir: Path) -> subprocess.Popen[bytes]:
    """Start one instance in ``workdir`` and its own session, its output in ``workdir/arduplane.log``."""
    workdir.mkdir(parents=True, exist_ok=True)
    with open(workdir / "arduplane.log", "wb") as log:   # the child keeps its own copy of the descriptor
        return subprocess.Popen(command, cwd=workdir, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)


def log_tail(workdir: Path, lines: int = 5) -> str:
    try:
        text = (workdir / "arduplane.log").read_text(errors="replace")
    except OSError:
        return ""
    return " | ".join(text.strip().splitlines()[-lines:])


def wait_listening(proc: subprocess.Popen[bytes], workdir: Path, ports: list[int], timeout_s: float) -> None:
    """Until the instance's log says it listens on every port in ``ports``; raises if it exits first."""
    wanted = [f"on TCP port {port}" for port in ports]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"ArduPlane SITL in {workdir} exited with {proc.returncode}: {log_tail(workdir)}")
        text = (workdir / "arduplane.log").read_text(errors="replace")
        if all(w in text for w in wanted):
            return
        time.sleep(0.1)
    raise RuntimeError(f"ArduPlane SITL in {workdir} did not listen on {ports} within {timeout_s:g} s: "
                       f"{log_tail(workdir)}")


def start_fleet(binary: Path, count: int, homes: list[tuple[float, float, float]] | None, workdir: Path,
                speedup: float = 1.0, defaults: Path | None = None, sysid_base: int = 1,
                params: dict[str, float] | None = None) -> ArduPlaneFleet:
    """Start ``count`` ArduPlane instances (system ids ``sysid_base + i``); returns once all listen.
    ``params``: set at boot after the defaults (e.g. SIM_WIND_SPD, SIM_WIND_DIR: the SITL's own wind)."""
    binary = Path(binary)
    if not binary.is_file():
        raise FileNotFoundError(f"no ArduPlane SITL binary at {binary}")
    defaults = Path(defaults) if defaults is not None else default_defaults(binary)
    if not defaults.is_file():
        raise FileNotFoundError(f"no defaults file at {defaults} (pass defaults=)")
    if params:  # one defaults file: the model's, then these lines (a later line wins)
        Path(workdir).mkdir(parents=True, exist_ok=True)
        merged = Path(workdir) / "defaults.parm"
        merged.write_text(defaults.read_text() + "\n" + "".join(f"{k} {v:g}\n" for k, v in params.items()))
        defaults = merged
    homes = homes if homes is not None else default_homes(count)
    if len(homes) != count:
        raise ValueError(f"{count} instances but {len(homes)} homes")
    dirs = tuple(Path(workdir) / f"instance{i}" for i in range(count))
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i in range(count):
            procs.append(launch_instance(
                instance_command(binary, i, sysid_base + i, homes[i], speedup, defaults), dirs[i]))
        for i, proc in enumerate(procs):
            wait_listening(proc, dirs[i], [port_of(SERIAL0_PORT, i), port_of(SERIAL1_PORT, i)], READY_TIMEOUT_S)
    except BaseException:
        terminate_all(tuple(procs), STOP_TIMEOUT_S)   # no half-started fleet left behind
        raise
    return ArduPlaneFleet(
        tuple(procs), tuple(sysid_base + i for i in range(count)),
        tuple(f"tcp:{HOST}:{port_of(SERIAL1_PORT, i)}" for i in range(count)),
        tuple(f"tcp:{HOST}:{port_of(SERIAL0_PORT, i)}" for i in range(count)),
        dirs, tuple(homes))


class TakeoffLink:
    """One take-off conversation with one vehicle: our heartbeat, its messages, commands with retries."""

    def __init__(self, conn_str: str, sysid: int, deadline: float, timeout_s: float) -> None:
        self.conn_str, self.sysid, self.deadline, self.timeout_s = conn_str, sysid, deadline, timeout_s
        self.conn: Any = mavutil.mavlink_connection(conn_str, source_system=GCS_SYSID,
                                                    source_component=GCS_COMPID)
        self.last_heartbeat_s = 0.0
        self.custom_mode: int | None = None
        self.position: Any = None
        self.last_text = ""

    def fail(self, what: str) -> TakeoffError:
        hint = f" (last said: {self.last_text})" if self.last_text else ""
        return TakeoffError(f"vehicle sysid {self.sysid} on {self.conn_str}: {what} "
                            f"within {self.timeout_s:g} s{hint}")

    def expired(self) -> bool:
        return time.monotonic() >= self.deadline

    def heartbeat(self) -> None:
        """Ours, once a second: ArduPlane's GCS failsafe and stream logic look for it."""
        now = time.monotonic()
        if now - self.last_heartbeat_s >= HEARTBEAT_PERIOD_S:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.last_heartbeat_s = now

    def poll(self, timeout_s: float = 0.2) -> Any:
        """The next message from the vehicle's autopilot, or None; keeps its mode and position."""
        self.heartbeat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None or msg.get_srcSystem() != self.sysid or msg.get_srcComponent() != AUTOPILOT_COMPID:
            return None
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.custom_mode = msg.custom_mode
        elif kind == "GLOBAL_POSITION_INT":
            self.position = msg
        elif kind == "STATUSTEXT":
            self.last_text = str(msg.text).strip()
        return msg

    def command(self, command: int, *params: float) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.conn.mav.command_long_send(self.sysid, AUTOPILOT_COMPID, command, 0, *p)

    def wait_heartbeat(self) -> None:
        while self.custom_mode is None:
            if self.expired():
                raise self.fail("no HEARTBEAT")
            self.poll()

    def request_position(self) -> None:
        """GLOBAL_POSITION_INT on this link only: SET_MESSAGE_INTERVAL is per channel."""
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                     1e6 / POSITION_RATE_HZ)

    def wait_position(self) -> None:
        """Until GLOBAL_POSITION_INT is non-zero: it reads 0, 0 until the EKF has GPS."""
        last_request_s = 0.0
        while self.position is None or (self.position.lat == 0 and self.position.lon == 0):
            if self.expired():
                raise self.fail("no position (GLOBAL_POSITION_INT stayed 0,0 or absent)")
            if time.monotonic() - last_request_s > COMMAND_RETRY_S * 2:
                self.request_position()
                last_request_s = time.monotonic()
            self.poll()

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET until the PARAM_VALUE echo carries ``value``."""
        sent_s = -math.inf
        while True:
            if self.expired():
                raise self.fail(f"parameter {name} not set to {value:g}")
            if time.monotonic() - sent_s > COMMAND_RETRY_S:
                self.conn.mav.param_set_send(self.sysid, AUTOPILOT_COMPID, name.encode(), value,
                                             mavlink.MAV_PARAM_TYPE_REAL32)
                sent_s = time.monotonic()
            msg = self.poll()
            if (msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name
                    and abs(msg.param_value - value) < 1e-3):
                return

    def set_mode(self, mode: int) -> None:
        """DO_SET_MODE until the vehicle's HEARTBEAT shows ``mode``."""
        sent_s = -math.inf
        while self.custom_mode != mode:
            if self.expired():
                raise self.fail(f"mode {mode} not entered (mode is {self.custom_mode})")
            if time.monotonic() - sent_s > COMMAND_RETRY_S:
                self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
                sent_s = time.monotonic()
            self.poll()

    def arm(self) -> None:
        """ARM until accepted; refusals are expected while the EKF is still aligning."""
        sent_s = -math.inf
        while True:
            if self.expired():
                raise self.fail("arming not accepted")
            if time.monotonic() - sent_s > ARM_RETRY_S:
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, ARM)
                sent_s = time.monotonic()
            msg = self.poll()
            if (msg is not None and msg.get_type() == "COMMAND_ACK"
                    and msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM
                    and msg.result == mavlink.MAV_RESULT_ACCEPTED):
                return

    def wait_altitude(self, altitude_m: float) -> None:
        while self.position is None or self.position.relative_alt / 1000.0 < altitude_m:
            if self.expired():
                got = "?" if self.position is None else f"{self.position.relative_alt / 1000.0:.1f}"
                raise self.fail(f"did not climb to {altitude_m:g} m (at {got} m)")
            if self.custom_mode != MODE_TAKEOFF:
                raise self.fail(f"left TAKEOFF for mode {self.custom_mode} before reaching {altitude_m:g} m")
            self.poll()

    def hold_altitude(self, altitude_m: float) -> None:
        """DO_CHANGE_ALTITUDE (home-relative) until accepted: LOITER keeps the altitude it was entered at."""
        sent_s = -math.inf
        while True:
            if self.expired():
                raise self.fail(f"loiter altitude {altitude_m:g} m not accepted")
            if time.monotonic() - sent_s > COMMAND_RETRY_S:
                self.conn.mav.command_int_send(self.sysid, AUTOPILOT_COMPID, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                               mavlink.MAV_CMD_DO_CHANGE_ALTITUDE, 0, 0,
                                               altitude_m, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0, 0, 0, 0, 0.0)
                sent_s = time.monotonic()
            msg = self.poll()
            if (msg is not None and msg.get_type() == "COMMAND_ACK"
                    and msg.command == mavlink.MAV_CMD_DO_CHANGE_ALTITUDE
                    and msg.result == mavlink.MAV_RESULT_ACCEPTED):
                return

    def close(self) -> None:
        self.conn.close()


def takeoff_and_loiter(conn_str: str, sysid: int, altitude_m: float = 80, timeout_s: float = 180) -> None:
    """TAKEOFF to ``altitude_m`` (relative to home), then LOITER there; raises TakeoffError on timeout."""
    link = TakeoffLink(conn_str, sysid, time.monotonic() + timeout_s, timeout_s)
    try:
        link.wait_heartbeat()
        link.wait_position()
        link.set_param("TKOFF_ALT", altitude_m)
        link.set_mode(MODE_TAKEOFF)
        link.arm()
        link.wait_altitude(altitude_m - ALT_MARGIN_M)
        # TAKEOFF would loiter TKOFF_DIST ahead but reports itself as TAKEOFF: LOITER says it plainly
        link.set_mode(MODE_LOITER)
        link.hold_altitude(altitude_m)
    finally:
        link.close()


def takeoff_all(fleet: ArduPlaneFleet, altitude_m: float, timeout_s: float,
                altitude_step_m: float = ALTITUDE_STEP_M) -> list[str]:
    """Every vehicle in parallel, vehicle i to ``altitude_m + i * altitude_step_m``; returns the
    errors (empty when all loiter)."""
    errors: list[str] = []

    def one(conn_str: str, sysid: int, alt_m: float) -> None:
        try:
            takeoff_and_loiter(conn_str, sysid, alt_m, timeout_s)
        except Exception as exc:   # every failure is reported, none stops the others
            errors.append(str(exc))

    threads = [threading.Thread(target=one, args=(c, s, altitude_m + i * altitude_step_m), daemon=True)
               for i, (c, s) in enumerate(zip(fleet.takeoff_links, fleet.sysids))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors


def raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mavformation.realsitl.arduplane",
                                description="Start ArduPlane SITL instances, take them off, keep them loitering.")
    p.add_argument("--binary", type=Path, required=True, help="ArduPilot build/sitl/bin/arduplane")
    p.add_argument("--count", type=int, default=1)
    p.add_argument("--workdir", type=Path, required=True, help="one instanceN/ folder per vehicle here")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--defaults", type=Path, default=None, help="default: the build tree's models/plane.parm")
    p.add_argument("--sysid-base", type=int, default=1)
    p.add_argument("--altitude", type=float, default=80.0, help="the first vehicle's loiter altitude above home, m")
    p.add_argument("--altitude-step", type=float, default=ALTITUDE_STEP_M,
                   help="each next vehicle this much higher, m (default %(default)g)")
    p.add_argument("--spacing", type=float, default=HOME_SPACING_M,
                   help="homes this far apart, eastward, m (default %(default)g)")
    p.add_argument("--mission", type=Path, default=None,
                   help="put the homes at this mission's vehicle starts instead")
    p.add_argument("--timeout", type=float, default=180.0, help="take-off timeout per vehicle, wall s")
    p.add_argument("--param", action="append", default=[], type=param_arg, metavar="NAME=VALUE",
                   help="a parameter set at boot, e.g. SIM_WIND_SPD=8 SIM_WIND_DIR=270 (the SITL's wind); repeatable")
    return p.parse_args(argv)


def param_arg(text: str) -> tuple[str, float]:
    """NAME=VALUE of --param, the value a finite number."""
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name.isidentifier() or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with a number, got {text!r}")
    return name.upper(), number


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # SIGTERM stops the fleet as Ctrl+C does; SIGINT too when started in the background (inherited SIG_IGN)
    signal.signal(signal.SIGTERM, raise_interrupt)
    signal.signal(signal.SIGINT, raise_interrupt)
    start_s = time.monotonic()
    homes = (mission_homes(args.mission, args.count) if args.mission
             else default_homes(args.count, spacing_m=args.spacing))
    fleet = start_fleet(args.binary, args.count, homes, args.workdir, args.speedup, args.defaults, args.sysid_base,
                        dict(args.param))
    try:
        errors = takeoff_all(fleet, args.altitude, args.timeout, args.altitude_step)
        if errors:
            for e in errors:
                print(e, file=sys.stderr)
            return 1
        print(f"all {args.count} loitering after {time.monotonic() - start_s:.1f} s (wall)", file=sys.stderr)
        for sysid, conn_str in fleet.vehicles().items():
            print(f"vehicle sysid {sysid}: {conn_str}", flush=True)
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 0
    finally:
        fleet.stop()


if __name__ == "__main__":
    sys.exit(main())
