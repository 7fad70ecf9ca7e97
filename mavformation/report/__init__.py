"""Metrics and the report JSON, shared by ``simulate`` and ``run``.

The package, by job: :mod:`.recorder` judges a run tick by tick (``Recorder``, ``History``),
:mod:`.metrics` computes what it measured and the verdict's problems (pure functions),
:mod:`.writer` is the report as a file (version, ``initial`` block, atomic write). Every name
is re-exported here: ``from mavformation.report import X`` is the way in.
"""
from __future__ import annotations

from .metrics import (SEPARATION_TREE_FROM, VERDICT_ESTIMATE, VERDICT_REPORTS, VERDICT_TRUTH, RangeVerdict,
                      circular_stats_deg, formation_problems, interpolate_track, judged_ranges, min_separation_m,
                      warm_up)
from .recorder import History, Recorder
from .writer import (REPORT_VERSION, InitialState, ReportError, ReportMode, VehicleState, initial_state,
                     load_initial, write_report)

__all__ = [
    "REPORT_VERSION", "SEPARATION_TREE_FROM", "VERDICT_ESTIMATE", "VERDICT_REPORTS", "VERDICT_TRUTH", "History",
    "InitialState", "RangeVerdict", "Recorder", "ReportError", "ReportMode", "VehicleState", "circular_stats_deg",
    "formation_problems", "initial_state", "interpolate_track", "judged_ranges", "load_initial", "min_separation_m",
    "warm_up", "write_report",
]
