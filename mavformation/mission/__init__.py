"""Mission files: YAML parsed once into frozen, typed dataclasses.

Every later layer works on :class:`Mission`, never on raw dicts. Every error is a
:class:`MissionError` naming the file, the field and what was expected, e.g.
``missions/x.yaml: formation.layers[1].members[2]: 7 is not a vehicle id``.

The package, by job: :mod:`.spec` the typed model (Literals, limits, dataclasses, the error),
:mod:`.node` one YAML mapping read field by field, :mod:`.reader` the file to a
:class:`Mission`, :mod:`.layers` its formation's layers and phases, :mod:`.checks` the
feasibility checks and warnings. Every name is re-exported here: ``from mavformation.mission
import X`` is the way in.
"""
from __future__ import annotations

from .checks import _check_drift as _check_drift  # benchmarks/wind_table.py
from .checks import ring_room_rps, worst_bank_deg, worst_drift_mps
from .node import _Node as _Node  # benchmarks/wind_table.py
from .reader import load_mission, parse_mission
from .spec import (AIRSPEED_MARGIN_MPS, AUTOPILOTS, AVOIDANCE_FILTERS, BALANCED_LAWS, CHAIN_LAWS, LAW_NAMES, LAWS,
                   MAX_FILE_BYTES, MAX_MAGNITUDE, MAX_TICKS, MAX_VEHICLES, MAX_WIND_MPS, ORDERS, PROFILES,
                   TARGET_LOST_RULES, TARGET_MODELS, TRACKING_LAWS, VARIANTS, VARIANTS_AVOIDANCE, Airframe,
                   Autopilot, Avoidance, AvoidanceFilter, AvoidanceVariant, Gains, Home, LawName, Layer,
                   Measurement, Mission, MissionError, Order, Phase, PhaseStart, Pose, Profile, Segment, Spawn,
                   Target, TargetLostRule, TargetModel, Telemetry, Tolerances, Tracking, TrackingLaw, Variant,
                   Vehicle, Wind)

__all__ = [
    "AIRSPEED_MARGIN_MPS", "AUTOPILOTS", "AVOIDANCE_FILTERS", "BALANCED_LAWS", "CHAIN_LAWS", "LAW_NAMES", "LAWS",
    "MAX_FILE_BYTES", "MAX_MAGNITUDE", "MAX_TICKS", "MAX_VEHICLES", "MAX_WIND_MPS", "ORDERS", "PROFILES",
    "TARGET_LOST_RULES", "TARGET_MODELS", "TRACKING_LAWS", "VARIANTS", "VARIANTS_AVOIDANCE", "Airframe",
    "Autopilot", "Avoidance", "AvoidanceFilter", "AvoidanceVariant", "Gains", "Home", "LawName", "Layer",
    "Measurement", "Mission", "MissionError", "Order", "Phase", "PhaseStart", "Pose", "Profile", "Segment", "Spawn",
    "Target", "TargetLostRule", "TargetModel", "Telemetry", "Tolerances", "Tracking", "TrackingLaw", "Variant",
    "Vehicle", "Wind", "load_mission", "parse_mission", "ring_room_rps", "worst_bank_deg", "worst_drift_mps",
]
