"""Mixed fleets (issue 15): vehicles with their own airframe, from the config to the flown circle.

A slow airframe (12-18 m/s, 80 m turns) and a fast one (22-32 m/s, 250 m
turns) planned and flown together: every transition keeps its own aircraft's
curvature and speed limits, every circle is at least its aircraft's minimum
turn radius, and the built-in SITL flies each with its own envelope.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.config.loader import config_from_mapping, load_config
from gcs_planner.errors import ConfigError
from gcs_planner.exports.plan_json import plan_to_json
from gcs_planner.mav_enums import MAV_CMD_NAV_LOITER_UNLIM
from gcs_planner.model import SHARED_GROUP, Airframe, VehicleState
from gcs_planner.planning.assign import transition_times
from gcs_planner.planning.pipeline import PlanningContext, build_plan
from gcs_planner.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
SLOW = {"speed_min_m_s": 12, "speed_max_m_s": 18, "turn_radius_min_m": 80}
FAST = {"speed_min_m_s": 22, "speed_max_m_s": 32, "turn_radius_min_m": 250}


def _mixed_doc(*, layout: str = "groups", groups: int = 2) -> dict:
    doc = copy.deepcopy(PAPER)
    doc["vehicles"] = [
        {"id": 1, "sysid": 1, "position_m": [0, 180], "heading_deg": 90, "speed_m_s": 15, "airframe": dict(SLOW)},
        {"id": 2, "sysid": 2, "position_m": [0, 420], "heading_deg": 90, "speed_m_s": 27, "airframe": dict(FAST)},
    ]
    doc["planner"]["groups"] = groups
    doc["planner"].setdefault("loiter", {})["layout"] = layout
    return doc


def _problems(doc: dict) -> list[tuple[str, str, int | None]]:
    text = yaml.safe_dump(doc, sort_keys=False)
    with pytest.raises(ConfigError) as info:
        from gcs_planner.config.loader import _key_lines  # the loader's own line map, as load_config builds it

        config_from_mapping(yaml.safe_load(text), source="mixed.yaml", lines=_key_lines(yaml.compose(text)))
    return [(p.path, p.message, p.line) for p in info.value.problems]


# --------------------------------------------------------------------------- config


def test_a_vehicles_airframe_overrides_the_scenarios_key_by_key() -> None:
    doc = _mixed_doc()
    doc["vehicles"][1]["airframe"] = {"turn_radius_min_m": 250, "altitude_min_m": 80}
    doc["vehicles"].append({"id": 3, "sysid": 3, "position_m": [0, 220], "heading_deg": 90, "speed_m_s": 25})
    s = config_from_mapping(doc).scenario
    base = s.airframe
    assert base == Airframe(speed_min_m_s=20, speed_max_m_s=30, turn_radius_min_m=200, altitude_m=100, altitude_min_m=60)
    slow, fast, plain = s.vehicles
    assert slow.airframe == replace(base, speed_min_m_s=12, speed_max_m_s=18, turn_radius_min_m=80)
    assert fast.airframe == replace(base, turn_radius_min_m=250, altitude_min_m=80)  # the rest is the scenario's
    assert plain.airframe is None  # no airframe of its own: the scenario's, as before
    assert plain.alt_m == slow.alt_m == 100


def test_a_vehicles_own_altitude_is_its_default_alt_m() -> None:
    doc = _mixed_doc()
    doc["vehicles"][0]["airframe"]["altitude_m"] = 90
    slow, fast = config_from_mapping(doc).scenario.vehicles
    assert (slow.alt_m, fast.alt_m) == (90, 100)


@pytest.mark.parametrize(
    ("vehicle", "airframe", "path", "message"),
    [
        (0, {"turn_radius_min_m": -5}, "vehicles[0].airframe.turn_radius_min_m", "-5 must be above 0.0"),
        (1, {"speed_max_m_s": "fast"}, "vehicles[1].airframe.speed_max_m_s", "must be a number, got 'fast'"),
        (1, {"wingspan_m": 3}, "vehicles[1].airframe.wingspan_m", "unknown key (known keys: altitude_m, altitude_min_m, "
         "speed_max_m_s, speed_min_m_s, turn_radius_min_m)"),
        (1, {"speed_max_m_s": 15}, "vehicles[1].airframe.speed_max_m_s", "15 is below airframe.speed_min_m_s (20): write vehicles[1].airframe.speed_min_m_s as well"),
        (0, {"speed_min_m_s": 12, "speed_max_m_s": 10}, "vehicles[0].airframe.speed_max_m_s",
         "10 is below vehicles[0].airframe.speed_min_m_s (12)"),
        (1, {"altitude_min_m": 120}, "vehicles[1].airframe.altitude_min_m", "120 is above airframe.altitude_m (100)"),
        (1, {"altitude_m": 50}, "vehicles[1].airframe.altitude_m",
         "50 is below airframe.altitude_min_m (60): write vehicles[1].airframe.altitude_min_m as well"),
        (1, {"altitude_min_m": -1}, "vehicles[1].airframe.altitude_min_m", "-1 must be at least 0.0"),
    ],
)
def test_a_bad_vehicle_airframe_is_named_by_its_key(vehicle: int, airframe: dict, path: str, message: str) -> None:
    doc = copy.deepcopy(PAPER)
    doc["vehicles"][vehicle]["airframe"] = airframe
    [(got_path, got_message, line)] = _problems(doc)
    assert (got_path, got_message) == (path, message)
    text = yaml.safe_dump(doc, sort_keys=False).splitlines()
    key = path.rsplit(".", 1)[1]
    assert line is not None and key in text[line - 1]  # the line of the key written


def test_a_vehicles_speed_is_checked_against_its_own_envelope() -> None:
    doc = _mixed_doc()
    doc["vehicles"][0]["speed_m_s"] = 25  # the scenario's envelope holds it, the slow airframe's does not
    assert [(p, m) for p, m, _ in _problems(doc)] == [("vehicles[0].speed_m_s", "25 is above vehicles[0].airframe.speed_max_m_s (18)")]


def test_airframe_altitude_min_m_is_validated_and_defaults_below_the_top() -> None:
    doc = copy.deepcopy(PAPER)
    doc["airframe"]["altitude_min_m"] = 120
    assert [(p, m) for p, m, _ in _problems(doc)] == [("airframe.altitude_min_m", "120 is above airframe.altitude_m (100)")]
    doc["airframe"]["altitude_min_m"] = 75
    assert config_from_mapping(doc).scenario.airframe.altitude_min_m == 75
    doc["airframe"].pop("altitude_min_m")
    doc["airframe"]["altitude_m"] = 45  # below the default bottom of 60: the envelope is [45, 45], not upside down
    doc["planner"]["geofence"] = {"alt_min_m": 20}
    for v in doc["vehicles"]:
        v["alt_m"] = 45
    assert config_from_mapping(doc).scenario.airframe.altitude_min_m == 45


def test_the_default_geofence_holds_every_aircrafts_altitude_and_turns() -> None:
    doc = _mixed_doc()
    doc["vehicles"][1]["airframe"]["altitude_m"] = 140
    s = config_from_mapping(doc).scenario
    assert s.geofence is not None and s.geofence.alt_max_m == 140
    plain = config_from_mapping(_mixed_doc() | {"vehicles": PAPER["vehicles"]}).scenario.geofence
    assert plain is not None
    # grown by the widest turner's radius (250 instead of 200) on every side, twice (flight margin and circle)
    assert np.ptp(s.geofence.polygon_m[:, 0]) - np.ptp(plain.polygon_m[:, 0]) == pytest.approx(4 * 50.0)
    doc["planner"]["geofence"] = {"alt_max_m": 120}
    assert [(p, m) for p, m, _ in _problems(doc)] == [
        ("vehicles[1].airframe.altitude_m", "140 is outside planner.geofence's altitudes [30, 120]")]


# --------------------------------------------------------------------------- planning


def _check_envelopes(plan, scenario: Scenario, vehicles) -> None:
    """Every transition and circle inside its own aircraft's envelope."""
    by_id = {v.id: v for v in vehicles}
    circle_of = {c.group: c for c in plan.circles}
    assert plan.assignment is not None and len(plan.transitions) == len(vehicles)
    for a, tr in zip(plan.assignment.assignments, plan.transitions, strict=True):
        own = by_id[a.vehicle_id].airframe or scenario.airframe
        kappa = np.abs(tr.pieces[:, 1]) if len(tr.pieces) else np.zeros(0)
        assert np.all(kappa <= (1.0 + 1e-9) / own.turn_radius_min_m), (a.vehicle_id, kappa.max(), own)
        speeds = tr.states[:, 4]
        assert np.all((speeds >= own.speed_min_m_s) & (speeds <= own.speed_max_m_s)), (a.vehicle_id, speeds)
        assert tr.converged
        c = circle_of[a.group_id]
        assert c.radius_m >= own.turn_radius_min_m * (1.0 - 1e-12), (a.vehicle_id, c.radius_m, own)
        if a.vehicle_id not in plan.missions:  # refused for safety (separation, clearance): the plan says so
            assert any(f"no mission uploaded to vehicle {a.vehicle_id}" in w or f"vehicle {a.vehicle_id}:" in w
                       for w in plan.warnings), plan.warnings
            continue
        loiter = [it for it in plan.missions[a.vehicle_id] if it.command == MAV_CMD_NAV_LOITER_UNLIM]
        assert abs(loiter[0].param3) >= own.turn_radius_min_m


@pytest.fixture(scope="module")
def mixed() -> tuple[Scenario, PlanningContext]:
    s = config_from_mapping(_mixed_doc()).scenario
    return s, PlanningContext.from_scenario(s)


def _plan(scenario: Scenario, ctx: PlanningContext, vehicles=None, **kw):
    vs = scenario.vehicles if vehicles is None else vehicles
    return build_plan(scenario.targets, vs, scenario, rng=np.random.default_rng(3), clock=lambda: 0.0, context=ctx, **kw)


def test_each_aircraft_plans_with_its_own_envelope(mixed) -> None:
    scenario, ctx = mixed
    plan = _plan(scenario, ctx)
    _check_envelopes(plan, scenario, scenario.vehicles)
    slow, fast = plan.transitions
    assert slow.speed_m_s == 15 and fast.speed_m_s == 27
    # the slow aircraft turns tighter than the scenario's 200 m, which only its own airframe allows
    assert np.abs(slow.pieces[:, 1]).max() == pytest.approx(1 / 80)
    assert np.abs(fast.pieces[:, 1]).max() == pytest.approx(1 / 250)
    # the fast aircraft's circle was planned at the scenario's 200 m and grown to its 250 m, with a warning
    fast_circle = next(c for c in plan.circles if c.group == plan.assignment.assignments[1].group_id)
    assert fast_circle.radius_m == 250
    assert any("radius grown from 200 m to 250 m, the minimum turn radius of vehicle 2" in w for w in plan.warnings), plan.warnings


def test_a_grown_circles_visibility_is_recomputed(mixed) -> None:
    from gcs_planner.planning.loiter import circle_visibility

    scenario, ctx = mixed
    plan = _plan(scenario, ctx)
    a = plan.assignment.assignments[1]
    c = next(c for c in plan.circles if c.group == a.group_id)
    members = next(g for g in plan.grouping.groups if g.id == a.group_id).members
    own = replace(scenario.airframe, turn_radius_min_m=c.radius_m, altitude_m=c.altitude_m)  # judged at its layer
    v = circle_visibility(np.array([c.center_m]), plan.tracks.positions_m[list(members)], los=ctx.los, airframe=own,
                          camera=scenario.camera, samples=scenario.planner.loiter.samples, aim_m=c.aim_m)
    assert c.visibility == pytest.approx(float(v[0]))


def test_the_shared_circle_is_at_least_the_widest_turn_of_the_fleet(mixed) -> None:
    scenario, ctx = mixed
    s = replace(scenario, planner=replace(scenario.planner, loiter=replace(scenario.planner.loiter, layout="shared")))
    plan = _plan(s, ctx)
    assert plan.layout == "shared"
    [circle] = plan.circles
    assert circle.group == SHARED_GROUP and circle.radius_m >= 250
    assert not any("grown" in w for w in plan.warnings)  # planned wide enough, not grown after
    _check_envelopes(plan, s, s.vehicles)


def test_one_vehicle_alone_on_a_circle_of_a_wider_turner_is_reassigned_consistently(mixed) -> None:
    # three aircraft on two groups: two share a circle; the one who shares with the fast aircraft flies it at 250 m
    scenario, ctx = mixed
    third = VehicleState(id=3, sysid=3, position_m=(0.0, 300.0), course_rad=0.0, speed_m_s=15.0, alt_m=100.0,
                         airframe=scenario.vehicles[0].airframe)
    vs = (*scenario.vehicles, third)
    plan = _plan(scenario, ctx, vehicles=vs)
    _check_envelopes(plan, scenario, vs)
    shared = [a for a in plan.assignment.assignments if a.n_sharing == 2]
    assert {a.vehicle_id for a in shared} & {1, 3} and 2 in {a.vehicle_id for a in shared}  # a slow one with the fast one
    assert next(c for c in plan.circles if c.group == shared[0].group_id).radius_m == 250


def test_an_airframe_equal_to_the_scenarios_plans_exactly_as_none(mixed) -> None:
    scenario, ctx = mixed
    plain = replace(scenario, vehicles=tuple(replace(v, airframe=None, speed_m_s=25.0) for v in scenario.vehicles))
    same = replace(plain, vehicles=tuple(replace(v, airframe=scenario.airframe) for v in plain.vehicles))
    a, b = _plan(plain, ctx), _plan(same, ctx)
    ja, jb = plan_to_json(a, plain), plan_to_json(b, same)
    ja.pop("timing_ms"), jb.pop("timing_ms")
    assert ja == jb


def test_transition_times_use_each_vehicles_turns_and_speeds(mixed) -> None:
    scenario, _ = mixed
    from gcs_planner.model import CircleSpec

    circle = CircleSpec(center_m=(600.0, 300.0), radius_m=200.0, altitude_m=100.0)
    slow, fast = scenario.vehicles
    [[t_slow], [t_fast]] = transition_times([slow, fast], [circle], scenario.airframe)
    # the same pose and speed with the scenario's airframe: a different (200 m) turn, a different time
    [[t_plain]] = transition_times([replace(slow, airframe=None, speed_m_s=20.0)], [circle], scenario.airframe)
    [[t_slow_fast]] = transition_times([replace(slow, speed_m_s=20.0)], [circle], scenario.airframe)
    assert t_slow_fast == pytest.approx(t_slow * 15.0 / 18.0)  # 20 m/s is clipped into 12-18 m/s
    assert t_plain != pytest.approx(t_slow * 15.0 / 20.0)
    assert t_fast > 0 and t_slow > 0


# a cheap scenario for the property test: no city, 40 targets, coarse circles
_CHEAP = config_from_mapping(
    _mixed_doc() | {"city": {"buildings": []}, "targets_random": {"count": 40, "seed": 5, "speed_max_m_s": 10},
                    "planner": {**_mixed_doc()["planner"], "loiter": {"samples": 24, "layout": "auto"}}}
).scenario
_CHEAP_CTX = PlanningContext.from_scenario(_CHEAP)


@st.composite
def _airframes(draw) -> Airframe:
    lo = draw(st.floats(8.0, 30.0))
    hi = draw(st.floats(lo, lo + 20.0))
    return Airframe(speed_min_m_s=lo, speed_max_m_s=hi, turn_radius_min_m=draw(st.floats(40.0, 400.0)), altitude_m=100.0)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    frames=st.lists(st.one_of(st.none(), _airframes()), min_size=1, max_size=3),
    seed=st.integers(0, 2**16),
    groups=st.integers(1, 3),
)
def test_every_plan_keeps_each_aircraft_inside_its_own_envelope(frames, seed, groups) -> None:
    rng = np.random.default_rng(seed)
    vs = tuple(
        VehicleState(id=i + 1, sysid=i + 1, position_m=(float(rng.uniform(-300, 800)), float(rng.uniform(-300, 1000))),
                     course_rad=float(rng.uniform(-math.pi, math.pi)), speed_m_s=float(rng.uniform(5, 55)), alt_m=100.0,
                     airframe=f)
        for i, f in enumerate(frames)
    )
    s = replace(_CHEAP, vehicles=vs, planner=replace(_CHEAP.planner, groups=groups))
    plan = build_plan(s.targets, vs, s, rng=np.random.default_rng(seed), clock=lambda: 0.0, context=_CHEAP_CTX)
    _check_envelopes(plan, s, vs)
    if plan.layout == "shared":
        assert plan.circles[0].radius_m >= max((v.airframe or s.airframe).turn_radius_min_m for v in vs)


# --------------------------------------------------------------------------- flown in the built-in SITL


def test_the_sitl_gives_each_aircraft_its_own_limits() -> None:
    from sitl.sim import Simulation

    config = config_from_mapping(_mixed_doc())
    sim = Simulation(config.scenario, config.runtime.sitl, world=False, limit_turn_radius=True)
    lim = sim._limits  # noqa: SLF001 - what the dynamics are stepped with
    assert lim.speed_min_m_s.tolist() == [12, 22] and lim.speed_max_m_s.tolist() == [18, 32]
    assert sim._turn_radius_limit_m.tolist() == [80, 250]  # noqa: SLF001
    slow, fast = sim.params
    assert (slow["AIRSPEED_MIN"], slow["AIRSPEED_MAX"], slow["WP_LOITER_RAD"]) == (12, 18, 80)
    assert (fast["AIRSPEED_MIN"], fast["AIRSPEED_MAX"], fast["WP_LOITER_RAD"]) == (22, 32, 250)
    # the bank limit that makes the minimum turn at the top speed: tan(phi) = v^2 / (g r)
    assert math.tan(math.radians(slow["ROLL_LIMIT_DEG"])) == pytest.approx(18**2 / (9.80665 * 80), rel=1e-3)
    assert math.tan(math.radians(fast["ROLL_LIMIT_DEG"])) == pytest.approx(32**2 / (9.80665 * 250), rel=1e-3)


@pytest.fixture(scope="module")
def flown_mixed(tmp_path_factory: pytest.TempPathFactory):
    """The daemon and the built-in SITL in lock-step (real MAVLink 2 frames on memory links), a slow and a fast aircraft."""
    from gcs_planner.app.daemon import Daemon, DaemonOptions
    from gcs_planner.mavlink.fleet import Fleet
    from gcs_planner.mavlink.link import MemoryLink
    from gcs_planner.tracks.feed import TrackIngest
    from gcs_planner.tracks.tracker import MultiTargetTracker
    from sitl.sim import Simulation
    from sitl.testing import MemoryFeed, legacy_sensor

    path = tmp_path_factory.mktemp("mixed") / "mixed.yaml"
    doc = _mixed_doc()
    doc["planner"]["regroup_period_s"] = 1000.0  # plans on events only: the end shows the aircraft settled
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    config = load_config(path)
    scenario = config.scenario
    sim = Simulation(scenario, legacy_sensor(config.runtime.sitl), world=True)  # the picture from the first seconds
    feed = MemoryFeed()
    sim.add_feed(feed)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    fleet = Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0)
    daemon = Daemon(scenario, fleet, feed, TrackIngest(scenario.origin, MultiTargetTracker()), options=DaemonOptions(),
                    clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s, runner=InlinePlanRunner())
    samples = []
    start = time.monotonic()
    steps_per_s = int(round(sim.settings.rate_hz))
    for k in range(150 * steps_per_s):
        sim.step()
        daemon.step()
        if k % steps_per_s == 0:
            samples.append(sim.truth())
        assert time.monotonic() - start < 240, "the lock-step run is bounded"
    return scenario, sim, daemon, samples


@pytest.mark.slow
def test_a_slow_and_a_fast_airframe_fly_together_each_inside_its_envelope(flown_mixed) -> None:
    scenario, sim, daemon, samples = flown_mixed
    assert daemon.plans >= 1 and daemon.plan is not None
    by_sysid = {v.sysid: v.airframe for v in scenario.vehicles}
    states = {vs.sysid: vs for _, vs in daemon.vehicle_states()}
    assert {s: v.airframe for s, v in states.items()} == by_sysid  # the live states carry the configured airframes
    _check_envelopes(daemon.plan, scenario, [states[a.vehicle_id] for a in daemon.plan.assignment.assignments])
    truth = sim.truth()
    airspeed = np.array([t.airspeed_m_s for t in samples[5:]])  # (s, 2): after the first seconds in the air
    for i, sysid in enumerate(truth.sysids.tolist()):
        own = by_sysid[sysid]
        assert np.all(airspeed[:, i] >= own.speed_min_m_s - 1e-9) and np.all(airspeed[:, i] <= own.speed_max_m_s + 1e-9)
        rec = daemon.fleet.vehicles[sysid]
        assert rec.last_upload.startswith("ok"), rec.last_upload
        assert truth.modes[i] == "AUTO"
        cx, cy, r, *_ = rec.circle
        assert r >= own.turn_radius_min_m
        # joined: on its circle over the last 20 s
        d = np.array([math.hypot(t.aircraft_xyz_m[i, 0] - cx, t.aircraft_xyz_m[i, 1] - cy) for t in samples[-20:]])
        assert np.all(np.abs(d - r) <= 0.15 * r), (sysid, d, r)
    # the slow aircraft flew slower than the fast one ever can
    assert airspeed[:, 0].max() < airspeed[:, 1].min()
