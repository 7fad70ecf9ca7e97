"""The live view: a table redrawn in place on a real terminal (tmux), plain blocks into a pipe."""
from __future__ import annotations

import io
import shutil
import sys

import pytest

from mission_files import MISSIONS
from terminal import in_tmux
from mavformation.runtime.view import COLUMNS, LiveView, plain

ROW = {"id": 2, "mode": "GUIDED", "range_error_m": -1.234, "setpoint_error": 2.46, "setpoint_unit": "deg",
       "bank_cmd_deg": None, "age_s": 0.05, "down_Bps": None, "up_Bps": 216.4}


def test_a_plain_block_has_every_column_and_leaves_unknowns_blank():
    text = plain(12.34, [ROW], "engaged")
    title, head, row = text.splitlines()
    assert title == "t    12.3 s   formation: engaged"
    assert head.split() == " ".join(COLUMNS).split()
    assert row.split() == ["2", "GUIDED", "-1.23", "+2.5", "deg", "0.05", "216"]  # no bank, no down rate


def test_into_a_pipe_every_refresh_is_a_block():
    out = io.StringIO()
    view = LiveView("table", period_s=0.0, out=out)
    for t in (1.0, 2.0):
        view.show(t, [ROW], "tracking", duration_s=240.0)
    view.close()
    assert out.getvalue().count("range err m") == 2
    assert " of " not in out.getvalue() and "%" not in out.getvalue()  # the bar is the terminal's only


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux for a real terminal")
def test_on_a_terminal_one_table_is_redrawn_in_place(tmp_path):
    """A lock-step flight in a tmux pane: its whole scrollback holds one table, the last one,
    with the log's lines above it."""
    status, screen = in_tmux(f"{sys.executable} -m mavformation run {MISSIONS / 'fixed-wing' / 'cyclic-three.yaml'} "
                             f"--sitl --lockstep --report {tmp_path / 'r.json'}", tmp_path)
    assert status == "0", screen
    assert screen.count("range err m") == 1, screen       # one table, redrawn: not a block a second
    # under it the mission's progress: a bar, and the last refresh's time of the mission's 240 s
    bar = [line for line in screen.splitlines() if " of 240 s " in line]
    assert len(bar) == 1 and "\u2501" in bar[0], screen   # rich's bar glyph; one line, redrawn too
    # the last refresh's (once a second of wall time: 89 % once on a loaded machine), as its time says
    t_s, pct = float(bar[0].split(" t ")[1].split()[0]), int(bar[0].rsplit("%", 1)[0].split()[-1])
    assert t_s >= 120 and pct == round(100 * t_s / 240), bar
    assert "formation: engaged" in screen
    lines = screen.splitlines()
    table_at = next(k for k, line in enumerate(lines) if "range err m" in line)
    assert any("engaged: vehicle(s) [1, 2, 3] in GUIDED" in line for line in lines[:table_at])
