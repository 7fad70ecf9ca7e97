"""A process's output stream read as it comes, so a test waits for events, not for time."""
from __future__ import annotations

import threading
import time
from typing import IO


class Lines:
    def __init__(self, stream: IO[str], who: str = "the process"):
        self.who = who
        self.lines: list[str] = []
        threading.Thread(target=lambda: [self.lines.append(l.rstrip("\n")) for l in stream], daemon=True).start()

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        """The first line holding ``text``; fails with the last lines printed if none comes in time."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if text in line:
                    return line
            time.sleep(0.1)
        raise AssertionError(f"{self.who} never printed {text!r}; it printed:\n" + "\n".join(self.lines[-40:]))
