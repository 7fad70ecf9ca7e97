"""A shim started by ``mavformation run --sitl`` dies with it, whatever kills the run.

The launcher names itself in ``MAVFORMATION_SHIM_PARENT``; a daemon thread here watches for this
process being re-parented (the launcher gone, SIGKILL included) and then stops the shim as a
SIGTERM would, so that a split shim stops its parts too. On Linux the launcher also asks the
kernel for SIGTERM on its death (PR_SET_PDEATHSIG, mavformation/runtime/sitl.py): at once,
where this thread takes up to ``POLL_S``.
"""
from __future__ import annotations

import os
import signal
import threading
import time

ENV = "MAVFORMATION_SHIM_PARENT"
POLL_S = 0.5


def watch_parent() -> threading.Thread | None:
    """Start the watch if a launcher named itself; None if none did (a shim started by hand)."""
    raw = os.environ.get(ENV)
    if not raw or not raw.isdigit():
        return None
    parent = int(raw)
    if os.getppid() != parent:  # gone already, between fork and here
        os.kill(os.getpid(), signal.SIGTERM)
        return None
    def watch() -> None:
        while True:
            time.sleep(POLL_S)
            if os.getppid() != parent:
                os.kill(os.getpid(), signal.SIGTERM)
                return
    t = threading.Thread(target=watch, name="sitl_shim parent watch", daemon=True)
    t.start()
    return t
