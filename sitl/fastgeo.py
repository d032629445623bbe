"""Scalar ENU -> WGS84 for per-message telemetry (pure, math only).

pymap3d (through :mod:`gcs_planner.geo`) is exact and vectorised but costs
about 0.3 ms per call; telemetry converts one aircraft at a time, hundreds of
times per simulated second.  This converter precomputes the origin and uses
Bowring's closed form, which agrees with pymap3d to well under a millimetre
near the ground (``tests/test_sitl_world.py`` checks it).
"""

from __future__ import annotations

__all__ = ["EnuToGeodetic"]

import math

_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)
_B = _A * (1.0 - _F)
_EP2 = _E2 / (1.0 - _E2)


class EnuToGeodetic:
    """ENU metres about a fixed origin to latitude, longitude (deg) and altitude (m)."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float) -> None:
        phi, lam = math.radians(lat0_deg), math.radians(lon0_deg)
        self._sp, self._cp = math.sin(phi), math.cos(phi)
        self._sl, self._cl = math.sin(lam), math.cos(lam)
        n = _A / math.sqrt(1.0 - _E2 * self._sp**2)
        self._x0 = (n + alt0_m) * self._cp * self._cl
        self._y0 = (n + alt0_m) * self._cp * self._sl
        self._z0 = (n * (1.0 - _E2) + alt0_m) * self._sp

    def __call__(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        sp, cp, sl, cl = self._sp, self._cp, self._sl, self._cl
        x = self._x0 - sl * east_m - sp * cl * north_m + cp * cl * up_m
        y = self._y0 + cl * east_m - sp * sl * north_m + cp * sl * up_m
        z = self._z0 + cp * north_m + sp * up_m
        p = math.hypot(x, y)
        theta = math.atan2(z * _A, p * _B)
        st, ct = math.sin(theta), math.cos(theta)
        phi = math.atan2(z + _EP2 * _B * st**3, p - _E2 * _A * ct**3)
        lam = math.atan2(y, x)
        sphi = math.sin(phi)
        n = _A / math.sqrt(1.0 - _E2 * sphi * sphi)
        h = p / math.cos(phi) - n
        lon = math.degrees(lam)
        lon = (lon + 180.0) % 360.0 - 180.0
        return math.degrees(phi), lon, h
