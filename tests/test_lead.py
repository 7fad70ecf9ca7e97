"""The airspeed lead learned in flight (runtime/lead.py), against a plant whose lag is known.

The plant here is a first-order lag of its own time constant, reporting its airspeed at 6 Hz as
VFR_HUD does: with the lead equal to that lag, V + tau V' through 1 / (1 + L s) is V itself at
every frequency, so a learner that ends anywhere else is wrong by the difference.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mavformation.runtime.lead import AirspeedLead

DT_S, REPORT_S = 0.05, 1.0 / 6.0


def _fly(lag_s: float, lead_s: float, seconds: float, swing_mps: float = 8.0, band=(13.0, 31.0)) -> AirspeedLead:
    """The wanted airspeed swinging by ``swing_mps`` once an orbit (0.2 rad/s), as 8 m/s of wind
    asks on a 100 m orbit; the plant lags the command by ``lag_s``."""
    lead = AirspeedLead(1, lead_s, learn_s=30.0)
    flown, next_report, reported, reported_t = 20.0, 0.0, math.nan, -math.inf
    for k in range(int(seconds / DT_S)):
        t = k * DT_S
        wanted = np.array([20.0 + swing_mps * math.sin(0.2 * t)])
        rate = np.array([0.2 * swing_mps * math.cos(0.2 * t)])
        asked = lead.command(wanted, rate, *band)
        if t >= next_report:
            reported, reported_t, next_report = flown, t, next_report + REPORT_S
        free = (asked > band[0]) & (asked < band[1])
        lead.learn(t, DT_S, wanted, rate, free, np.array([reported]), np.array([reported_t]))
        flown += (float(asked[0]) - flown) * (1.0 - math.exp(-DT_S / lag_s))
    return lead


@pytest.mark.parametrize("lag_s", [0.3, 0.9, 1.4])
def test_the_lead_learns_the_plants_lag_from_either_side(lag_s):
    # each report is compared with what was wanted when it came, not with the last tick's wish
    learned = _fly(lag_s, 0.6, 600.0).lead_s[0]
    assert learned == pytest.approx(lag_s, abs=0.05)


def test_without_a_moving_airspeed_the_lead_stays_as_set():
    assert _fly(1.4, 0.6, 300.0, swing_mps=0.0).lead_s[0] == 0.6


def test_on_the_bands_edge_the_lead_is_not_learned():
    # the band's top at 21 m/s: the command sits on it half the orbit, and what the plant does
    # coming off it is not V + tau V'; learning only off it still moves the lead most of the way
    # (0.83 of 0.9). A band whose floor holds the command throughout (29: the wish tops 28) learns nothing
    assert 0.75 < _fly(0.9, 0.6, 600.0, band=(13.0, 21.0)).lead_s[0] < 0.95
    assert _fly(0.9, 0.6, 300.0, band=(29.0, 31.0)).lead_s[0] == 0.6


def test_a_fixed_lead_is_the_laws_own():
    lead = AirspeedLead(2, 0.6, learn_s=0.0)
    lead.learn(0.0, DT_S, np.array([20.0, 20.0]), np.array([1.0, -1.0]), np.array([True, True]),
               np.array([25.0, 15.0]), np.array([0.0, 0.0]))
    assert list(lead.lead_s) == [0.6, 0.6]
    assert list(lead.command(np.array([20.0, 20.0]), np.array([1.0, -1.0]), 13.0, 31.0)) == [20.6, 19.4]
