"""The targets' evasion (issue 16): the trigger is the camera as pointed, the hiding place is out of
the line of sight of every aircraft the target can see, ``none`` never flees, seeded; and in the
SITL, pointing an aircraft's gimbal at a target makes it flee."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_scenario
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.model import Area, Building, Camera, Tracks
from gcs_planner.planning.city import FreeGround
from gcs_planner.planning.line_of_sight import LineOfSight
from sitl.settings import SitlModel, SitlSettings, TargetSettings, settings_from_model
from sitl.sim import Simulation
from sitl.testing import LockstepGcs
from sitl.world import EYE_HEIGHT_M, HIDDEN_ALL, HIDDEN_SOME, RUN_AWAY, STAY, Ground, World, hiding_places

_WANDER, _FLEE, _HOLD = 0, 1, 2
CAMERA = Camera(fov_deg=60.0, range_max_m=800.0)
AREA = Area(x_min_m=-1000.0, x_max_m=1000.0, y_min_m=-1000.0, y_max_m=1000.0)
UAV = np.array([[0.0, 0.0, 100.0]])


def _box(x0: float, y0: float, x1: float, y1: float, h: float, name: str = "") -> Building:
    return Building(footprint_m=np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), height_m=h, name=name)


def _world(buildings, xy, *, evasion="hide", trigger="camera", seed=0, **kw) -> World:
    xy = np.asarray(xy, float).reshape(-1, 2)
    tracks = Tracks(ids=np.arange(1, len(xy) + 1), positions_m=xy, velocities_m_s=np.tile([1.0, 0.0], (len(xy), 1)))
    los = LineOfSight.from_buildings(buildings)
    return World(buildings=buildings, area=AREA, camera=CAMERA, tracks=tracks,
                 settings=TargetSettings(evasion=evasion, evasion_trigger=trigger, **kw), los=los.blocked,
                 rng=np.random.default_rng(seed), camera_los=los)


def _towards(uav: np.ndarray, xy) -> np.ndarray:
    v = np.array([[xy[0], xy[1], 0.0]]) - uav
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_the_cone_as_pointed_triggers_not_the_ground_below() -> None:
    # target 0 at (200, 0), 63 degrees off nadir; target 1 straight under the aircraft
    bore = _towards(UAV, (200.0, 0.0))
    w = _world([], [(200.0, 0.0), (0.0, 0.0)])
    w.step(UAV, 0.1, 0.1, boresight=bore)
    assert w.seen.tolist() == [True, False]
    assert w.targets.phase.tolist() == [_FLEE, _WANDER]
    speed = np.linalg.norm(w.targets.velocities_m_s, axis=1)
    assert speed[0] == pytest.approx(w.settings.speed_max_m_s)  # it runs at the maximum speed
    assert speed[1] == pytest.approx(1.0)  # the other keeps its cruise
    # the nadir trigger: the other way round, whatever the camera's pointing
    n = _world([], [(200.0, 0.0), (0.0, 0.0)], trigger="nadir")
    n.step(UAV, 0.1, 0.1, boresight=bore)
    assert n.seen.tolist() == [False, True]
    assert n.targets.phase.tolist() == [_WANDER, _FLEE]


def test_in_the_cone_but_behind_a_building_it_does_not_flee() -> None:
    wall = _box(150.0, -20.0, 170.0, 20.0, 80.0)  # the ray to (200, 0) crosses x = 160 at 20 m
    bore = _towards(UAV, (200.0, 0.0))
    w = _world([wall], [(200.0, 0.0), (200.0, 60.0)])  # the second is in the cone (15 deg) and in the open
    w.step(UAV, 0.1, 0.1, boresight=bore)
    assert w.seen.tolist() == [False, True]
    assert w.targets.phase.tolist() == [_WANDER, _FLEE]


def test_evasion_none_never_flees() -> None:
    bore = _towards(UAV, (100.0, 0.0))
    xy = [(100.0, 0.0), (110.0, 10.0), (90.0, -10.0)]
    w = _world([], xy, evasion="none")
    for k in range(50):
        w.step(UAV, 0.1 * (k + 1), 0.1, boresight=bore)
        assert (w.targets.phase == _WANDER).all()
        assert (np.linalg.norm(w.targets.velocities_m_s, axis=1) <= w.settings.speed_max_m_s + 1e-9).all()
    hide = _world([], xy)
    hide.step(UAV, 0.1, 0.1, boresight=bore)
    assert (hide.targets.phase == _FLEE).all()  # the same targets do flee under hide


def test_hides_from_every_aircraft_it_sees_not_only_the_nearest() -> None:
    """Two buildings, west and east of the target; aircraft west (near) and east (far).  Behind the west
    building (from the west aircraft) the east one sees it: the hiding place is between the two."""
    west, east = _box(-60.0, -100.0, -40.0, 100.0, 40.0), _box(40.0, -100.0, 60.0, 100.0, 40.0)
    uav = np.array([[-300.0, 0.0, 100.0], [400.0, 0.0, 100.0]])
    ground = Ground([west, east], AREA)
    los = LineOfSight.from_buildings([west, east], backend="numpy").blocked
    pos = np.array([[0.0, 150.0]])  # north of the gap, seen by both
    seen_by = np.array([[True, False]])
    got = hiding_places(ground, los, pos, uav, seen_by, search_m=150.0, candidates=400, rng=np.random.default_rng(3))
    assert got.watchers.tolist() == [[True, True]]
    assert got.kind.tolist() == [HIDDEN_ALL]
    assert got.hidden.tolist() == [[True, True]]
    assert -40.0 < got.goals_m[0, 0] < 40.0  # between the buildings: out of both aircraft's sight
    # the model before issue 16 (the nearest aircraft only) may leave it in the far one's sight
    w = World(buildings=[west, east], area=AREA, camera=CAMERA,
              tracks=Tracks(ids=np.arange(1, 41), positions_m=np.tile(pos, (40, 1)), velocities_m_s=np.zeros((40, 2))),
              settings=TargetSettings(hide_from="nearest", hide_search_m=150.0), los=los, rng=np.random.default_rng(3))
    w.step(uav, 0.1, 0.1, boresight=np.vstack([_towards(uav[:1], (0.0, 150.0)), [[0.0, 0.0, -1.0]]]))
    goals = w.targets.goals_m[w.targets.phase == _FLEE]
    assert len(goals) == 40
    eyes = np.column_stack([goals, np.full(len(goals), EYE_HEIGHT_M)])
    assert los(np.repeat(uav[:1], len(goals), axis=0), eyes).all()  # hidden from the nearest
    assert not los(np.repeat(uav[1:], len(goals), axis=0), eyes).all()  # not always from the other


def test_fallbacks_hidden_from_the_most_then_running_away() -> None:
    # open ground: nothing hides it, it runs directly away from the camera that sees it (not from the nearest)
    uav = np.array([[-300.0, 0.0, 100.0], [0.0, 900.0, 100.0]])
    got = hiding_places(Ground([], AREA), LineOfSight.from_buildings([]).blocked, np.array([[0.0, 0.0]]), uav,
                        np.array([[False, True]]), search_m=200.0, candidates=24, rng=np.random.default_rng(0))
    assert got.kind.tolist() == [RUN_AWAY]
    np.testing.assert_allclose(got.goals_m, [[0.0, -200.0]])
    # a short wall, aircraft west, north and south: its shadow hides from one at most, the nearest such place
    wall = _box(20.0, -30.0, 40.0, 30.0, 45.0)
    uav3 = np.array([[-400.0, 0.0, 100.0], [0.0, 900.0, 100.0], [0.0, -900.0, 100.0]])
    los = LineOfSight.from_buildings([wall], backend="numpy").blocked
    got = hiding_places(Ground([wall], AREA), los, np.array([[80.0, 60.0]]), uav3, np.array([[True, False, False]]),
                        search_m=100.0, candidates=300, rng=np.random.default_rng(1))
    assert got.watchers.all()
    assert got.kind.tolist() == [HIDDEN_SOME]
    assert got.hidden.sum() == 1


def _slab_blocked(buildings, origins, targets) -> np.ndarray:
    """An independent line of sight for box buildings: the slab test of each segment against each box."""
    out = np.zeros(len(origins), bool)
    d = targets - origins
    for b in buildings:
        lo = np.array([*b.footprint_m.min(axis=0), 0.0])
        hi = np.array([*b.footprint_m.max(axis=0), b.height_m])
        with np.errstate(divide="ignore", invalid="ignore"):
            t0, t1 = (lo - origins) / d, (hi - origins) / d
        tmin = np.nanmax(np.where(d != 0, np.minimum(t0, t1), -np.inf), axis=1)
        tmax = np.nanmin(np.where(d != 0, np.maximum(t0, t1), np.inf), axis=1)
        inside = np.all((d != 0) | ((origins >= lo) & (origins <= hi)), axis=1)
        out |= inside & (tmin <= tmax) & (tmax >= 0.0) & (tmin <= 1.0)
    return out


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n_uav=st.integers(1, 4))
def test_property_the_hiding_place_is_out_of_sight_of_every_aircraft_it_could_see(seed: int, n_uav: int) -> None:
    rng = np.random.default_rng(seed)
    boxes = []
    for k in range(int(rng.integers(3, 9))):
        x, y = rng.uniform(-250, 250, 2)
        wx, wy = rng.uniform(10, 60, 2)
        boxes.append(_box(x, y, x + wx, y + wy, float(rng.uniform(5, 50)), f"b{k}"))
    free = FreeGround(boxes)
    pos = rng.uniform(-300, 300, (60, 2))
    pos = pos[free.outside(pos)][:20]
    uav = np.column_stack([rng.uniform(-800, 800, (n_uav, 2)), rng.uniform(80, 300, n_uav)])
    seen_by = rng.random((len(pos), n_uav)) < 0.5
    los = LineOfSight.from_buildings(boxes, backend="numpy").blocked
    got = hiding_places(Ground(boxes, AREA), los, pos, uav, seen_by, search_m=200.0, candidates=32, rng=rng)
    s = len(pos)
    eye = np.column_stack([pos, np.full(s, EYE_HEIGHT_M)])
    sees = ~_slab_blocked(boxes, np.repeat(uav, s, axis=0), np.tile(eye, (n_uav, 1))).reshape(n_uav, s).T
    np.testing.assert_array_equal(got.watchers, sees | seen_by)
    goal_eye = np.column_stack([got.goals_m, np.full(s, EYE_HEIGHT_M)])
    hidden = _slab_blocked(boxes, np.repeat(uav, s, axis=0), np.tile(goal_eye, (n_uav, 1))).reshape(n_uav, s).T
    np.testing.assert_array_equal(got.hidden, hidden & got.watchers)
    hid_all = got.kind == HIDDEN_ALL
    assert (hidden | ~got.watchers)[hid_all].all()  # out of the line of sight of every aircraft it could see
    some = got.kind == HIDDEN_SOME
    assert ((hidden & got.watchers).sum(axis=1)[some] >= 1).all()
    assert (~(hidden | ~got.watchers).all(axis=1))[some].all()
    moved = got.kind != STAY
    assert free.outside(got.goals_m).all()  # never inside a building
    assert free.clear_path(pos[moved], got.goals_m[moved]).all()  # and reached in a straight line
    assert (np.linalg.norm(got.goals_m - pos, axis=1) <= 200.0 + 1e-6).all()


def test_seeded_the_same_seed_replays_another_differs() -> None:
    box = [_box(-30.0, 40.0, 30.0, 80.0, 30.0), _box(100.0, -80.0, 140.0, 0.0, 20.0)]
    rng = np.random.default_rng(5)
    xy = rng.uniform(-200, 200, (80, 2))
    xy = xy[FreeGround(box).outside(xy)]

    def run(seed: int) -> np.ndarray:
        w = _world(box, xy, seed=seed, hide_search_m=150.0)
        trail = []
        for k in range(60):
            ang = 0.05 * k
            uav = np.array([[300 * np.cos(ang), 300 * np.sin(ang), 120.0], [-200.0, 50.0 * np.sin(ang), 150.0]])
            w.step(uav, 0.5 * (k + 1), 0.5, boresight=np.vstack([_towards(uav[:1], (0.0, 0.0)), _towards(uav[1:], (50.0, 0.0))]))
            trail.append(w.targets.positions_m.copy())
        assert (w.targets.phase != _WANDER).any()
        return np.array(trail)

    a, b = run(11), run(11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run(12))


def test_trigger_and_hiding_keys_are_validated() -> None:
    s = settings_from_model(SitlModel())
    assert (s.targets.evasion_trigger, s.targets.hide_from, s.targets.hide_candidates) == ("camera", "visible", 24)
    s = settings_from_model(SitlModel.model_validate({"targets": {"evasion_trigger": "nadir", "hide_from": "nearest"}}))
    assert (s.targets.evasion_trigger, s.targets.hide_from) == ("nadir", "nearest")
    for bad in ({"evasion_trigger": "radar"}, {"hide_from": "all"}, {"hide_candidates": 0}, {"hide_candidates": 2.5}):
        with pytest.raises(ValueError):
            SitlModel.model_validate({"targets": bad})


@pytest.fixture(scope="module")
def paper():
    return load_scenario("configs/paper.yaml")


def _pointed_sim(scenario, trigger: str, roi_xy: tuple[float, float] | None, seconds: float) -> Simulation:
    sim = Simulation(scenario, SitlSettings(seed=4, targets=TargetSettings(evasion_trigger=trigger)), vehicles=1, world=True)
    gcs_end, vehicle_end = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle_end)
    gcs = LockstepGcs(sim, gcs_end)
    if roi_xy is not None:
        o = scenario.origin
        lat, lon, _ = enu_to_geodetic(roi_xy[0], roi_xy[1], 0.0, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        # MAV_CMD_DO_SET_ROI_LOCATION as COMMAND_LONG: degrees in params 5 and 6, altitude above home in 7
        assert gcs.command_long(M.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0, 0, 0, float(lat), float(lon), 0.0) == M.MAV_RESULT_ACCEPTED
    sim.run_until(lambda: False, seconds - sim.now_s)
    return sim


@pytest.mark.slow
def test_sitl_pointing_the_gimbal_at_a_target_makes_it_flee(paper) -> None:
    """The built-in SITL's trigger is its gimbal's attitude: a target far off nadir that nothing sees and
    that keeps wandering flees once a ground station points the gimbal at it over MAVLink."""
    rest = _pointed_sim(paper, "camera", None, 0.5)
    t = rest.truth()
    d = np.linalg.norm(t.target_xy_m - t.aircraft_xyz_m[0, :2], axis=1)
    # far off the nadir cone (120 degrees wide at 100 m: 173 m) and in the open from the aircraft
    eye = np.column_stack([t.target_xy_m, np.ones(len(d))])
    los = LineOfSight.from_buildings(paper.buildings).blocked
    clear = ~los(np.repeat(t.aircraft_xyz_m[:1], len(d), axis=0), eye)
    pick = np.flatnonzero((d > 300.0) & (d < 450.0) & clear & (rest.world.targets.phase == _WANDER))
    assert len(pick)
    rest.advance(4.0)
    calm = pick[rest.world.targets.phase[pick] == _WANDER]  # untouched while the camera looks down
    assert len(calm)
    k = int(calm[0])
    xy = tuple(float(v) for v in t.target_xy_m[k])
    pointed = _pointed_sim(paper, "camera", xy, 4.5)
    g = pointed.servers[0].gimbal
    assert float(g.attitude.pitch_deg[0]) > -80.0  # the mount turned off nadir
    assert pointed.world.targets.phase[k] in (_FLEE, _HOLD)
    # under the nadir trigger the same pointing leaves it alone
    nadir = _pointed_sim(paper, "nadir", xy, 4.5)
    assert nadir.world.targets.phase[k] == _WANDER
    np.testing.assert_array_equal(nadir.world.targets.phase[calm], rest.world.targets.phase[calm])


def test_sitl_camera_trigger_at_rest_is_the_nadir_camera(paper) -> None:
    """With no gimbal commanded the mount rests straight down: both triggers see the same targets."""
    runs = {}
    for trigger in ("camera", "nadir"):
        sim = Simulation(paper, SitlSettings(seed=2, targets=TargetSettings(evasion_trigger=trigger)), vehicles=1, world=True)
        sim.advance(2.0)
        runs[trigger] = sim.truth()
    np.testing.assert_array_equal(runs["camera"].target_seen, runs["nadir"].target_seen)
    np.testing.assert_allclose(runs["camera"].target_xy_m, runs["nadir"].target_xy_m, atol=1e-6)


def test_montecarlo_trigger_defaults_to_the_config_and_the_flag_overrides(tmp_path) -> None:
    import argparse

    from gcs_planner.config.loader import load_config
    from gcs_planner.sim.cli import add_montecarlo_parser, montecarlo_settings

    cfg = tmp_path / "nadir.yaml"
    cfg.write_text(open("configs/paper.yaml").read() + "\nsitl:\n  targets: {evasion_trigger: nadir}\n")
    parser = argparse.ArgumentParser()
    add_montecarlo_parser(parser.add_subparsers(dest="command"))
    for path, flag, want in ((cfg, [], "nadir"), (cfg, ["--evasion-trigger", "camera"], "camera"),
                             ("configs/paper.yaml", [], "camera"), ("configs/paper.yaml", ["--evasion-trigger", "nadir"], "nadir")):
        config = load_config(path)
        got = montecarlo_settings(parser.parse_args(["montecarlo", str(path), *flag]), config.scenario, config.runtime)
        assert got.evasion_trigger == want
