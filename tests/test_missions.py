"""Mission items from a transition and a loiter circle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.errors import InputError
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mav_enums import (
    MAV_CMD_DO_LAND_START,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
)
from gcs_planner.model import Airframe, Origin, VehicleState
from gcs_planner.planning.missions import (
    Landing,
    build_mission,
    l1_distance_m,
    to_degE7,
    waypoint_positions,
)
from gcs_planner.planning.transition import CircleSpec, TransitionSettings, plan_transition

AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)
GLASGOW = Origin(lat_deg=55.8721, lon_deg=-4.2882, alt_m=10.0)


def _transition(direction: str = "ccw", method: str = "dubins", start: tuple[float, float, float] = (-900.0, 300.0, 2.5)):
    circle = CircleSpec(center_m=(200.0, -100.0), radius_m=250.0, altitude_m=120.0, direction=direction)  # type: ignore[arg-type]
    v = VehicleState(id=3, sysid=3, position_m=start[:2], course_rad=start[2], speed_m_s=25.0, alt_m=100.0)
    return plan_transition(v, circle, AIRFRAME, TransitionSettings(method=method)), circle  # type: ignore[arg-type]


@pytest.mark.parametrize("direction,sign", [("cw", 1.0), ("ccw", -1.0)])
def test_loiter_radius_sign_and_fields(direction: str, sign: float) -> None:
    tr, circle = _transition(direction)
    items = build_mission(tr, circle, GLASGOW, "ardupilot")
    assert [it.seq for it in items] == list(range(len(items)))
    home, loiter = items[0], items[-1]
    assert home.command == MAV_CMD_NAV_WAYPOINT and home.frame == MAV_FRAME_GLOBAL
    assert (home.x, home.y) == (558_721_000, -42_882_000) and home.z == 10.0
    assert loiter.command == MAV_CMD_NAV_LOITER_UNLIM and loiter.param3 == sign * 250.0
    # absolute (AMSL): the origin's 10 m plus the planned 120 m, whatever the aircraft's home
    assert loiter.frame == MAV_FRAME_GLOBAL_INT and loiter.z == 130.0
    lat, lon, _ = enu_to_geodetic(200.0, -100.0, 0.0, lat0_deg=GLASGOW.lat_deg, lon0_deg=GLASGOW.lon_deg, alt0_m=10.0)
    assert loiter.x == round(float(lat) * 1e7) and loiter.y == round(float(lon) * 1e7)
    wps = items[1:-1]
    assert wps and all(w.command == MAV_CMD_NAV_WAYPOINT and w.frame == MAV_FRAME_GLOBAL_INT for w in wps)
    assert all(w.z == 130.0 and w.autocontinue == 1 and w.current == 0 for w in items[1:])
    assert set(items[1].to_json()) >= {"seq", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z", "autocontinue"}


def test_px4_has_no_home_and_ends_with_a_landing() -> None:
    tr, circle = _transition()
    land = Landing(position_m=(-300.0, -50.0), approach_m=(-900.0, -50.0), approach_alt_m=50.0)
    items = build_mission(tr, circle, GLASGOW, "px4", landing=land)
    cmds = [it.command for it in items]
    assert items[0].frame == MAV_FRAME_GLOBAL_INT and items[0].command == MAV_CMD_NAV_WAYPOINT
    assert cmds[-4:] == [MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_DO_LAND_START, MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND]
    assert all(it.frame == MAV_FRAME_GLOBAL_INT and it.z == 130.0 for it in items[:-3])
    # the landing stays above home (approach_alt_m is above home; touchdown on home's ground);
    # PX4 takes DO_LAND_START only in MAV_FRAME_MISSION
    assert items[-3].frame == MAV_FRAME_MISSION
    assert items[-2].frame == items[-1].frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert items[-2].z == 50.0 and items[-1].z == 0.0
    lat, lon, _ = enu_to_geodetic(-300.0, -50.0, 0.0, lat0_deg=GLASGOW.lat_deg, lon0_deg=GLASGOW.lon_deg, alt0_m=10.0)
    assert items[-1].x == round(float(lat) * 1e7) and items[-1].y == round(float(lon) * 1e7)
    ardu = build_mission(tr, circle, GLASGOW, "ardupilot")
    assert len(items) == len(ardu) - 1 + 3


@settings(max_examples=40, deadline=None)
@given(
    alt0_m=st.floats(-400.0, 5000.0, allow_nan=False),
    altitude_m=st.floats(20.0, 3000.0, allow_nan=False),
    flavour=st.sampled_from(["ardupilot", "px4"]),
)
def test_every_flown_item_is_at_origin_alt_plus_the_planned_altitude(alt0_m: float, altitude_m: float, flavour: str) -> None:
    """Waypoints and loiter in MAV_FRAME_GLOBAL_INT at origin.alt_m + altitude (AMSL), so the
    height flown above the origin does not depend on the elevation of the aircraft's home."""
    tr, circle = _transition()
    circle = CircleSpec(center_m=circle.center_m, radius_m=circle.radius_m, altitude_m=altitude_m, direction=circle.direction)
    origin = Origin(lat_deg=GLASGOW.lat_deg, lon_deg=GLASGOW.lon_deg, alt_m=alt0_m)
    items = build_mission(tr, circle, origin, flavour)  # type: ignore[arg-type]
    flown = [it for it in items if it.command in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM) and it.seq > 0]
    flown = flown[: [it.command for it in flown].index(MAV_CMD_NAV_LOITER_UNLIM) + 1]  # not PX4's landing approach
    assert len(flown) >= 2
    for it in flown:
        assert it.frame == MAV_FRAME_GLOBAL_INT
        assert it.z == pytest.approx(alt0_m + altitude_m, abs=1e-9)


def test_waypoints_follow_the_path_at_the_l1_spacing() -> None:
    for method in ("dubins", "tree"):
        tr, _ = _transition(method=method)
        wps = waypoint_positions(tr)
        l1 = l1_distance_m(25.0)
        assert l1 == pytest.approx(17 * 0.75 * 25 / math.pi)
        assert np.allclose(wps[-1], tr.states[-1, 1:3])
        # Chords never exceed the path between them, and no waypoint is far from the path.
        assert np.all(np.hypot(*np.diff(np.vstack([tr.states[0, 1:3], wps]), axis=0).T) <= tr.join_time_s * 25 + 1e-6)
        dense = tr.states[:, 1:3]
        gaps = np.min(np.hypot(*(wps[:, None, :] - dense[None, :, :]).transpose(2, 0, 1)), axis=1)
        assert np.all(gaps <= 25.0)  # the states are 25 m apart: waypoints lie on the path
        # Successive waypoints on arcs are no more than L1 apart (by arc length).
        assert len(wps) >= math.ceil(sum(tr.pieces[tr.pieces[:, 1] != 0, 0]) / l1) - 1


def test_instant_join_has_only_the_loiter() -> None:
    circle = CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=100.0, direction="ccw")
    v = VehicleState(id=1, sysid=1, position_m=(250.0, 0.0), course_rad=math.pi / 2, speed_m_s=25.0, alt_m=100.0)
    tr = plan_transition(v, circle, AIRFRAME)
    items = build_mission(tr, circle, GLASGOW, "ardupilot")
    assert [it.command for it in items] == [MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM]


@pytest.mark.parametrize(
    "origin",
    [
        Origin(lat_deg=89.995, lon_deg=30.0),
        Origin(lat_deg=-89.99, lon_deg=-120.0),
        Origin(lat_deg=10.0, lon_deg=179.995),
        Origin(lat_deg=-40.0, lon_deg=-179.999),
    ],
)
def test_pole_and_antimeridian_origins_give_valid_coordinates(origin: Origin) -> None:
    tr, circle = _transition(start=(-1500.0, 1200.0, 0.0))
    items = build_mission(tr, circle, origin, "px4")
    for it in items:
        assert -900_000_000 <= it.x <= 900_000_000
        assert -1_800_000_000 <= it.y < 1_800_000_000
    # The loiter centre round-trips to its ENU position.
    from gcs_planner.geo import geodetic_to_enu

    e, n, _ = geodetic_to_enu(items[-4].lat_deg, items[-4].lon_deg, 0.0,
                              lat0_deg=origin.lat_deg, lon0_deg=origin.lon_deg, alt0_m=origin.alt_m)
    assert float(e) == pytest.approx(200.0, abs=0.05) and float(n) == pytest.approx(-100.0, abs=0.05)


def test_degE7_wraps_and_clips() -> None:
    x, y = to_degE7(np.array([90.0000001, -12.34567891]), np.array([179.99999999, 180.0]))
    assert x.tolist() == [900_000_000, -123_456_789]
    assert y.tolist() == [-1_800_000_000, -1_800_000_000]


def test_bad_flavour_and_circle() -> None:
    tr, circle = _transition()
    with pytest.raises(InputError):
        build_mission(tr, circle, GLASGOW, "inav")  # type: ignore[arg-type]
    with pytest.raises(InputError):
        build_mission(tr, CircleSpec(center_m=(0.0, 0.0), radius_m=250.0, altitude_m=math.nan), GLASGOW)
