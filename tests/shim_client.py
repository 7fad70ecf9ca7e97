"""Test helpers: a real shim process and a real pymavlink client over UDP loopback."""
from __future__ import annotations

import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from mavformation.mav.clock import LockstepClock  # noqa: E402


class Shim:
    """``python -m sitl_shim ARGS`` on free ports (the product's own launcher)."""

    def __init__(self, *args: str):
        from mavformation.runtime.sitl import start_shim
        mission, rest = (args[0], args[1:]) if args and not args[0].startswith("-") else (None, args)
        self._shim = start_shim(mission, *rest)
        self.proc, self.vehicles, self.target = self._shim.proc, self._shim.vehicles, self._shim.target

    def stop(self, timeout: float = 10.0) -> int:
        return self._shim.stop(timeout)


class Client:
    """A ground station on one system's port (sysid 255, component 190)."""

    def __init__(self, connection: str, key: bytes | None = None, source_system: int = 255):
        self.conn = mavutil.mavlink_connection(connection, source_system=source_system, source_component=190,
                                               dialect="ardupilotmega")
        if key:
            self.conn.setup_signing(key, sign_outgoing=True)
        self._last_heartbeat = 0.0
        self.heartbeat()

    def heartbeat(self) -> None:
        """A GCS heartbeat, at most once a second: vehicles answer peers they keep hearing."""
        if time.monotonic() - self._last_heartbeat >= 1.0:
            self._last_heartbeat = time.monotonic()
            self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    @property
    def mav(self):
        return self.conn.mav

    def wait(self, kind: str, timeout: float = 5.0, condition=None):
        """The next message of ``kind`` (from any system) meeting ``condition``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.heartbeat()
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=min(0.5, max(0.01, deadline - time.monotonic())))
            if msg is not None and (condition is None or condition(msg)):
                return msg
        raise TimeoutError(f"no {kind} within {timeout} s")

    def drain(self) -> None:
        """Drop every message already queued."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def latest(self, kind: str, sysid: int, timeout: float = 5.0):
        """The first ``kind`` from ``sysid`` sent after now: drops what already queued."""
        self.drain()
        return self.wait(kind, timeout, lambda m: m.get_srcSystem() == sysid)

    def command(self, sysid: int, command: int, *params: float, timeout: float = 5.0,
                resend_s: float | None = None) -> int:
        """The command's ACK result; sent again every ``resend_s`` (if given) until it comes, as a
        ground station does: a receiver whose socket is full drops what arrives."""
        p = list(params) + [0.0] * (7 - len(params))
        # What queued before the command is read through (and dropped) while waiting for the ACK
        # anyway; dropping it first keeps a full socket from dropping the ACK itself.
        self.drain()
        deadline = time.monotonic() + timeout
        while True:
            self.mav.command_long_send(sysid, 1, command, 0, *p)
            wait_s = deadline - time.monotonic() if resend_s is None else min(resend_s, deadline - time.monotonic())
            try:
                return self.wait("COMMAND_ACK", max(0.01, wait_s), lambda m: m.command == command).result
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise

    def close(self) -> None:
        self.conn.close()


class Stepper(LockstepClock):
    """The controller's own lock-step clock, driven by a test (``sitl_shim --lockstep``): time
    passes only in :meth:`by`, so a wait of simulated time costs no wall time and a busy machine
    cannot stretch it. What the world sent meanwhile is queued on the clients' sockets before
    its answer (loopback delivers a datagram as it is sent)."""

    def by(self, seconds: float) -> None:
        self.advance_to(round(self.t_s + seconds, 6))


def following(c: Client, step: Stepper, kind: str, sysid: int, condition=None, dt_s: float = 0.02,
              within_s: float = 5.0):
    """:meth:`Client.latest` in lock-step: the first ``kind`` from ``sysid`` (meeting ``condition``)
    sent after now, the world stepped ``dt_s`` at a time until it comes."""
    c.drain()
    end_s = step.t_s + within_s
    while step.t_s < end_s - 1e-9:
        c.heartbeat()   # a peer not heard for 10 s of wall time is sent nothing
        step.by(dt_s)
        while (msg := c.conn.recv_match(blocking=False)) is not None:
            if msg.get_type() == kind and msg.get_srcSystem() == sysid and (condition is None or condition(msg)):
                return msg
    raise TimeoutError(f"no {kind} from {sysid} within {within_s} s of simulated time")


# ----- the shim's world stepped in-process, without its sockets' traffic -----------------------

def open_world(mission_path, **options):
    """A shim world built from a mission on free ports; close it with :func:`close_world`."""
    from mavformation.mission import load_mission
    from sitl_shim.world import build_world
    return build_world(load_mission(mission_path), base_port=0, **options)


def close_world(world) -> None:
    for ep in world.endpoints + [world.rover.ep]:
        ep.close()


def handle(world, k, msg):
    """Plane k's answers to one message, at the world's time and place."""
    return world.planes[k].handle(msg, world.t_s, world.fleet.x_m[k], world.fleet.y_m[k], world.endpoints[k].link)


def command(world, k, cmd, *p):
    """COMMAND_LONG to plane k; its COMMAND_ACK's result."""
    link = world.endpoints[k].link
    replies = handle(world, k, link.command_long_encode(world.planes[k].sysid, 1, cmd, 0, *(list(p) + [0] * (7 - len(p)))))
    return next(r for r in replies if not isinstance(r, int) and r.get_type() == "COMMAND_ACK").result
