"""The whole planning pipeline: plan JSON contract, invariants across stages, edge cases."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.app.cli import main
from gcs_planner.config.loader import load_scenario, scenario_from_mapping
from gcs_planner.mav_enums import MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL_INT
from gcs_planner.planning.geofence import fence_contains
from gcs_planner.planning.loiter import circle_visibility
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.exports.plan_json import plan_to_json

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"


def _groups_layout(s):
    """The scenario with one circle per group (``planner.loiter.layout: groups``)."""
    return replace(s, planner=replace(s.planner, loiter=replace(s.planner.loiter, layout="groups")))


@pytest.fixture(scope="module")
def paper():
    s = _groups_layout(load_scenario(PAPER))
    ctx = PlanningContext.from_scenario(s)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=lambda: 0.0, context=ctx)
    return s, ctx, plan


def _plan_json(tmp_path: Path, doc: dict | None = None) -> dict:
    cfg = PAPER
    if doc is not None:
        cfg = tmp_path / "cfg.yaml"
        cfg.write_text(yaml.safe_dump(doc))
    out = tmp_path / "plan.json"
    assert main(["plan", str(cfg), "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_plan_json_has_every_stage(paper, tmp_path: Path) -> None:
    doc = _plan_json(tmp_path)
    for key in ("groups", "modularity", "layout", "circles", "assignments", "transitions", "missions", "timing_ms"):
        assert key in doc
    assert set(doc["timing_ms"]) >= {"grouping", "circles", "assignment", "transitions", "total"}
    c = doc["circles"][0]
    assert set(c) >= {"group", "center_m", "radius_m", "altitude_m", "direction", "visibility", "visibility_centroid", "visibility_paper"}
    # the paper's city: the default layout flies one shared stand-off circle
    assert doc["layout"] == "shared" and len(doc["circles"]) == 1 and c["group"] == -2
    assert c["radius_m"] >= 200 and c["altitude_m"] == 100 and c["direction"] in ("cw", "ccw")
    assert sorted(a["vehicle"] for a in doc["assignments"]) == [1, 2, 3]
    assert {a["group"] for a in doc["assignments"]} == {-2}
    cfg = _doc()
    cfg["planner"]["loiter"] = {"layout": "groups"}
    doc = _plan_json(tmp_path, cfg)
    assert doc["layout"] == "groups" and [c["radius_m"] for c in doc["circles"]] == [200, 200, 200]
    assert sorted(a["group"] for a in doc["assignments"]) == [0, 1, 2]
    t = doc["transitions"][0]
    assert set(t) >= {"vehicle", "method", "join_time_s", "states"} and t["method"] == "dubins"
    assert all(len(row) == 5 for row in t["states"])
    item = doc["missions"][0]["items"][1]
    assert set(item) >= {"seq", "frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z", "autocontinue"}


def test_circle_invariants_and_recomputable_visibility(paper) -> None:
    s, ctx, plan = paper
    flight = s.area.grown(s.airframe.turn_radius_min_m)
    for c, g in zip(plan.circles, plan.grouping.groups, strict=True):
        assert c.group == g.id
        # each circle is judged at the altitude layer of the aircraft flying it
        a = next(a for a in plan.assignment.assignments if a.group_id == c.group)
        assert c.radius_m == s.airframe.turn_radius_min_m and c.altitude_m == plan.altitudes_m[a.vehicle_id]
        assert s.airframe.altitude_min_m <= c.altitude_m <= s.airframe.altitude_m
        assert flight.contains(np.array([c.center_m]))[0]
        assert 0.0 <= c.visibility <= 1.0
        if c.altitude_m == s.airframe.altitude_m:  # the optimiser's altitude: no worse than the centroid's circle there
            assert c.visibility >= c.visibility_centroid - 1e-12
        members = plan.tracks.positions_m[list(g.members)]
        flown = replace(s.airframe, altitude_m=c.altitude_m)
        v = circle_visibility(np.array([c.center_m]), members, los=ctx.los, airframe=flown, camera=s.camera, samples=72)
        assert float(v[0]) == pytest.approx(c.visibility, abs=1e-9)


def test_transitions_respect_the_airframe(paper) -> None:
    s, _, plan = paper
    a = s.airframe
    for tr in plan.transitions:
        st = tr.states
        assert st[0, 0] == 0.0 and np.all(np.diff(st[:, 0]) > 0)
        assert np.all(st[:, 4] >= a.speed_min_m_s - 1e-9) and np.all(st[:, 4] <= a.speed_max_m_s + 1e-9)
        dt = np.diff(st[:, 0])
        turn = np.abs(np.diff(st[:, 3]))
        dist = st[:-1, 4] * dt
        assert np.all(turn <= dist / a.turn_radius_min_m + 1e-6)  # curvature <= 1 / r_min
        # the path ends on the assigned circle, tangent, in its direction
        circle = next(c for c in plan.circles if c.group == plan.assignment.by_vehicle()[tr.vehicle_id].group_id)
        end = st[-1]
        r = math.hypot(end[1] - circle.center_m[0], end[2] - circle.center_m[1])
        assert r == pytest.approx(circle.radius_m, rel=0.02)


def test_missions_end_in_an_unlimited_loiter(paper) -> None:
    s, _, plan = paper
    by_vehicle = plan.assignment.by_vehicle()
    for vid, items in plan.missions.items():
        assert [it.seq for it in items] == list(range(len(items)))
        assert items[0].command == MAV_CMD_NAV_WAYPOINT  # ArduPilot home placeholder
        loiter = items[-1]
        assert loiter.command == MAV_CMD_NAV_LOITER_UNLIM and loiter.frame == MAV_FRAME_GLOBAL_INT
        circle = next(c for c in plan.circles if c.group == by_vehicle[vid].group_id)
        assert loiter.param3 == pytest.approx(circle.radius_m if circle.direction == "cw" else -circle.radius_m)
        assert loiter.z == pytest.approx(s.origin.alt_m + circle.altitude_m)  # above mean sea level
        assert all(it.frame == MAV_FRAME_GLOBAL_INT for it in items[1:])


def _doc() -> dict:
    return yaml.safe_load(PAPER.read_text())


def test_zero_targets_loiter_on_the_stand_off_ring_that_sees_the_area() -> None:
    """Without targets the fleet waits on the shared circle of the area's free ground, a layer each, separated;
    a preview without vehicles still gets the circle over the area's centre."""
    from gcs_planner.planning.layout import shared_visibility
    from gcs_planner.planning.line_of_sight import LineOfSight

    doc = _doc()
    doc["targets_random"] = None
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert plan.grouping.groups == ()
    [idle] = plan.circles
    assert idle.group == -1 and idle.radius_m >= s.airframe.turn_radius_min_m and idle.visibility == 0.0
    ctx = PlanningContext.from_scenario(s)
    los = LineOfSight.from_buildings(s.buildings)
    f = [shared_visibility(np.array([c]), np.array([r]), ctx.search_xy, 3, los=los, altitude_m=s.airframe.altitude_m,
                           camera=s.camera, aim_m=idle.aim_m)[0]
         for c, r in ((idle.center_m, idle.radius_m), (s.area.center_m, s.airframe.turn_radius_min_m))]
    assert f[0] >= f[1]  # its cameras see at least as much of the ground as from the minimum circle over the centre
    assert len(plan.missions) == 3
    assert len({round(a, 3) for a in plan.altitudes_m.values()}) == 3  # room for a layer each
    assert all(p.loss_s == p.initial_loss_s for p in plan.separation.pairs)  # no planned loss beyond the start's
    assert not any("fly less than" in w for w in plan.warnings)
    preview = build_plan(s.targets, (), s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert preview.circles[0].center_m == s.area.center_m
    assert {a.group_id for a in plan.assignment.assignments} == {-1}
    out = plan_to_json(plan, s)
    assert any("no targets" in w for w in out["warnings"])
    json.dumps(out, allow_nan=False)


def test_more_groups_than_vehicles_plans_one_group_per_vehicle() -> None:
    doc = _doc()
    doc["planner"]["loiter"] = {"layout": "groups"}
    doc["vehicles"] = doc["vehicles"][:2]
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert len(plan.grouping.groups) == 2
    assert any("only 2 vehicle(s)" in w for w in plan.warnings)
    assert len({a.group_id for a in plan.assignment.assignments}) == 2


def test_no_vehicles_still_plans_groups_and_circles() -> None:
    doc = _doc()
    doc["vehicles"] = []
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert len(plan.circles) == 3 and plan.assignment is None and plan.missions == {}


def test_paper_preset_switches_every_method() -> None:
    doc = _doc()
    doc["planner"]["preset"] = "paper"
    doc["planner"]["grouping"] = {}
    s = scenario_from_mapping(doc, source="test")
    assert s.planner.grouping.refine is False
    assert s.planner.loiter.method == "paper"
    assert s.planner.transition.method == "tree"
    assert s.camera.boresight == "centroid"
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert {t.method for t in plan.transitions} == {"tree"}
    # an explicit key beats the preset
    doc["planner"]["transition"] = {"method": "dubins"}
    assert scenario_from_mapping(doc, source="test").planner.transition.method == "dubins"


def test_px4_flavour_appends_a_landing() -> None:
    doc = _doc()
    doc["planner"]["missions"] = {"flavour": "px4", "landing": {"position_m": [0, 0], "approach_m": [-600, 0]}}
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    from gcs_planner.mav_enums import MAV_CMD_DO_LAND_START, MAV_CMD_NAV_LAND

    # the approach (-600, 0) is outside this config's geofence: the landing cannot be dropped like a
    # transition waypoint, so no mission is uploaded (PX4 would refuse it without its landing)
    assert not plan.missions and any("-600, 0" in w for w in plan.warnings), plan.warnings
    doc["planner"]["missions"]["landing"]["approach_m"] = [-150, 0]
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert len(plan.missions) == len(s.vehicles), plan.warnings

    for items in plan.missions.values():
        cmds = [it.command for it in items]
        assert cmds[0] != MAV_CMD_NAV_LOITER_UNLIM and MAV_CMD_NAV_LOITER_UNLIM in cmds
        assert cmds[-3:][0] == MAV_CMD_DO_LAND_START and cmds[-1] == MAV_CMD_NAV_LAND
        assert cmds.index(MAV_CMD_NAV_LOITER_UNLIM) < cmds.index(MAV_CMD_DO_LAND_START)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("planner", "transition", "method"), "rrt", "planner.transition.method:"),
        (("planner", "transition", "tree", "branches"), 4, "planner.transition.tree.branches: 4 must be odd"),
        (("planner", "loiter", "samples"), 2, "planner.loiter.samples: 2 must be at least 3"),
        (("camera", "boresight"), "sky", "camera.boresight:"),
        (("planner", "missions", "flavour"), "inav", "planner.missions.flavour:"),
    ],
)
def test_bad_planner_keys(tmp_path: Path, capsys: pytest.CaptureFixture[str], path: tuple, value: object, message: str) -> None:
    doc = _doc()
    node = doc
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    cfg = tmp_path / "x.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    assert main(["plan", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_exports_from_the_cli(tmp_path: Path) -> None:
    from pymavlink import mavwp

    assert main(["plan", str(PAPER), "--qgc-plan", str(tmp_path / "qgc"), "--wpl", str(tmp_path / "wpl"),
                 "--geojson", str(tmp_path / "scene.geojson"), "--plot", str(tmp_path / "scene.png")]) == 0
    plans = sorted((tmp_path / "qgc").glob("*.plan"))
    assert len(plans) == 3 and json.loads(plans[0].read_text())["fileType"] == "Plan"
    wpls = sorted((tmp_path / "wpl").glob("*.waypoints"))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(wpls[0])) > 2
    assert loader.wp(loader.count() - 1).command == MAV_CMD_NAV_LOITER_UNLIM
    gj = json.loads((tmp_path / "scene.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) > 200
    assert (tmp_path / "scene.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _inside_fence(plan, s) -> None:
    from gcs_planner.planning.geofence import check_mission

    for vid, items in plan.missions.items():
        assert check_mission(items, s.geofence, origin=s.origin, vehicle_id=vid) == ()


def test_default_geofence_holds_the_paper_plan() -> None:
    s = load_scenario(PAPER)
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert len(plan.missions) == 3
    _inside_fence(plan, s)


def test_tight_geofence_clips_circles_and_waypoints() -> None:
    doc = _doc()
    doc["planner"]["geofence"] = {"polygon_m": [[-150, -150], [650, -150], [650, 850], [-150, 850]], "margin_m": 10}
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    assert any("geofence" in w or "moved" in w for w in plan.warnings)
    for c in plan.circles:
        assert fence_contains(s.geofence, np.array([c.center_m]), radius_m=c.radius_m)[0]  # (with the margin)
    _inside_fence(plan, s)
    assert plan.missions, "clipped, not refused"


def test_refusing_geofence_uploads_nothing_outside() -> None:
    doc = _doc()
    doc["planner"]["geofence"] = {"polygon_m": [[-150, -150], [650, -150], [650, 850], [-150, 850]], "margin_m": 10,
                                  "action": "refuse"}
    s = scenario_from_mapping(doc, source="test")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(0), clock=lambda: 0.0)
    _inside_fence(plan, s)
    assert len(plan.missions) < 3
    assert any("no mission uploaded" in w for w in plan.warnings)


def test_geofence_altitudes_are_checked_in_the_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = _doc()
    doc["planner"]["geofence"] = {"alt_max_m": 80}
    cfg = tmp_path / "x.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    assert main(["plan", str(cfg)]) == 2
    assert "airframe.altitude_m: 100 is outside planner.geofence's altitudes [30, 80]" in capsys.readouterr().err
