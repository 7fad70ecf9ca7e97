"""The live view: once a second, each vehicle's state as the controller sees it."""
from __future__ import annotations

import json
import sys
import time
from typing import Literal, TextIO

ViewStyle = Literal["table", "json", "quiet"]


class LiveView:
    """``table`` (a block on stderr), ``json`` (one object a line on stdout) or ``quiet``."""

    def __init__(self, style: ViewStyle = "table", period_s: float = 1.0, out: TextIO | None = None):
        self.style, self.period_s = style, period_s
        self.out = out or (sys.stdout if style == "json" else sys.stderr)
        self._next = 0.0

    def due(self) -> bool:
        if self.style == "quiet":
            return False
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self.period_s
        return True

    def show(self, t_s: float, rows: list[dict], state: str) -> None:
        if self.style == "json":
            self.out.write(json.dumps({"t_s": round(t_s, 2), "formation": state, "vehicles": rows}) + "\n")
        else:
            lines = [f"t {t_s:7.1f} s   formation: {state}",
                     f"  {'id':>4} {'mode':>7} {'range err m':>11} {'set-point err':>14} {'bank deg':>8} {'age s':>6}"]
            for r in rows:
                sp = "" if r["setpoint_error"] is None else f"{r['setpoint_error']:+.1f} {r['setpoint_unit']}"
                bank = "" if r["bank_cmd_deg"] is None else f"{r['bank_cmd_deg']:.1f}"  # None: not commanded
                lines.append(f"  {r['id']:>4} {r['mode']:>7} {r['range_error_m']:11.2f} {sp:>14} "
                             f"{bank:>8} {r['age_s']:6.2f} {r['down_Bps']:8.0f} {r['up_Bps']:7.0f}")
            self.out.write("\n".join(lines) + "\n")
        self.out.flush()
