"""A command run in a real terminal: a detached tmux pane, 160 x 40, read back whole."""
from __future__ import annotations

import subprocess
import time
import uuid
from pathlib import Path


def in_tmux(command: str, folder: Path, timeout_s: float = 240.0) -> tuple[str | None, str]:
    """(the command's exit status as the shell printed it, or None if it did not end in time;
    the pane's whole scrollback)."""
    session, done = f"mf-{uuid.uuid4().hex[:8]}", folder / "tmux-done"
    cmd = f"{command}; echo $? > {done}; sleep 60"  # the pane stays to be read
    subprocess.run(["tmux", "new-session", "-d", "-s", session, "-x", "160", "-y", "40", cmd], check=True,
                   env={"TERM": "xterm-256color", "PATH": "/usr/bin:/bin"})
    try:
        deadline = time.monotonic() + timeout_s
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.5)
        screen = subprocess.run(["tmux", "capture-pane", "-p", "-S", "-", "-t", session],
                                capture_output=True, text=True).stdout
    finally:
        subprocess.run(["tmux", "kill-session", "-t", session], capture_output=True)
    return (done.read_text().strip() if done.exists() else None), screen
