"""Geodetic <-> local east/north, once, at the edge (MAVLink positions are lat/lon).

A local tangent plane around a home point, equirectangular on the WGS-84 radius
of curvature: over a few kilometres its error is centimetres, far below GPS noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

A_M = 6378137.0            # WGS-84 semi-major axis
E2 = 6.69437999014e-3      # WGS-84 first eccentricity squared


@dataclass(frozen=True)
class LocalFrame:
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    @property
    def _radii(self) -> tuple[float, float]:
        s = math.sin(math.radians(self.lat_deg))
        w = math.sqrt(1.0 - E2 * s * s)
        north = A_M * (1.0 - E2) / w ** 3           # meridional radius
        east = A_M / w * math.cos(math.radians(self.lat_deg))  # parallel's radius
        return north, east

    def to_local(self, lat_deg, lon_deg):
        """(east_m, north_m) of a point; works on floats or numpy arrays."""
        rn, re = self._radii
        return (re * (lon_deg - self.lon_deg) * math.pi / 180.0,
                rn * (lat_deg - self.lat_deg) * math.pi / 180.0)

    def to_global(self, east_m, north_m):
        """(lat_deg, lon_deg) of a local point; floats or numpy arrays."""
        rn, re = self._radii
        return (self.lat_deg + north_m / rn * 180.0 / math.pi,
                self.lon_deg + east_m / re * 180.0 / math.pi)
