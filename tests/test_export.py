"""File exports: QGC .plan, QGC WPL 110 (read back by pymavlink), GeoJSON, PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil, mavwp

from gcs_planner import export
from gcs_planner.model import (
    Airframe,
    Area,
    Building,
    Camera,
    Group,
    Grouping,
    Origin,
    PlannerSettings,
    Scenario,
    Tracks,
    VehicleState,
)
from gcs_planner.planning.missions import build_mission
from gcs_planner.planning.transition import CircleSpec, plan_transition

AIRFRAME = Airframe(speed_min_m_s=20.0, speed_max_m_s=30.0, turn_radius_min_m=200.0, altitude_m=100.0)


def _scene(origin: Origin = Origin(lat_deg=55.8721, lon_deg=-4.2882)):
    vehicles = (
        VehicleState(id=1, sysid=1, position_m=(0.0, 180.0), course_rad=0.0, speed_m_s=25.0, alt_m=100.0),
        VehicleState(id=2, sysid=2, position_m=(0.0, 220.0), course_rad=0.0, speed_m_s=25.0, alt_m=100.0),
    )
    tracks = Tracks(
        ids=np.arange(6), positions_m=np.array([[50, 50], [60, 80], [90, 40], [400, 600], [420, 640], [450, 610.0]]),
        velocities_m_s=np.zeros((6, 2)),
    )
    scenario = Scenario(
        name="t", origin=origin, area=Area(x_min_m=0, x_max_m=500, y_min_m=0, y_max_m=700),
        buildings=(Building(footprint_m=np.array([[200, 200], [260, 200], [260, 250], [200, 250.0]]), height_m=30.0, name="b0"),),
        airframe=AIRFRAME, camera=Camera(fov_deg=120, range_max_m=800), vehicles=vehicles, targets=tracks,
        planner=PlannerSettings(groups=2, regroup_period_s=60),
    )
    grouping = Grouping(
        groups=(
            Group(id=0, target_ids=(0, 1, 2), members=(0, 1, 2), centroid_m=(66.7, 56.7)),
            Group(id=1, target_ids=(3, 4, 5), members=(3, 4, 5), centroid_m=(423.3, 616.7)),
        ),
        modularity=0.5, edges=np.zeros((0, 2)), graph="delaunay", stop_reason="reached_groups", n_requested=2, refined=True,
    )
    circles = [
        CircleSpec(center_m=(66.7, 56.7), radius_m=220.0, altitude_m=100.0, direction="ccw"),
        CircleSpec(center_m=(423.3, 616.7), radius_m=250.0, altitude_m=110.0, direction="cw"),
    ]
    transitions = [plan_transition(v, c, AIRFRAME) for v, c in zip(vehicles, circles, strict=True)]
    return scenario, tracks, grouping, circles, transitions


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_wpl_round_trips_through_pymavlink(tmp_path: Path, flavour: str) -> None:
    scenario, _, _, circles, transitions = _scene()
    missions = {t.vehicle_id: build_mission(t, c, scenario.origin, flavour) for t, c in zip(transitions, circles, strict=True)}  # type: ignore[arg-type]
    paths = export.write_wpl_files(tmp_path, missions)
    assert [p.name for p in paths] == ["vehicle1.waypoints", "vehicle2.waypoints"]
    for p, (vid, items) in zip(paths, sorted(missions.items()), strict=True):
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(p)) == len(items)
        for it in items:
            w = loader.wp(it.seq)
            assert w.command == it.command and w.seq == it.seq and w.autocontinue == it.autocontinue
            assert w.x == pytest.approx(it.lat_deg, abs=1e-7) and w.y == pytest.approx(it.lon_deg, abs=1e-7)
            assert w.z == pytest.approx(it.z, abs=1e-3) and w.param3 == pytest.approx(it.param3)
            expected = {6: mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 0: mavutil.mavlink.MAV_FRAME_GLOBAL}[it.frame]
            assert w.frame == expected


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_qgc_plan_round_trip(tmp_path: Path, flavour: str) -> None:
    scenario, _, _, circles, transitions = _scene(Origin(lat_deg=-33.9, lon_deg=179.999, alt_m=12.0))
    missions = {t.vehicle_id: build_mission(t, c, scenario.origin, flavour) for t, c in zip(transitions, circles, strict=True)}  # type: ignore[arg-type]
    paths = export.write_qgc_plans(tmp_path, missions, flavour, scenario.origin)  # type: ignore[arg-type]
    for p, (vid, items) in zip(paths, sorted(missions.items()), strict=True):
        doc = json.loads(p.read_text())
        assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2
        assert doc["mission"]["firmwareType"] == (3 if flavour == "ardupilot" else 12)
        assert doc["mission"]["vehicleType"] == 1
        body = items[1:] if flavour == "ardupilot" else items
        assert doc["mission"]["plannedHomePosition"] == pytest.approx([-33.9, 179.999, 12.0], abs=1e-7)
        got = doc["mission"]["items"]
        assert len(got) == len(body)
        for g, it in zip(got, body, strict=True):
            assert g["type"] == "SimpleItem" and g["command"] == it.command
            lat, lon, alt = g["params"][4:]
            assert round(lat * 1e7) == it.x and round(lon * 1e7) == it.y and alt == it.z
            assert -180 <= lon < 180
            assert g["params"][2] == it.param3


def test_geojson_has_every_layer(tmp_path: Path) -> None:
    scenario, tracks, grouping, circles, transitions = _scene()
    doc = export.scene_geojson(scenario, tracks, grouping, circles, transitions)
    p = export.write_geojson(tmp_path / "scene.geojson", doc)
    back = json.loads(p.read_text())
    kinds = [f["properties"]["kind"] for f in back["features"]]
    assert kinds.count("building") == 1 and kinds.count("target") == 6 and kinds.count("centroid") == 2
    assert kinds.count("circle") == 2 and kinds.count("circle_center") == 2 and kinds.count("transition") == 2
    for f in back["features"]:
        coords = np.array(f["geometry"]["coordinates"], dtype=float).reshape(-1, 2)
        assert np.all(np.abs(coords[:, 0] - (-4.2882)) < 0.05) and np.all(np.abs(coords[:, 1] - 55.8721) < 0.05)
        if f["geometry"]["type"] == "Polygon":
            ring = f["geometry"]["coordinates"][0]
            assert ring[0] == ring[-1]
    groups = {f["properties"]["target_id"]: f["properties"]["group"] for f in back["features"] if f["properties"]["kind"] == "target"}
    assert groups == {0: 0, 1: 0, 2: 0, 3: 1, 4: 1, 5: 1}
    path = next(f for f in back["features"] if f["properties"]["kind"] == "transition" and f["properties"]["vehicle"] == 1)
    assert path["properties"]["join_time_s"] == pytest.approx(transitions[0].join_time_s)


def test_plot_writes_a_png(tmp_path: Path) -> None:
    scenario, tracks, grouping, circles, transitions = _scene()
    p = export.plot_scene(tmp_path / "out" / "scene.png", scenario, tracks, grouping, circles, transitions)
    data = p.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_circle_ring_is_the_circle() -> None:
    ring = export._circle_ring(CircleSpec(center_m=(10.0, -5.0), radius_m=300.0, altitude_m=100.0))
    assert np.allclose(np.hypot(ring[:, 0] - 10.0, ring[:, 1] + 5.0), 300.0)
    assert math.isclose(ring[0, 0], ring[-1, 0]) and math.isclose(ring[0, 1], ring[-1, 1])
