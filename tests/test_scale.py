"""Issue 17's scaling: the stages keep their answers while their work stops growing with the square of the targets."""

from __future__ import annotations

import json
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.app.cli import main
from gcs_planner.config.loader import scenario_from_mapping
from gcs_planner.model import Airframe, Area, Camera, CircleSpec, Group, VehicleState
from gcs_planner.planning.camera import boresight_max_coverage
from gcs_planner.planning.city import buildings_containing, random_buildings, sample_free_ground
from gcs_planner.planning.grouping import group_targets
from gcs_planner.planning.line_of_sight import LineOfSight
from gcs_planner.planning.loiter import LoiterSettings, circle_visibility, plan_circles
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.planning.separation import check_separation, predict_paths
from gcs_planner.planning.transition import plan_transition
from gcs_planner.settings import TransitionSettings

ROOT = Path(__file__).resolve().parents[1]
AREA = Area(x_min_m=0, x_max_m=1000, y_min_m=0, y_max_m=1000)
AIRFRAME = Airframe(speed_min_m_s=20, speed_max_m_s=30, turn_radius_min_m=200, altitude_m=120)
CAMERA = Camera(fov_deg=90, range_max_m=800)


@pytest.fixture(scope="module")
def city() -> tuple[tuple, LineOfSight, np.ndarray]:
    rng = np.random.default_rng(17)
    buildings = random_buildings(AREA, count=90, height_m=(5, 50), size_m=(10, 60), street_m=8, rng=rng)
    targets = sample_free_ground(buildings, AREA, 1500, rng=rng)
    return buildings, LineOfSight.from_buildings(buildings), targets


def test_circles_do_not_depend_on_the_thread_count(city) -> None:
    buildings, los, targets = city
    grouping = group_targets(targets, 5, rng=np.random.default_rng(3))
    assert max(len(g.members) for g in grouping.groups) > LoiterSettings().local_targets  # the subset is drawn
    plans = [plan_circles(grouping.groups, targets, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA,
                          rng=np.random.default_rng(5), buildings=buildings, threads=t) for t in (1, 3)]
    assert plans[0] == plans[1]


def test_a_large_group_is_searched_on_a_subset_and_judged_on_every_target(city) -> None:
    buildings, los, targets = city
    group = Group(id=0, target_ids=tuple(range(len(targets))), members=tuple(range(len(targets))),
                  centroid_m=tuple(targets.mean(axis=0)))
    settings = LoiterSettings(local_targets=100)
    (c,) = plan_circles([group], targets, los=los, airframe=AIRFRAME, camera=CAMERA, area=AREA,
                        rng=np.random.default_rng(1), buildings=buildings, settings=settings).circles
    free = targets[buildings_containing(buildings, targets) < 0]
    full = circle_visibility(np.array(c.center_m), free, los=los, airframe=AIRFRAME, camera=CAMERA, aim_m=c.aim_m)
    assert c.visibility == pytest.approx(float(full[0]), abs=1e-12)  # the reported V counts every target
    assert c.visibility >= c.visibility_centroid


def test_the_footprint_index_is_kept_per_city_and_answers_as_a_fresh_one(city) -> None:
    buildings, _, targets = city
    first = buildings_containing(buildings, targets)
    again = buildings_containing(buildings, targets)  # the kept tree
    fresh = buildings_containing(list(buildings), targets)  # a list is never kept: a tree of its own
    assert np.array_equal(first, again) and np.array_equal(first, fresh)
    inside = np.flatnonzero(first >= 0)
    assert len(inside) == 0  # the targets stand on free ground
    corners = np.array([b.footprint_m.mean(axis=0) for b in buildings[:10]])
    assert np.array_equal(buildings_containing(buildings, corners), np.arange(10))


def test_pointing_thousands_of_targets_holds_nearly_the_best_axis_in_bounded_memory() -> None:
    rng = np.random.default_rng(8)
    tgt = np.column_stack([rng.uniform(0, 1500, (6000, 2)), np.zeros(6000)])
    uav = np.array([[300.0, 400.0, 150.0]])
    cam = Camera(fov_deg=60, range_max_m=800)
    tracemalloc.start()
    bore = boresight_max_coverage(uav, tgt, cam)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 60e6  # the (n + 1, n) candidate matrix of one aircraft alone would be 288 MB
    rel = tgt - uav
    unit = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    usable = np.linalg.norm(rel, axis=1) <= cam.range_max_m
    cos_half = np.cos(np.radians(30.0)) - 1e-12
    held = int(((unit @ bore[0] >= cos_half) & usable).sum())
    cands = unit[usable]  # brute force: every usable target's direction as the axis
    best = max(int(((unit @ c >= cos_half) & usable).sum()) for c in cands[::7])
    assert held >= 0.97 * best


def test_the_pairs_of_one_aircraft_are_those_of_the_full_report() -> None:
    circles = [CircleSpec(center_m=(300.0 * i, 0.0), radius_m=200.0, altitude_m=100.0, direction="ccw") for i in range(4)]
    trs = [plan_transition(VehicleState(id=i + 1, sysid=i + 1, position_m=(200.0 * i, -400.0), course_rad=1.0, speed_m_s=25.0, alt_m=100.0),
                           circles[i], AIRFRAME, TransitionSettings()) for i in range(4)]
    paths = predict_paths(trs, circles, np.full(4, 100.0), np.full(4, 100.0), climb_rate_m_s=3.0)
    full = check_separation(paths, horizontal_m=150, vertical_m=20)
    for i in range(4):
        mine = check_separation(paths, horizontal_m=150, vertical_m=20, of=i)
        assert mine.pairs == tuple(p for p in full.pairs if i + 1 in p.vehicles)


def _paper_doc(**planner: object) -> dict:
    doc = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    doc["planner"] = {**doc["planner"], "loiter": {"layout": "groups"}, **planner}
    return doc


def test_the_papers_method_runs_only_when_asked_and_in_plan(tmp_path: Path) -> None:
    s = scenario_from_mapping(_paper_doc(), source="paper")
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(1), clock=time.perf_counter)
    assert all(c.visibility_paper is None for c in plan.circles)
    asked = replace(s, planner=replace(s.planner, loiter=replace(s.planner.loiter, report_paper=True)))
    plan = build_plan(s.targets, s.vehicles, asked, rng=np.random.default_rng(1), clock=time.perf_counter)
    assert all(c.visibility_paper is not None for c in plan.circles)
    cfg = tmp_path / "groups.yaml"
    cfg.write_text(yaml.safe_dump(_paper_doc()))
    out = tmp_path / "plan.json"
    assert main(["plan", str(cfg), "--json", str(out)]) == 0
    circles = json.loads(out.read_text())["circles"]
    assert circles and all(c["visibility_paper"] is not None for c in circles)  # a person reads the comparison


def test_ten_aircraft_and_five_thousand_targets_plan_every_aircraft_safely() -> None:
    doc = yaml.safe_load((ROOT / "configs" / "scale.yaml").read_text())
    s = scenario_from_mapping(doc, source="scale.yaml")
    assert len(s.vehicles) == 10 and len(s.targets) == 5000
    ctx = PlanningContext.from_scenario(s)
    tracemalloc.start()
    plan = build_plan(s.targets, s.vehicles, s, rng=np.random.default_rng(2), clock=time.perf_counter, context=ctx)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 500e6
    assert len(plan.grouping.groups) == 10
    assert {a.vehicle_id for a in plan.assignment.assignments} == {v.id for v in s.vehicles}
    rep = plan.separation
    uploaded = set(plan.missions)
    assert len(uploaded) >= 8
    for p in rep.pairs:  # no pair of new missions is predicted inside both minima after the start
        if set(p.vehicles) <= uploaded:
            assert p.loss_s == p.initial_loss_s, p


def test_the_ground_station_runs_one_blas_thread() -> None:
    from threadpoolctl import threadpool_info

    from gcs_planner.blas import single_blas_thread

    single_blas_thread()
    blas = [i for i in threadpool_info() if i["user_api"] == "blas"]
    assert blas and all(i["num_threads"] == 1 for i in blas)


def test_a_cluster_too_large_for_a_dense_matrix_gets_the_same_assignment_sparse(monkeypatch) -> None:
    from gcs_planner.tracks import tracker as T
    from gcs_planner.tracks.dwell import Dwell

    rng = np.random.default_rng(4)
    truth = rng.uniform(0, 300, (600, 2))  # dense traffic: the gates chain into large clusters
    vel = rng.normal(0, 5, (600, 2))
    cov = np.tile(np.diag([25.0, 25.0]), (600, 1, 1))

    def run(dense_max: int) -> tuple[np.ndarray, np.ndarray]:
        monkeypatch.setattr(T, "_DENSE_CLUSTER_MAX", dense_max)
        tr = T.MultiTargetTracker(T.TrackerSettings(clutter_per_km2=1.0))
        r = np.random.default_rng(9)
        for k in range(6):
            pos = truth + vel * 2.0 * k + r.normal(0, 5, truth.shape)
            keep = r.random(len(pos)) < 0.9
            tr.update(Dwell(t_s=2.0 * k, positions_m=pos[keep], position_cov_m2=cov[keep]))
        e = tr.estimates(10.0)
        return e.ids, e.positions_m

    dense, sparse = run(10**12), run(0)
    assert len(dense[0]) > 400
    assert np.array_equal(dense[0], sparse[0])
    np.testing.assert_allclose(dense[1], sparse[1], rtol=0, atol=1e-9)


@pytest.mark.slow
def test_an_aircraft_keeping_its_mission_is_predicted_on_its_circle() -> None:
    """Map 13 of the sweep's 70-building, 90 degree cell (seed 8128): at 240 s the planner kept vehicle 3 on its
    mission to keep it apart from vehicle 1's new circle on the same layer, predicting vehicle 3 flying straight
    on; it went on round its circle and met vehicle 1 head on 43 s later, 1.5 m apart.  Predicted on its circle,
    keeping it is seen not to help, and the closest approach of the map is tens of metres."""
    import argparse

    from gcs_planner.config.loader import load_config
    from gcs_planner.sim import cli as sim_cli
    from gcs_planner.sim.montecarlo import run_map

    parser = argparse.ArgumentParser()
    sim_cli.add_montecarlo_parser(parser.add_subparsers())
    args = parser.parse_args(["montecarlo", "--buildings", "70", "--fov", "90", "--minutes", "5", "--seed", "8128"])
    scenario, settings = sim_cli.run_settings(args, load_config(ROOT / "configs" / "paper.yaml"))
    result = run_map(scenario, settings, 13, clock=time.perf_counter)
    assert result.separation is not None
    assert result.separation.min_separation_m > 15.0, result.separation
