"""Start the bundled SITL shim as a child process and read its connection strings."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass

from sitl_shim.parent import ENV as PARENT_ENV  # the shim watches for this process's death

PR_SET_PDEATHSIG = 1

LINE = re.compile(r"^(vehicle|target) (?:(\d+) )?sysid (\d+): (\S+)$")   # the mission's id where it is not the sysid
LOCKSTEP = re.compile(r"^lockstep: ([\d.]+):(\d+)$")


@dataclass
class ShimProcess:
    proc: subprocess.Popen
    vehicles: dict[int, str]
    target: tuple[int, str]                   # the first target's (sysid, connection)
    lockstep: tuple[str, int] | None = None   # the shim's STEP port, when it runs lock-step
    targets: dict[int, str] | None = None     # every target's connection, by sysid

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the launching thread dies (Linux). Best effort: the
    shim's own watch (sitl_shim/parent.py) is the portable way, this one is immediate."""
    import ctypes
    import signal
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def start_shim(mission_path: str | None, *args: str, timeout_s: float = 20.0, targets: int = 1) -> ShimProcess:
    """``python -m sitl_shim MISSION --base-port 0 ARGS``; returns once it printed its systems
    (its ``targets`` target lines come last)."""
    cmd = [sys.executable, "-m", "sitl_shim"] + ([mission_path] if mission_path else []) + ["--base-port", "0", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, PARENT_ENV: str(os.getpid())},
                            preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    assert proc.stdout is not None and proc.stderr is not None  # both asked for as pipes
    vehicles: dict[int, str] = {}
    found: dict[int, str] = {}
    lockstep = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the SITL shim exited: {proc.stderr.read().strip()}")
        m = LINE.match(line.strip())
        step = LOCKSTEP.match(line.strip())
        if step:
            lockstep = (step.group(1), int(step.group(2)))
        elif m and m.group(1) == "vehicle":
            vehicles[int(m.group(2) or m.group(3))] = m.group(4)
        elif m:
            found[int(m.group(3))] = m.group(4)
            if len(found) == targets:
                first = next(iter(found.items()))
                return ShimProcess(proc, vehicles, first, lockstep, found)
    proc.kill()
    raise RuntimeError("the SITL shim did not print its connections in time")
