"""Start PX4 SITL instances with the built-in SIH airplane (no Gazebo) and take them off to a loiter.

Instance i (``px4 -d -i i``) is system id ``sysid_base + i`` and sends its offboard/API link to
UDP 14540 + i: the controller listens there (``udpin:127.0.0.1:14540+i``) and sends first with
its heartbeat. A PX4 UDP link keeps the first peer it hears, so the take-off here uses that same
address, which the controller then finds already adopted.

Two faults of the SIH airplane at the PX4 commit this was written against, both handled at run
time (nothing is patched):
- thrust comes from SIH_F_T_MAX (default 2 N) while airframe 10041 still sets only the old
  SIH_T_MAX 6: we start with ``PX4_PARAM_SIH_F_T_MAX=6``, or the plane never lifts off;
- the altitude controller's reference starts at 0 m before the estimator's global altitude is
  known and climbs to it at FW_T_CLMB_R_SP (3 m/s): a take-off before it arrives (163 s after
  boot at the default 489 m) dives into the ground on reaching the loiter. Homes here are at
  0 m AMSL, so the reference starts where it belongs; for any other home the take-off waits.

Each instance logs a ULog of about 13 MB per minute of flight in WORKDIR/px4-i/log; our environment
passes through, so ``PX4_PARAM_SDLOG_MODE=-1`` turns that off (as any ``PX4_PARAM_<NAME>`` sets a parameter).
PX4 binds its UDP ports on 0.0.0.0 (upstream; no option to bind loopback) but sends to 127.0.0.1 only.

    python -m mavformation.realsitl.px4 --binary PATH/bin/px4 --count 3 --workdir DIR [--speed-factor K]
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
from typing import Any, NoReturn

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported, or it speaks MAVLink 1
from pymavlink import mavutil  # type: ignore[import-untyped]  # noqa: E402

from ..mav.autopilots import PX4_AUTO_SUB, PX4_MAIN, px4_main_sub  # noqa: E402
# the controller's own ids: the take-off speaks as the ground station that then flies the vehicle
from ..mav.links import GCS_COMPID, GCS_SYSID  # noqa: E402
from ..mav.vehicle import AUTOPILOT_COMPID  # noqa: E402

AIRFRAME_SIH_PLANE = 10041
API_PORT_BASE = 14540          # instance i's API link sends to 14540 + i ...
MAX_INSTANCES = 10             # ... up to instance 9; from 10 on all of them send to 14549
HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594   # PX4's SITL default home
HOME_ALT_M = 0.0               # AMSL; 0 keeps the altitude reference right from boot (see above)
HOME_SPACING_M = 300.0         # homes east of each other: 80 m loiters that never meet
EARTH_RADIUS_M = 6_371_000.0
THRUST_MAX_N = 6.0             # what airframe 10041 meant with SIH_T_MAX

PX4_MAIN_AUTO, PX4_SUB_TAKEOFF, PX4_SUB_LOITER = PX4_MAIN["AUTO"], PX4_AUTO_SUB["TAKEOFF"], PX4_AUTO_SUB["LOITER"]
ARM = 1                        # MAV_CMD_COMPONENT_ARM_DISARM param1: 1 arms, 0 disarms
TAKEOFF_ALT_M = 50.0           # MIS_TAKEOFF_ALT of the first; the plane levels off about 4 m below
ALTITUDE_STEP_M = 15.0         # each next vehicle this much higher: never two on one level
AT_ALTITUDE_FRACTION = 0.8     # of MIS_TAKEOFF_ALT: "at altitude" once loitering
ALT_REF_RATE_MPS = 3.0         # FW_T_CLMB_R_SP default, if the parameter cannot be read
ALT_REF_MARGIN_S = 5.0
RETRY_S = 1.0                  # between repeats of a command that was not yet accepted


@dataclass(frozen=True)
class Vehicle:
    instance: int
    sysid: int
    conn_str: str              # the controller's end of the API link
    workdir: Path
    home_lat_deg: float
    home_lon_deg: float


@dataclass(frozen=True)
class Fleet:
    vehicles: tuple[Vehicle, ...]
    procs: tuple[subprocess.Popen[bytes], ...]
    speed_factor: float

    def conn_strs(self) -> dict[int, str]:
        """sysid -> the controller's connection string."""
        return {v.sysid: v.conn_str for v in self.vehicles}

    def stop(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every instance's process group, SIGKILL what is left after ``timeout_s``, reap all."""
        for proc in self.procs:
            _signal_group(proc, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for proc in self.procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()


def _signal_group(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    # each instance leads its own session (start_new_session): its group is its pid
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass


def api_conn_str(instance: int) -> str:
    return f"udpin:127.0.0.1:{API_PORT_BASE + instance}"


def home_of(instance: int, spacing_m: float = HOME_SPACING_M) -> tuple[float, float]:
    """Instance i's home: ``i * spacing_m`` east of PX4's default home."""
    dlon_deg = math.degrees(instance * spacing_m / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
    return HOME_LAT_DEG, HOME_LON_DEG + dlon_deg


def instance_env(sysid: int, lat_deg: float, lon_deg: float, speed_factor: float,
                 params: dict[str, float] | None = None) -> dict[str, str]:
    """The environment of one instance: airframe, simulator, identity, home, speed, thrust fix, and
    ``params`` (PX4_PARAM_*: e.g. SIH_WIND_N, SIH_WIND_E, the simulator's own wind)."""
    env = dict(os.environ)
    env.update({
        "PX4_SYS_AUTOSTART": str(AIRFRAME_SIH_PLANE),
        "PX4_SIMULATOR": "sihsim",
        "PX4_SIM_MODEL": "sihsim_airplane",
        "PX4_SIM_SPEED_FACTOR": f"{speed_factor:g}",   # rcS also scales the loss timeouts by it
        # rcS applies PX4_PARAM_* after the airframe and after its own MAV_SYS_ID = i + 1
        "PX4_PARAM_MAV_SYS_ID": str(sysid),
        "PX4_PARAM_SIH_F_T_MAX": f"{THRUST_MAX_N:g}",
        # px4-rc.sihsim copies these into SIH_LOC_LAT0/LON0/H0 (float32 params: ~0.4 m steps)
        "PX4_HOME_LAT": f"{lat_deg:.7f}",
        "PX4_HOME_LON": f"{lon_deg:.7f}",
        "PX4_HOME_ALT": f"{HOME_ALT_M:g}",
    })
    env.update({f"PX4_PARAM_{k}": f"{v:g}" for k, v in (params or {}).items()})  # after: they win
    return env


def clear_state(workdir: Path) -> None:
    """Forget a previous run's parameters and mission store, so each start flies as configured."""
    for name in ("parameters.bson", "parameters_backup.bson", "dataman"):
        (workdir / name).unlink(missing_ok=True)


def start_instance(binary: Path, instance: int, workdir: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    workdir = workdir.resolve()  # absolute: the instance runs with its working directory as cwd
    workdir.mkdir(parents=True, exist_ok=True)
    clear_state(workdir)
    binary = binary.resolve()
    etc = binary.parent.parent / "etc"
    cmd = [str(binary), "-d", "-i", str(instance), "-w", str(workdir), str(etc)]
    with open(workdir / "px4.log", "wb") as log:
        # own session: the instance survives our terminal's signals and is stopped as a group
        return subprocess.Popen(cmd, cwd=workdir, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)


def start_fleet(binary: Path, count: int, workdir: Path, speed_factor: float = 1.0,
                sysid_base: int = 1, params: dict[str, float] | None = None) -> Fleet:
    """Start ``count`` SIH airplanes, instance i in ``workdir/px4-i``, homes 100 m apart."""
    if not 1 <= count <= MAX_INSTANCES:
        raise ValueError(f"count must be 1..{MAX_INSTANCES}: from instance 10 on PX4 sends every API link to one port")
    if sysid_base < 1 or sysid_base + count - 1 > 254:
        raise ValueError("system ids must stay within 1..254 (255 is the ground station)")
    if not binary.is_file():
        raise FileNotFoundError(f"no PX4 binary at {binary}")
    vehicles: list[Vehicle] = []
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i in range(count):
            lat, lon = home_of(i)
            sysid = sysid_base + i
            vdir = workdir / f"px4-{i}"
            procs.append(start_instance(binary, i, vdir, instance_env(sysid, lat, lon, speed_factor, params)))
            vehicles.append(Vehicle(i, sysid, api_conn_str(i), vdir, lat, lon))
    except BaseException:
        Fleet(tuple(vehicles), tuple(procs), speed_factor).stop()
        raise
    return Fleet(tuple(vehicles), tuple(procs), speed_factor)


# ---- take-off over pymavlink ------------------------------------------------------------

class TakeoffTimeout(TimeoutError):
    """One line: the vehicle and what did not happen in time."""


class _Link:
    """One vehicle on one pymavlink connection: filtered receive, commands, parameters."""

    def __init__(self, conn_str: str, sysid: int, deadline: float) -> None:
        self.conn_str, self.sysid, self.deadline = conn_str, sysid, deadline
        self.mav: Any = mavutil.mavlink_connection(conn_str, source_system=GCS_SYSID,
                                                   source_component=GCS_COMPID, dialect="common")
        self.last_hb_sent = 0.0

    def close(self) -> None:
        self.mav.close()

    def fail(self, what: str) -> TakeoffTimeout:
        return TakeoffTimeout(f"PX4 sysid {self.sysid} on {self.conn_str}: {what}")

    def heartbeat(self) -> None:
        # we are a GCS on this link: PX4 counts a link as lost without our heartbeat
        now = time.monotonic()
        if now - self.last_hb_sent >= 1.0:
            self.mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.last_hb_sent = now

    def recv(self, types: list[str], until: float) -> Any | None:
        """The next message of ``types`` from our vehicle, or None at ``until``."""
        while (now := time.monotonic()) < min(until, self.deadline):
            self.heartbeat()
            msg = self.mav.recv_match(type=types, blocking=True, timeout=min(0.2, until - now))
            if msg is not None and msg.get_srcSystem() == self.sysid:
                return msg
        return None

    def wait_for(self, types: list[str], ok: Any, what: str) -> Any:
        """The first message of ``types`` for which ``ok(msg)``; TakeoffTimeout naming ``what`` at the deadline."""
        while True:
            msg = self.recv(types, self.deadline)
            if msg is None:
                raise self.fail(f"{what} did not happen in time")
            if ok(msg):
                return msg

    def command(self, command: int, *params: float, what: str) -> None:
        """COMMAND_LONG repeated until ACCEPTED: PX4 refuses arming and modes until its checks pass."""
        args = list(params) + [0.0] * (7 - len(params))
        result = "no COMMAND_ACK"
        while time.monotonic() < self.deadline:
            self.mav.mav.command_long_send(self.sysid, AUTOPILOT_COMPID, command, 0, *args)
            until = time.monotonic() + RETRY_S
            while (ack := self.recv(["COMMAND_ACK"], until)) is not None:
                if ack.command == command:
                    if ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
                        return
                    result = f"last MAV_RESULT {ack.result}"
                    break
            time.sleep(max(0.0, until - time.monotonic()))
        raise self.fail(f"{what} was not accepted in time ({result})")

    def param(self, name: str) -> float | None:
        self.mav.mav.param_request_read_send(self.sysid, AUTOPILOT_COMPID, name.encode(), -1)
        msg = self.recv(["PARAM_VALUE"], time.monotonic() + 2 * RETRY_S)
        return float(msg.param_value) if msg is not None and msg.param_id == name else None

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET repeated until PX4 echoes the value."""
        while time.monotonic() < self.deadline:
            self.mav.mav.param_set_send(self.sysid, AUTOPILOT_COMPID, name.encode(), value,
                                        mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            until = time.monotonic() + RETRY_S
            while (msg := self.recv(["PARAM_VALUE"], until)) is not None:
                if msg.param_id == name and abs(msg.param_value - value) < 1e-3:
                    return
        raise self.fail(f"{name} = {value:g} was not confirmed in time")


def px4_mode(heartbeat: Any) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 HEARTBEAT: main in bits 16-23, sub in bits 24-31."""
    return px4_main_sub(heartbeat.custom_mode)


def is_armed(heartbeat: Any) -> bool:
    return bool(heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def alt_reference_ready_s(ground_alt_amsl_m: float, ref_rate_mps: float) -> float:
    """Boot time (s) by which the altitude controller's reference, started at 0 m, reached the ground."""
    return abs(ground_alt_amsl_m) / ref_rate_mps + ALT_REF_MARGIN_S


def wait_position(link: _Link) -> Any:
    """The first GLOBAL_POSITION_INT with a real fix (PX4 sends 0, 0 before it has one)."""
    return link.wait_for(["GLOBAL_POSITION_INT"], lambda m: m.lat != 0 or m.lon != 0, "a valid global position")


def wait_alt_reference(link: _Link, position: Any) -> None:
    """Wait, in simulated time (time_boot_ms), until a take-off no longer dives at the loiter."""
    rate = link.param("FW_T_CLMB_R_SP") or ALT_REF_RATE_MPS
    ground_amsl_m = (position.alt - position.relative_alt) / 1000.0
    ready_ms = 1000.0 * alt_reference_ready_s(ground_amsl_m, rate)
    link.wait_for(["GLOBAL_POSITION_INT"], lambda m: m.time_boot_ms >= ready_ms,
                  f"boot time {ready_ms / 1000:.0f} s (altitude reference reaching {ground_amsl_m:.0f} m AMSL)")


def command_takeoff(link: _Link, altitude_m: float) -> None:
    """From the ground: position, altitude reference, MIS_TAKEOFF_ALT, AUTO.TAKEOFF, arm."""
    wait_alt_reference(link, wait_position(link))
    link.set_param("MIS_TAKEOFF_ALT", altitude_m)
    link.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                 PX4_MAIN_AUTO, PX4_SUB_TAKEOFF, what="AUTO.TAKEOFF")
    link.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, ARM, what="arming")


def takeoff_and_loiter(conn_str: str, sysid: int, timeout_s: float = 300, altitude_m: float = TAKEOFF_ALT_M) -> None:
    """Take a landed SIH airplane off in AUTO.TAKEOFF; return once it loiters at altitude by itself."""
    link = _Link(conn_str, sysid, time.monotonic() + timeout_s)
    try:
        hb = link.wait_for(["HEARTBEAT"], lambda m: m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4, "a PX4 heartbeat")
        if not is_armed(hb):  # armed: already taking off or flying; only wait for its loiter
            command_takeoff(link, altitude_m)
        link.wait_for(["HEARTBEAT"], lambda m: is_armed(m) and px4_mode(m) == (PX4_MAIN_AUTO, PX4_SUB_LOITER),
                      "switching to AUTO.LOITER after take-off")
        floor_mm = AT_ALTITUDE_FRACTION * altitude_m * 1000
        link.wait_for(["GLOBAL_POSITION_INT"], lambda m: m.relative_alt >= floor_mm,
                      f"reaching {AT_ALTITUDE_FRACTION * altitude_m:.0f} m")
    finally:
        link.close()  # frees 14540+i for the controller, whose address PX4 has now adopted


# ---- command line -------------------------------------------------------------------------

def takeoff_all(fleet: Fleet, timeout_s: float) -> list[str]:
    """Take every vehicle off in parallel; the error lines of those that failed."""
    errors: list[str] = []
    lock = threading.Lock()

    def one(v: Vehicle, altitude_m: float) -> None:
        try:
            takeoff_and_loiter(v.conn_str, v.sysid, timeout_s, altitude_m)
        except Exception as e:  # noqa: BLE001 - reported per vehicle, the others go on
            with lock:
                errors.append(str(e))

    threads = [threading.Thread(target=one, args=(v, TAKEOFF_ALT_M + i * ALTITUDE_STEP_M), daemon=True)
               for i, v in enumerate(fleet.vehicles)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors


class StopRequested(Exception):
    """Ctrl+C or SIGTERM: raised in the main thread so that the fleet is stopped on the way out."""


def raise_stop(signum: int, frame: object) -> None:
    raise StopRequested(signal.Signals(signum).name)


def install_stop_handlers() -> None:
    # before the first instance starts: they live in their own sessions and would outlive us
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, raise_stop)


def wait_forever() -> NoReturn:
    while True:
        time.sleep(1.0)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m mavformation.realsitl.px4", description=__doc__.splitlines()[0])
    p.add_argument("--binary", type=Path, required=True, help="build/px4_sitl_sih/bin/px4")
    p.add_argument("--count", type=int, default=3)
    p.add_argument("--workdir", type=Path, required=True, help="instance i runs in WORKDIR/px4-i")
    p.add_argument("--speed-factor", type=float, default=1.0)
    p.add_argument("--sysid-base", type=int, default=1)
    p.add_argument("--timeout", type=float, default=300.0, help="take-off timeout per vehicle, wall seconds")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    install_stop_handlers()
    t0 = time.monotonic()
    try:
        fleet = start_fleet(args.binary, args.count, args.workdir, args.speed_factor, args.sysid_base)
    except StopRequested:
        return 0  # start_fleet stopped what it had started
    try:
        errors = takeoff_all(fleet, args.timeout)
        if errors:
            for line in errors:
                print(line, file=sys.stderr)
            return 1
        print(f"all {args.count} loitering {time.monotonic() - t0:.1f} s after start", file=sys.stderr)
        for v in fleet.vehicles:
            print(f"vehicle sysid {v.sysid}: {v.conn_str}", flush=True)
        wait_forever()
    except StopRequested:
        return 0
    finally:
        fleet.stop()


if __name__ == "__main__":
    sys.exit(main())
