"""The map's web server: the page, its script, /state.json and a WebSocket, on 127.0.0.1 only.

It runs in a thread of its own with its own asyncio loop, so the control loop never
waits on it: ``publish`` hands a frame over with ``call_soon_threadsafe`` and returns.
Each page is sent the newest frame whenever it is ready for one; a slow or absent
browser misses frames, never delays the next one (only the newest is kept, plus a
short trail of positions for a page that opens late).
"""
from __future__ import annotations

import asyncio
import json
import threading
from collections import deque
from importlib import resources
from typing import Any

from aiohttp import WSCloseCode, web

from ..runtime.mapfeed import MAP_PERIOD_S
from ..runtime.view import WallTicker

HOST = "127.0.0.1"           # never another interface: the page commands nothing, but shows where aircraft are
DEFAULT_PORT = 8765
TRAIL_FRAMES = 300           # positions kept for a page that opens late: 60 s at 5 Hz
CLOSE_TIMEOUT_S = 1.0        # how long a closing page may take to answer
STATIC = {"/": ("index.html", "text/html"), "/map.js": ("map.js", "application/javascript"),
          "/map.css": ("map.css", "text/css")}


class MapServer:
    """``start()`` it, then ``due()``/``publish(frame)`` from the control loop; ``stop()`` at the end.

    With ``replay`` (a ``{"mission", "source", "frames"}`` dict) it serves a recorded flight instead:
    the page then shows a time slider.
    """

    def __init__(self, port: int = DEFAULT_PORT, replay: dict[str, Any] | None = None,
                 period_s: float = MAP_PERIOD_S):
        self.port = port
        self._replay = None if replay is None else json.dumps(replay)
        self._last_replay = None if not replay or not replay["frames"] else json.dumps(replay["frames"][-1])
        self._info = json.dumps({"mode": "live" if replay is None else "replay",
                                 "source": None if replay is None else replay.get("source")})
        self._ticker = WallTicker(period_s)
        static = resources.files(__package__).joinpath("static")
        self._files = {route: (static.joinpath(name).read_bytes(), ctype) for route, (name, ctype) in STATIC.items()}
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._error: BaseException | None = None
        self._latest: str | None = None             # the newest frame, as JSON text
        self._trail: deque[dict[str, Any]] = deque(maxlen=TRAIL_FRAMES)
        self._new = asyncio.Event()                 # replaced at every frame: waiters wake on the one they hold
        self._stopping = asyncio.Event()
        self._sockets: set[web.WebSocketResponse] = set()

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def start(self) -> str:
        """Listen (port 0: a free one) and serve from a background thread; the page's URL.
        OSError if the port cannot be had."""
        ready = threading.Event()
        self._thread = threading.Thread(target=self._serve, args=(ready,), name="map-server", daemon=True)
        self._thread.start()
        ready.wait()
        if self._error is not None:
            raise self._error
        return self.url

    def due(self) -> bool:
        """A frame is wanted now (at most every ``period_s`` of wall time)."""
        return self._loop is not None and self._ticker.due()

    def publish(self, frame: dict[str, Any]) -> None:
        """Hand a frame to the server thread; never waits (the frame is not touched afterwards)."""
        loop = self._loop
        if loop is None:
            return
        try:
            loop.call_soon_threadsafe(self._take, frame)
        except RuntimeError:  # the loop closed in between: the run is ending
            pass

    def stop(self, timeout_s: float = 5.0) -> None:
        """Close every page's socket and the listener; wait (bounded) for the thread."""
        loop, thread = self._loop, self._thread
        if loop is not None:
            try:
                loop.call_soon_threadsafe(self._stopping.set)
            except RuntimeError:
                pass
        if thread is not None:
            thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> "MapServer":
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()

    # ----- the server thread ------------------------------------------------------
    def _serve(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        try:
            runner = loop.run_until_complete(self._open())
        except BaseException as exc:  # noqa: BLE001  -- handed to start(), which raises it
            self._error = exc
            loop.close()
            ready.set()
            return
        self._loop = loop
        ready.set()
        try:
            loop.run_until_complete(self._stopping.wait())
        finally:
            self._loop = None
            loop.run_until_complete(self._close(runner))
            loop.close()

    async def _open(self) -> web.AppRunner:
        app = web.Application()
        for route in self._files:
            app.router.add_get(route, self._static)
        app.router.add_get("/state.json", self._state)
        app.router.add_get("/info.json", self._text(lambda: self._info))
        app.router.add_get("/replay.json", self._text(lambda: self._replay))
        app.router.add_get("/ws", self._ws)
        runner = web.AppRunner(app, handle_signals=False, access_log=None)
        await runner.setup()
        try:
            await web.TCPSite(runner, HOST, self.port, shutdown_timeout=CLOSE_TIMEOUT_S).start()
        except BaseException:
            await runner.cleanup()
            raise
        self.port = int(runner.addresses[0][1])
        return runner

    async def _close(self, runner: web.AppRunner) -> None:
        self._new.set()  # every sender wakes, finds its socket closing and ends
        for ws in list(self._sockets):
            try:
                await asyncio.wait_for(ws.close(code=WSCloseCode.GOING_AWAY, message=b"the run ended"),
                                       CLOSE_TIMEOUT_S)
            except (asyncio.TimeoutError, ConnectionError, RuntimeError):
                pass
        await runner.cleanup()

    def _take(self, frame: dict[str, Any]) -> None:
        """In the loop: the frame becomes the newest; every page waiting is woken."""
        self._latest = json.dumps(frame)
        self._trail.append({"t_s": frame["t_s"], "p": [[v["id"], v["x_m"], v["y_m"]] for v in frame["vehicles"]]})
        woken, self._new = self._new, asyncio.Event()
        woken.set()

    async def _static(self, request: web.Request) -> web.Response:
        body, ctype = self._files[request.path]
        return web.Response(body=body, content_type=ctype, headers={"Cache-Control": "no-store"})

    def _text(self, text: Any) -> Any:
        async def handler(_: web.Request) -> web.Response:
            body = text()
            if body is None:
                return web.json_response({"error": "not served here"}, status=404)
            return web.Response(text=body, content_type="application/json")
        return handler

    async def _state(self, _: web.Request) -> web.Response:
        """The newest frame (replay: the last one), for scripts; 503 before the first."""
        body = self._latest if self._replay is None else self._last_replay
        if body is None:
            return web.json_response({"error": "no frame yet (preflight)"}, status=503)
        return web.Response(text=body, content_type="application/json", headers={"Cache-Control": "no-store"})

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(timeout=CLOSE_TIMEOUT_S)
        await ws.prepare(request)
        self._sockets.add(ws)
        sender = asyncio.ensure_future(self._send_frames(ws))
        try:
            async for _ in ws:  # the page says nothing; reading notices it going away
                pass
        finally:
            sender.cancel()
            self._sockets.discard(ws)
        return ws

    async def _send_frames(self, ws: web.WebSocketResponse) -> None:
        """The trail so far, then the newest frame each time there is one this page has not had."""
        try:
            await ws.send_str(json.dumps({"kind": "trail", "trail": list(self._trail)}))
            sent: str | None = None
            while not ws.closed and not self._stopping.is_set():
                woken = self._new
                latest = self._latest
                if latest is not None and latest is not sent:
                    sent = latest
                    await ws.send_str('{"kind": "frame", "frame": ' + latest + "}")
                await woken.wait()
        except (ConnectionError, RuntimeError):
            pass  # the page went away while a frame was on its way
