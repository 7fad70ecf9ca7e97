"""`run --realtime`: the tick's thread SCHED_FIFO, what it starts ordinary, as the kernel reports them."""
import os
import shutil
import subprocess
import sys
import threading

import pytest

from mission_files import MISSIONS
from mavformation.mission import load_mission
from mavformation.runtime import realtime
from mavformation.runtime.controller import Controller, RunOptions
from mavformation.runtime.sitl import start_shim
from mavformation.verdict import verdict_problems

CYCLIC = str(MISSIONS / "fixed-wing" / "cyclic-three.yaml")
RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)
refused = realtime.problem(realtime.PRIORITY)
needs_fifo = pytest.mark.skipif(refused is not None, reason=f"this test process cannot: {refused}")


def policy(tid: int = 0) -> tuple[int, int]:
    """(policy without the reset-on-fork flag, priority) of a thread or process, as the kernel has it."""
    return os.sched_getscheduler(tid) & ~RESET, os.sched_getparam(tid).sched_priority


@needs_fifo
def test_only_the_calling_thread_is_fifo_what_it_starts_is_ordinary_and_it_is_put_back():
    before = policy()
    inside: list[tuple[int, int]] = []
    with realtime.scheduled(realtime.PRIORITY):
        t = threading.Thread(target=lambda: inside.append(policy()))
        t.start()
        t.join()
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, timeout=30)
        mine = policy()
    assert before == (os.SCHED_OTHER, 0)
    assert mine == (os.SCHED_FIFO, realtime.PRIORITY)
    # SCHED_RESET_ON_FORK: the I/O thread, a shim or a browser started from the tick's thread is ordinary
    assert inside == [(os.SCHED_OTHER, 0)]
    assert int(child.stdout) == os.SCHED_OTHER
    assert policy() == before


@needs_fifo
def test_a_realtime_run_flies_its_ticks_fifo_its_io_thread_and_the_shim_ordinary():
    m = load_mission(CYCLIC)
    shim = start_shim(CYCLIC, "--lockstep")
    seen = {}
    try:
        ctl = Controller(m, shim.vehicles, shim.target[1],
                         RunOptions(view="quiet", lockstep=shim.lockstep, realtime_priority=realtime.PRIORITY),
                         log=lambda *a: None)
        fly = ctl.fly

        def observed() -> dict:  # as the tick loop starts: preflight's threads have come and gone
            seen.update(tick=policy(), io=policy(ctl.router._thread.native_id), shim=policy(shim.proc.pid))
            return fly()
        ctl.fly = observed  # type: ignore[method-assign]
        report = ctl.run()
    finally:
        shim.stop()
    ordinary = (os.SCHED_OTHER, 0)
    assert seen == {"tick": (os.SCHED_FIFO, realtime.PRIORITY), "io": ordinary, "shim": ordinary}
    report["disengage"] = {str(k): v for k, v in ctl.disengage_outcome.items()}
    assert verdict_problems(report, m) == [] and set(ctl.disengage_outcome.values()) == {"ok"}
    assert policy() == (os.SCHED_OTHER, 0)   # the test's own thread, once the run is over


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("setpriv") is None,
                    reason="takes CAP_SYS_NICE away from root with setpriv")
def test_where_fifo_is_not_permitted_run_says_so_in_one_line_and_starts_nothing():
    p = subprocess.run(["setpriv", "--bounding-set=-sys_nice", sys.executable, "-m", "mavformation", "run", CYCLIC,
                        "--sitl", "--lockstep", "--realtime"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert p.stderr == ("error: --realtime: SCHED_FIFO at priority 10 is not permitted here (it needs root, "
                        "CAP_SYS_NICE, or `ulimit -r 10` or more)\n")
    assert p.stdout == ""
