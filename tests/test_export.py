"""File exports: QGC .plan, QGC WPL 110 (read back by pymavlink), GeoJSON, PNG."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil, mavwp

from gcs_planner import exports as export
from gcs_planner.model import (
    Airframe,
    Area,
    Building,
    Camera,
    Group,
    Grouping,
    Origin,
    Tracks,
    VehicleState,
)
from gcs_planner.scenario import Scenario
from gcs_planner.settings import PlannerSettings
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
            expected = {
                5: mavutil.mavlink.MAV_FRAME_GLOBAL,  # absolute: alt above mean sea level
                0: mavutil.mavlink.MAV_FRAME_GLOBAL,  # ArduPilot's home
                6: mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,  # PX4's landing, above home
                2: mavutil.mavlink.MAV_FRAME_MISSION,  # PX4's DO_LAND_START
            }[it.frame]
            assert w.frame == expected
            if it.command == mavutil.mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                # the circle's planned altitude above the origin, as metres above mean sea level
                c = circles[[t.vehicle_id for t in transitions].index(vid)]
                assert w.frame == mavutil.mavlink.MAV_FRAME_GLOBAL and w.z == pytest.approx(scenario.origin.alt_m + c.altitude_m)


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
        assert doc["mission"]["globalPlanAltitudeMode"] == 0  # mixed: each item says its own
        for g, it in zip(got, body, strict=True):
            assert g["type"] == "SimpleItem" and g["command"] == it.command
            lat, lon, alt = g["params"][4:]
            assert round(lat * 1e7) == it.x and round(lon * 1e7) == it.y and alt == it.z
            # QGroundControl's AltitudeMode says what the frame says: 2 above mean sea level, 1 above home
            assert (g["frame"], g["AltitudeMode"], g["Altitude"]) == {5: (0, 2, it.z), 6: (3, 1, it.z), 2: (2, 1, it.z)}[it.frame]
            if it.command == 17:
                c = circles[[t.vehicle_id for t in transitions].index(vid)]
                assert g["Altitude"] == pytest.approx(12.0 + c.altitude_m)  # origin.alt_m + planned altitude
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
    ring = export.circle_ring(CircleSpec(center_m=(10.0, -5.0), radius_m=300.0, altitude_m=100.0))
    assert np.allclose(np.hypot(ring[:, 0] - 10.0, ring[:, 1] + 5.0), 300.0)
    assert math.isclose(ring[0, 0], ring[-1, 0]) and math.isclose(ring[0, 1], ring[-1, 1])


# --------------------------------------------------------------------------- GeoJSON read back as city.geojson, plan.png

import time  # noqa: E402

import yaml  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402

from gcs_planner.config.loader import load_scenario  # noqa: E402
from gcs_planner.geo import enu_to_geodetic  # noqa: E402
from gcs_planner.planning.pipeline import build_plan  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"


def _config(tmp_path: Path, name: str, **changes: object) -> Path:
    doc = yaml.safe_load(PAPER.read_text())
    for dotted, value in changes.items():
        *head, last = dotted.split("__")
        node = doc
        for k in head:
            node = node.setdefault(k, {})
        node[last] = value
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _plan(path: Path):
    s = load_scenario(path)
    return s, build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(s.planner.seed), clock=time.perf_counter)


def test_plan_geojson_reads_back_as_the_city(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    s, plan = _plan(PAPER)
    doc = export.scene_geojson(s, plan.tracks, plan.grouping, plan.circles, plan.transitions)
    export.write_geojson(tmp_path / "scene.geojson", doc)
    cfg = _config(tmp_path, "back", city__random__count=0, city__geojson="scene.geojson")
    with caplog.at_level("INFO", logger="gcs_planner.config.loader"):
        back = load_scenario(cfg)
    assert len(back.buildings) == len(s.buildings) == 40
    for b0, b1 in zip(s.buildings, back.buildings, strict=True):
        assert b1.height_m == pytest.approx(b0.height_m, abs=1e-9)
        assert b1.footprint_m.shape == b0.footprint_m.shape
        assert np.abs(b1.footprint_m - b0.footprint_m).max() < 0.03  # a few cm
    others = len(doc["features"]) - 40
    lines = [r for r in caplog.records if "not buildings" in r.getMessage()]
    assert len(lines) == 1 and lines[0].levelname == "INFO" and f"skipped {others} feature(s)" in lines[0].getMessage()
    assert not any("skipped" in w for w in back.warnings)  # our own layers are not a warning
    b = next(f for f in doc["features"] if f["properties"]["kind"] == "building")
    assert b["properties"]["height"] == b["properties"]["height_m"]


def _ring(xy: list[tuple[float, float]]) -> list[list[float]]:
    e, n = np.array(xy + xy[:1], dtype=float).T
    lat, lon, _ = enu_to_geodetic(e, n, np.zeros(len(e)), lat0_deg=55.8721, lon0_deg=-4.2882, alt0_m=0.0)
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


def test_city_geojson_keeps_a_courtyard_and_sorts_features(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    outer = [(100.0, 100.0), (160.0, 100.0), (160.0, 160.0), (100.0, 160.0)]
    hole = [(120.0, 120.0), (120.0, 140.0), (140.0, 140.0), (140.0, 120.0)]
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"height": 20}, "geometry": {"type": "Polygon", "coordinates": [_ring(outer), _ring(hole)]}},
        {"type": "Feature", "properties": {"kind": "building", "height_m": 12.5},
         "geometry": {"type": "Polygon", "coordinates": [_ring([(300.0, 300.0), (320.0, 300.0), (320.0, 330.0)])]}},
        {"type": "Feature", "properties": {"kind": "circle", "group": -2},
         "geometry": {"type": "Polygon", "coordinates": [_ring([(0.0, 0.0), (400.0, 0.0), (400.0, 400.0)])]}},
        {"type": "Feature", "properties": {"kind": "target"}, "geometry": {"type": "Point", "coordinates": _ring([(5.0, 5.0)])[0]}},
        {"type": "Feature", "properties": {"name": "a road"},
         "geometry": {"type": "LineString", "coordinates": _ring([(0.0, 0.0), (50.0, 0.0)])}},
    ]}
    (tmp_path / "city.geojson").write_text(json.dumps(fc))
    cfg = _config(tmp_path, "court", city__random__count=0, city__geojson="city.geojson")
    with caplog.at_level("INFO", logger="gcs_planner.config.loader"):
        s = load_scenario(cfg)
    from shapely.geometry import Point, Polygon
    from shapely.ops import unary_union

    court = [b for b in s.buildings if b.name.startswith("geojson features[0]")]
    assert len(court) >= 2 and all(b.height_m == 20 for b in court)
    union = unary_union([Polygon(b.footprint_m) for b in court])
    assert union.area == pytest.approx(60 * 60 - 20 * 20, rel=1e-4)
    assert not union.contains(Point(130, 130)) and union.contains(Point(110, 110))  # the courtyard is open ground
    other = [b for b in s.buildings if b.name == "geojson features[1]"]
    assert len(other) == 1 and other[0].height_m == 12.5  # kind building, height_m only (an older export)
    assert len(s.buildings) == len(court) + 1  # the circle polygon is not a building
    info = [r.getMessage() for r in caplog.records if "not buildings" in r.getMessage()]
    assert info == [f"{tmp_path / 'city.geojson'}: skipped 2 feature(s) that are not buildings (kind: 1 circle, 1 target)"]
    assert any("skipped 1 feature(s) that are not a Polygon" in w for w in s.warnings)  # the foreign road: a warning


def _legend_texts(fig) -> list[str]:
    assert len(fig.legends) == 1
    return [t.get_text() for t in fig.legends[0].get_texts()]


def _drawn_circles(ax) -> list[tuple[np.ndarray, float, tuple[float, ...]]]:
    """Closed polylines of the axes that are circles: (centre, radius, colour)."""
    out = []
    for line in ax.get_lines():
        xy = np.asarray(line.get_xydata(), dtype=float)
        if len(xy) < 20 or not np.allclose(xy[0], xy[-1]):
            continue
        c = xy[:-1].mean(axis=0)
        r = np.hypot(*(xy - c).T)
        if np.ptp(r) < 1e-6 * r.mean():
            out.append((c, float(r.mean()), to_rgba(line.get_color())))
    return out


def _check_aircraft(fig, plan, circle_color) -> None:
    ax = fig.axes[0]
    texts = _legend_texts(fig)
    drawn = _drawn_circles(ax)
    circle_of = {c.group: c for c in plan.circles}
    labels = {t.get_text(): t for t in ax.texts}
    boxes = []
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    transitions = {t.vehicle_id: t for t in plan.transitions}
    colors = []
    for a in plan.assignment.assignments:
        c = circle_of[a.group_id]
        hits = [d for d in drawn if np.allclose(d[0], c.center_m, atol=1e-6) and d[1] == pytest.approx(c.radius_m)]
        assert hits, f"the circle of UAV {a.vehicle_id} (group {a.group_id}) is not drawn"
        assert to_rgba(circle_color(a.group_id)) == hits[0][2]
        label = labels[f"UAV {a.vehicle_id}"]
        want = transitions[a.vehicle_id].states[:, 1:3]
        path = next(ln for ln in ax.get_lines() if ln.get_xydata().shape == want.shape and np.allclose(ln.get_xydata(), want))
        assert to_rgba(label.get_color()) == to_rgba(path.get_color())  # one colour per aircraft, label and path
        colors.append(to_rgba(path.get_color()))
        assert any(t.startswith(f"UAV {a.vehicle_id} to ") for t in texts)
        boxes.append(label.get_window_extent(renderer))
    assert len(set(colors)) == len(colors)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i].overlaps(boxes[j]), "aircraft labels overlap"


def test_plan_png_shared_layout(tmp_path: Path) -> None:
    s, plan = _plan(PAPER)
    assert plan.layout == "shared"
    fig = export.scene_figure(s, plan.tracks, plan.grouping, plan.circles, plan.transitions, assignments=plan.assignment.assignments)
    texts = _legend_texts(fig)
    for g in plan.grouping.groups:
        assert f"group {g.id}: {len(g.target_ids)} targets" in texts
    assert {"group centroid", "operational area"} <= set(texts)
    shared = [t for t in texts if t.startswith("shared circle")]
    assert shared == ["shared circle, r 400 m ccw"]
    group_colors = {to_rgba(c) for c in fig.axes[0].collections[1].get_facecolors().tolist()}
    _check_aircraft(fig, plan, lambda gid: "k")
    assert to_rgba("k") not in group_colors  # the shared circle has its own colour
    assert fig.axes[1].get_ylabel() == "building height, m"  # the colour bar


def test_plan_png_groups_layout(tmp_path: Path) -> None:
    s, plan = _plan(_config(tmp_path, "groups", planner__loiter__layout="groups"))
    assert plan.layout == "groups" and len(plan.circles) == 3
    fig = export.scene_figure(s, plan.tracks, plan.grouping, plan.circles, plan.transitions, assignments=plan.assignment.assignments)
    texts = _legend_texts(fig)
    for c in plan.circles:
        assert any(t.startswith(f"group {c.group}: ") and t.endswith(f"circle r {c.radius_m:.0f} m {c.direction}") for t in texts)
    scatter = fig.axes[0].collections[1]
    labels = plan.grouping.labels(len(plan.tracks))
    point_color = {int(lbl): to_rgba(col) for lbl, col in zip(labels, scatter.get_facecolors().tolist(), strict=True)}
    _check_aircraft(fig, plan, lambda gid: point_color[gid])  # a group's circle in its targets' colour


def test_plan_png_without_targets_draws_the_area_circle(tmp_path: Path) -> None:
    cfg = _config(tmp_path, "none", targets_random__count=0)
    s, plan = _plan(cfg)
    assert [c.group for c in plan.circles] == [-1] and len(plan.transitions) == 3
    fig = export.scene_figure(s, plan.tracks, plan.grouping, plan.circles, plan.transitions,
                              assignments=plan.assignment.assignments)
    assert any(t.startswith("circle over the area centre (no targets)") for t in _legend_texts(fig))
    _check_aircraft(fig, plan, lambda gid: "k")
    # without assignments, the legend still names the circle each transition ends on
    fig = export.scene_figure(s, plan.tracks, plan.grouping, plan.circles, plan.transitions)
    assert sum("to the area-centre circle" in t for t in _legend_texts(fig)) == 3
    p = export.plot_scene(tmp_path / "none.png", s, plan.tracks, plan.grouping, plan.circles, plan.transitions)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
