"""Heading/course conventions and ENU <-> WGS84 conversions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.geo import course_rad_to_heading_deg, enu_to_geodetic, geodetic_to_enu, heading_deg_to_course_rad, wrap_pi


@pytest.mark.parametrize(
    ("heading_deg", "course_rad"),
    [(0, np.pi / 2), (90, 0.0), (180, -np.pi / 2), (270, np.pi), (45, np.pi / 4), (360, np.pi / 2)],
)
def test_compass_heading_to_enu_course(heading_deg: float, course_rad: float) -> None:
    assert float(heading_deg_to_course_rad(heading_deg)) == pytest.approx(course_rad)


@settings(max_examples=200, deadline=None)
@given(st.floats(-720, 720, allow_nan=False))
def test_heading_round_trip(h: float) -> None:
    back = float(course_rad_to_heading_deg(heading_deg_to_course_rad(h)))
    assert 0 <= back < 360
    assert (back - h) % 360 == pytest.approx(0, abs=1e-9) or (back - h) % 360 == pytest.approx(360, abs=1e-9)


def test_wrap_pi_range() -> None:
    a = wrap_pi(np.linspace(-10, 10, 1001))
    assert (a > -np.pi).all() and (a <= np.pi).all()
    assert float(wrap_pi(-np.pi)) == pytest.approx(np.pi)


@pytest.mark.parametrize(("lat0", "lon0"), [(55.8721, -4.2882), (89.99, 10.0), (-89.5, 0.0), (0.0, 179.999), (10.0, -179.999)])
def test_enu_round_trip_including_poles_and_antimeridian(lat0: float, lon0: float) -> None:
    e = np.array([0.0, 500.0, -500.0, 1000.0])
    n = np.array([0.0, 700.0, 300.0, -800.0])
    u = np.array([0.0, 100.0, 100.0, 50.0])
    lat, lon, alt = enu_to_geodetic(e, n, u, lat0_deg=lat0, lon0_deg=lon0, alt0_m=0.0)
    assert ((lon >= -180) & (lon < 180)).all()
    assert ((lat >= -90) & (lat <= 90)).all()
    e2, n2, u2 = geodetic_to_enu(lat, lon, alt, lat0_deg=lat0, lon0_deg=lon0, alt0_m=0.0)
    assert np.allclose(e2, e, atol=1e-3) and np.allclose(n2, n, atol=1e-3) and np.allclose(u2, u, atol=1e-3)


def test_north_is_north() -> None:
    lat, lon, _ = enu_to_geodetic(0.0, 1000.0, 0.0, lat0_deg=55.0, lon0_deg=-4.0, alt0_m=0.0)
    assert float(lat) > 55.0 and float(lon) == pytest.approx(-4.0, abs=1e-9)
    lat, lon, _ = enu_to_geodetic(1000.0, 0.0, 0.0, lat0_deg=55.0, lon0_deg=-4.0, alt0_m=0.0)
    assert float(lon) > -4.0
