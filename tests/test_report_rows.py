"""The rows each vehicle keeps of its last reports (mav.vehicle.report_rows), which the tick reads
in one copy: the numbers its messages carried, as they arrive, before and after the fleet's array
takes them over."""
import math

import numpy as np

from mavformation.mav import mav
from mavformation.mav.vehicle import REPORT_COLUMNS, Vehicle, report_rows


def _received(build, sysid=4):
    """A message as the router hands it over: packed by an autopilot, parsed back."""
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mav.MAVLink(None).parse_char(build(enc).pack(enc))


def _position(enc, t_ms, lat, lon, vx, vy, hdg):
    return enc.global_position_int_encode(t_ms, lat, lon, 600_000, 120_000, vx, vy, 0, hdg)


def test_a_vehicles_row_holds_what_its_reports_said_and_the_fleets_array_follows():
    a, b = Vehicle(4, None), Vehicle(5, None)  # type: ignore[arg-type]  # nothing is sent here
    assert np.isnan(a.row).all()   # nothing heard yet
    a.on_message(_received(lambda e: _position(e, 1000, -353632620, 1491652370, 150, -250, 9000)), 10.0, 10.0)
    a.on_message(_received(lambda e: e.vfr_hud_encode(21.5, 20.0, 90, 50, 120.0, 0.0)), 10.1, 10.1)
    row = dict(zip(REPORT_COLUMNS, a.row))
    p = a.position
    assert (row["lat_deg"], row["lon_deg"]) == (-35.363262, 149.165237)
    assert (row["vn_mps"], row["ve_mps"], row["heading_deg"], row["rel_alt_m"]) == (1.5, -2.5, 90.0, 120.0)
    assert row["t_s"] == p.t_s and row["airspeed_mps"] == 21.5 and math.isnan(row["heading_rate_rps"])
    rows = report_rows([b, a])
    assert np.isnan(rows[0]).all() and np.array_equal(rows[1], a.row, equal_nan=True)
    # from now on each vehicle writes into the fleet's array
    b.on_message(_received(lambda e: _position(e, 2000, -353632620, 1491652370, 0, 0, 65535), 5), 11.0, 11.0)
    b.on_message(_received(lambda e: e.attitude_encode(2000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25), 5), 11.0, 11.0)
    assert rows[0][REPORT_COLUMNS.index("heading_deg")] == 0.0   # no heading sent (UINT16_MAX): 0
    assert rows[0][REPORT_COLUMNS.index("heading_rate_rps")] == 0.25   # level: the body yaw rate
    a.on_message(_received(lambda e: e.vfr_hud_encode(18.0, 17.0, 90, 50, 120.0, 0.0)), 12.0, 12.0)
    assert rows[1][REPORT_COLUMNS.index("airspeed_mps")] == 18.0
