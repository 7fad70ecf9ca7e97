"""What several commands share: the mission loaded, an input file read with one error line,
the map page's server started."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Callable, TypeVar

from ..mission import Mission, MissionError, load_mission

if TYPE_CHECKING:
    from ..web.server import MapServer

T = TypeVar("T")


def load(path: str) -> Mission:
    return load_mission(path)


def start_map(port: int, option: str, replay: dict | None = None) -> MapServer:
    """The map page's server, listening on 127.0.0.1 (port 0: a free one); its URL on stderr.
    ValueError if the port cannot be had."""
    from ..web.server import MapServer
    server = MapServer(port, replay=replay)
    try:
        url = server.start()
    except OSError as exc:
        raise ValueError(f"{option} {port}: cannot listen on 127.0.0.1:{port} ({exc.strerror or exc})") from None
    print(f"map: {url}", file=sys.stderr, flush=True)
    return server


def read_input(path: Path, what: str, read: Callable[[], T]) -> T | None:
    """``read()``, or None after one line saying ``path`` is not ``what`` (whatever the bytes were)."""
    try:
        return read()
    except MissionError:
        raise
    except OSError as exc:
        print(f"error: {path}: cannot read it ({exc.strerror or exc})", file=sys.stderr)
    except Exception as exc:  # noqa: BLE001  -- a corrupt file can fail any parser in any way
        detail = str(exc).splitlines()[0][:80] if str(exc) else type(exc).__name__
        print(f"error: {path}: not {what} ({detail})", file=sys.stderr)
    return None
