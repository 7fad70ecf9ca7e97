"""The live view: once a second, each vehicle's state as the controller sees it.

On a terminal one table is redrawn in place (rich), with the log's lines printed above
it and a progress bar of the mission's time under it (a lock-step flight runs many times
faster than real time: how far it is, and how long it has left); into a file or a pipe
each refresh is a block of plain lines, which reads back in order, and no bar; ``json``
writes one object a line to stdout; ``quiet`` nothing.
"""
from __future__ import annotations

import json
import os
import sys
import time
from typing import Any, Literal, TextIO

ViewStyle = Literal["table", "json", "quiet"]
COLUMNS = ("id", "mode", "range err m", "set-point err", "bank deg", "age s", "down B/s", "up B/s")


def cells(r: dict[str, Any]) -> list[str]:
    """One vehicle's row as text, in COLUMNS order ("" where there is nothing to say)."""
    sp = "" if r["setpoint_error"] is None else f"{r['setpoint_error']:+.1f} {r['setpoint_unit']}"
    bank = "" if r["bank_cmd_deg"] is None else f"{r['bank_cmd_deg']:.1f}"  # None: not commanded
    down = "" if r["down_Bps"] is None else f"{r['down_Bps']:.0f}"         # None: too soon to say
    up = "" if r["up_Bps"] is None else f"{r['up_Bps']:.0f}"
    return [str(r["id"]), r["mode"], f"{r['range_error_m']:.2f}", sp, bank, f"{r['age_s']:.2f}", down, up]


def plain(t_s: float, rows: list[dict[str, Any]], state: str) -> str:
    widths = (4, 7, 11, 14, 8, 6, 8, 7)
    head = "  " + " ".join(f"{c:>{w}}" for c, w in zip(COLUMNS, widths))
    body = ["  " + " ".join(f"{c:>{w}}" for c, w in zip(cells(r), widths)) for r in rows]
    return "\n".join([f"t {t_s:7.1f} s   formation: {state}", head, *body]) + "\n"


def in_place_possible(out: TextIO) -> bool:
    """A terminal that can redraw (not a file, a pipe or TERM=dumb)."""
    return out.isatty() and os.environ.get("TERM", "") not in ("", "dumb")


def progress_line(t_s: float, duration_s: float) -> Any:
    """The mission's time as a bar (rich's): ``t 120.0 of 240 s  50 %``."""
    from rich.progress_bar import ProgressBar
    from rich.table import Table
    done = min(max(t_s, 0.0), duration_s)
    line = Table.grid(padding=(0, 1))
    line.add_row(ProgressBar(total=duration_s, completed=done, width=40),
                 f"t {t_s:.1f} of {duration_s:g} s  {100.0 * done / duration_s:3.0f} %")
    return line


class WallTicker:
    """True once every ``period_s`` of wall time (the controller's clock may run 16x)."""

    def __init__(self, period_s: float):
        self.period_s, self._next = period_s, 0.0

    def due(self) -> bool:
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.period_s
        return True


class LiveView:
    """``table`` (on stderr: redrawn in place on a terminal), ``json`` (lines on stdout) or ``quiet``."""

    def __init__(self, style: ViewStyle = "table", period_s: float = 1.0, out: TextIO | None = None):
        self.style, self.period_s = style, period_s
        self.out = out or (sys.stdout if style == "json" else sys.stderr)
        self._ticker = WallTicker(period_s)
        self._live: Any = None   # rich.live.Live, started at the first refresh on a terminal

    def due(self) -> bool:
        return self.style != "quiet" and self._ticker.due()

    def show(self, t_s: float, rows: list[dict[str, Any]], state: str, duration_s: float | None = None) -> None:
        """One refresh; ``duration_s``: the mission's, for the terminal's progress bar."""
        if self.style == "json":
            self.out.write(json.dumps({"t_s": round(t_s, 2), "formation": state, "vehicles": rows}) + "\n")
        elif in_place_possible(self.out):
            self._redraw(t_s, rows, state, duration_s)
            return
        else:
            self.out.write(plain(t_s, rows, state))
        self.out.flush()

    def _redraw(self, t_s: float, rows: list[dict[str, Any]], state: str, duration_s: float | None) -> None:
        from rich.console import Console, Group, RenderableType
        from rich.live import Live
        from rich.table import Table
        table = Table(title=f"t {t_s:.1f} s   formation: {state}", title_justify="left")
        for c in COLUMNS:
            table.add_column(c, justify="left" if c == "mode" else "right")
        for r in rows:
            table.add_row(*cells(r), style="bold red" if r["mode"].startswith("LOST") else None)
        shown: RenderableType = table if duration_s is None else Group(table, progress_line(t_s, duration_s))
        if self._live is None:
            # the log's lines (warnings, engagement) go above the table, not through it
            self._live = Live(shown, console=Console(file=self.out), auto_refresh=False,
                              redirect_stdout=False, redirect_stderr=self.out is sys.stderr)
            self._live.start()
        self._live.update(shown, refresh=True)

    def close(self) -> None:
        """Leave the last table on the screen and give the terminal back."""
        if self._live is not None:
            self._live.stop()
            self._live = None
