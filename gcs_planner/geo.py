"""Coordinate and heading conventions, in one place.

* Inside the code positions are local ENU metres (x east, y north, z up) about
  the config's ``origin``; latitude and longitude appear only at the edges.
* Configs and MAVLink give headings as compass degrees (clockwise from north,
  ``heading_deg``); the code uses ``course_rad``, counter-clockwise from +x
  (east), the paper's ``phi = atan2(v_y, v_x)``, wrapped to ``(-pi, pi]``.

The geodetic conversions use pymap3d's WGS84 ENU transforms.
"""

from __future__ import annotations

__all__ = [
    "course_rad_to_heading_deg",
    "enu_to_geodetic",
    "geodetic_to_enu",
    "heading_deg_to_course_rad",
    "wrap_pi",
]

import numpy as np
import numpy.typing as npt
import pymap3d

ArrayLike = npt.ArrayLike


def wrap_pi(angle_rad: ArrayLike) -> np.ndarray:
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    angle_rad : array_like of float, rad

    Returns
    -------
    ndarray of float, rad, same shape
    """
    a = np.asarray(angle_rad, dtype=float)
    wrapped = np.mod(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped == -np.pi, np.pi, wrapped)


def heading_deg_to_course_rad(heading_deg: ArrayLike) -> np.ndarray:
    """Compass heading (degrees clockwise from north) to ENU course (rad, CCW from east).

    ``0 deg`` (north) is ``pi/2``; ``90 deg`` (east) is ``0``.
    """
    return wrap_pi(np.pi / 2.0 - np.radians(np.asarray(heading_deg, dtype=float)))


def course_rad_to_heading_deg(course_rad: ArrayLike) -> np.ndarray:
    """ENU course (rad, CCW from east) to compass heading in ``[0, 360)`` degrees."""
    h = np.mod(90.0 - np.degrees(np.asarray(course_rad, dtype=float)), 360.0)
    return np.where(h >= 360.0, 0.0, h)


def enu_to_geodetic(
    east_m: ArrayLike,
    north_m: ArrayLike,
    up_m: ArrayLike,
    *,
    lat0_deg: float,
    lon0_deg: float,
    alt0_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local ENU metres to WGS84 latitude, longitude (deg) and altitude (m).

    Longitudes are wrapped to ``[-180, 180)`` so an origin near the antimeridian
    gives valid MAVLink coordinates on both sides of it.

    Parameters
    ----------
    east_m, north_m, up_m : array_like of float, ENU m, broadcastable
    lat0_deg, lon0_deg, alt0_m : the ENU origin

    Returns
    -------
    lat_deg, lon_deg, alt_m : ndarray of float
    """
    lat, lon, alt = pymap3d.enu2geodetic(
        np.asarray(east_m, dtype=float),
        np.asarray(north_m, dtype=float),
        np.asarray(up_m, dtype=float),
        lat0_deg,
        lon0_deg,
        alt0_m,
    )
    lon = np.mod(np.asarray(lon, dtype=float) + 180.0, 360.0) - 180.0
    return np.asarray(lat, dtype=float), lon, np.asarray(alt, dtype=float)


def geodetic_to_enu(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    alt_m: ArrayLike,
    *,
    lat0_deg: float,
    lon0_deg: float,
    alt0_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WGS84 latitude, longitude (deg) and altitude (m) to local ENU metres.

    Returns
    -------
    east_m, north_m, up_m : ndarray of float
    """
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, dtype=float),
        np.asarray(lon_deg, dtype=float),
        np.asarray(alt_m, dtype=float),
        lat0_deg,
        lon0_deg,
        alt0_m,
    )
    return np.asarray(e, dtype=float), np.asarray(n, dtype=float), np.asarray(u, dtype=float)
