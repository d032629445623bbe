"""The camera's gimbal model (issue 14): slew limits, end stops, frames, command sampling, and its
effect on the Monte Carlo's figures."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import config_from_mapping, load_scenario
from gcs_planner.errors import ConfigError, InputError
from gcs_planner.model import Gimbal
from gcs_planner.planning.gimbal import _HORIZONTAL_EPS  # noqa: PLC2701 - the threshold the test allows for
from gcs_planner.planning.gimbal import (
    GimbalAttitude,
    GimbalCommand,
    attitude_boresight,
    body_yaw_to_earth,
    clamp_to_limits,
    command_due,
    command_from_boresight,
    command_instants_s,
    earth_yaw_to_body,
    initial_attitude,
    pitch_yaw_from_quaternion,
    pitch_yaw_from_vectors,
    quaternion_from_pitch_yaw,
    slew,
    vectors_from_pitch_yaw,
    wrap_deg,
)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper.yaml"

angle = st.floats(-720.0, 720.0, allow_nan=False)
pitch = st.floats(-90.0, 90.0, allow_nan=False)


@st.composite
def gimbals(draw: st.DrawFn) -> Gimbal:
    lo = draw(st.floats(-90.0, 80.0))
    hi = draw(st.floats(lo + 1.0, 90.0))
    limited = draw(st.booleans())
    ylo = draw(st.floats(-180.0, 170.0)) if limited else None
    yhi = draw(st.floats(ylo + 1.0, 180.0)) if limited else None
    rate = draw(st.floats(0.5, 400.0))
    return Gimbal(pitch_min_deg=lo, pitch_max_deg=hi, yaw_min_deg=ylo, yaw_max_deg=yhi, slew_rate_deg_s=rate)


def _att(p: float, y: float) -> GimbalAttitude:
    return GimbalAttitude(pitch_deg=np.array([p]), yaw_deg=np.array([y]))


def _cmd(p: float, y: float, lock: bool = True) -> GimbalCommand:
    return GimbalCommand(pitch_deg=np.array([p]), yaw_deg=np.array([y]), yaw_lock=np.array([lock]))


def _inside(att: GimbalAttitude, g: Gimbal) -> bool:
    ok = bool(((att.pitch_deg >= g.pitch_min_deg - 1e-9) & (att.pitch_deg <= g.pitch_max_deg + 1e-9)).all())
    if not g.yaw_limited:
        ok &= bool(((att.yaw_deg >= -180.0) & (att.yaw_deg < 180.0)).all())
    else:  # inside its range, 180 included when it is the end stop
        ok &= bool(((att.yaw_deg >= g.yaw_min_deg - 1e-9) & (att.yaw_deg <= g.yaw_max_deg + 1e-9)).all())
    return ok


# --------------------------------------------------------------------------- properties of the model


@settings(max_examples=300, deadline=None)
@given(g=gimbals(), p0=pitch, y0=angle, pc=pitch, yc=angle, heading=angle, lock=st.booleans(), dt=st.floats(0.0, 2.0))
def test_a_step_never_exceeds_the_slew_rate_and_stays_inside_the_limits(g, p0, y0, pc, yc, heading, lock, dt):
    start = slew(_att(p0, y0), _cmd(math.nan, math.nan), heading_deg=heading, gimbal=g, dt_s=0.0)  # put inside
    assert _inside(start, g)
    new = slew(start, _cmd(pc, yc, lock), heading_deg=heading, gimbal=g, dt_s=dt)
    assert _inside(new, g)
    step = g.slew_rate_deg_s * dt
    assert abs(new.pitch_deg[0] - start.pitch_deg[0]) <= step + 1e-9
    assert abs(wrap_deg(new.yaw_deg[0] - start.yaw_deg[0])) <= step + 1e-9
    if g.yaw_limited:  # inside an interval the yaw moves the straight way, never through the end stops
        assert abs(new.yaw_deg[0] - start.yaw_deg[0]) <= step + 1e-9


@settings(max_examples=150, deadline=None)
@given(g=gimbals(), p0=pitch, y0=angle, pc=pitch, yc=angle, heading=angle, lock=st.booleans(), dt=st.floats(0.1, 1.0))
def test_a_constant_command_is_reached_and_held(g, p0, y0, pc, yc, heading, lock, dt):
    g = replace(g, slew_rate_deg_s=max(g.slew_rate_deg_s, 5.0))
    att = _att(p0, y0)
    cmd = _cmd(pc, yc, lock)
    want_p, want_y = clamp_to_limits(np.array([pc]), earth_yaw_to_body([yc], [heading]) if lock else np.array([yc]), g)
    steps = math.ceil(360.0 / (g.slew_rate_deg_s * dt)) + 1
    for _ in range(steps):
        att = slew(att, cmd, heading_deg=heading, gimbal=g, dt_s=dt)
    assert att.pitch_deg[0] == pytest.approx(want_p[0], abs=1e-9)
    assert abs(wrap_deg(att.yaw_deg[0] - want_y[0])) <= 1e-9
    again = slew(att, cmd, heading_deg=heading, gimbal=g, dt_s=dt)
    assert abs(wrap_deg(again.yaw_deg[0] - att.yaw_deg[0])) <= 1e-9 and again.pitch_deg[0] == pytest.approx(att.pitch_deg[0])


@settings(max_examples=300, deadline=None)
@given(y0=angle, yc=angle, rate=st.floats(1.0, 200.0))
def test_unlimited_yaw_turns_the_short_way_round(y0, yc, rate):
    g = Gimbal(slew_rate_deg_s=rate)
    new = slew(_att(-45.0, y0), _cmd(-45.0, yc, False), heading_deg=0.0, gimbal=g, dt_s=0.1)
    short = float(wrap_deg(yc - y0))  # in [-180, 180): exactly behind turns left
    moved = float(wrap_deg(new.yaw_deg[0] - wrap_deg(y0)))
    assert moved == pytest.approx(math.copysign(min(abs(short), rate * 0.1), short), abs=1e-9)


def test_unlimited_yaw_crosses_the_tail_rather_than_going_the_long_way():
    g = Gimbal(slew_rate_deg_s=10.0)
    new = slew(_att(-30.0, 170.0), _cmd(-30.0, -170.0, False), heading_deg=0.0, gimbal=g, dt_s=0.5)
    assert new.yaw_deg[0] == pytest.approx(175.0)
    new = slew(new, _cmd(-30.0, -170.0, False), heading_deg=0.0, gimbal=g, dt_s=1.0)
    assert new.yaw_deg[0] == pytest.approx(-175.0)


def test_limited_yaw_goes_round_inside_its_range_and_stops_at_the_nearer_end():
    g = Gimbal(yaw_min_deg=-170.0, yaw_max_deg=170.0, slew_rate_deg_s=100.0)
    # from 160 to -160 the short way (through 180) is behind the end stop: it turns the long way, left
    att = slew(_att(-30.0, 160.0), _cmd(-30.0, -160.0, False), heading_deg=0.0, gimbal=g, dt_s=1.0)
    assert att.yaw_deg[0] == pytest.approx(60.0)
    # a command behind the tail, beyond the stops, stops at the end nearer in angle
    assert clamp_to_limits([0.0], [179.0], g)[1][0] == 170.0
    assert clamp_to_limits([0.0], [-179.0], g)[1][0] == -170.0
    narrow = Gimbal(yaw_min_deg=-30.0, yaw_max_deg=100.0)
    assert clamp_to_limits([0.0], [-179.0], narrow)[1][0] == 100.0  # 81 degrees away, the other stop 149
    assert clamp_to_limits([0.0], [-120.0], narrow)[1][0] == -30.0


def test_pitch_is_clipped_to_its_limits():
    g = Gimbal(pitch_min_deg=-60.0, pitch_max_deg=0.0, slew_rate_deg_s=1000.0)
    att = slew(_att(-10.0, 0.0), _cmd(-90.0, 0.0), heading_deg=0.0, gimbal=g, dt_s=1.0)
    assert att.pitch_deg[0] == -60.0
    att = slew(att, _cmd(30.0, 0.0), heading_deg=0.0, gimbal=g, dt_s=1.0)
    assert att.pitch_deg[0] == 0.0
    assert initial_attitude(2, g).pitch_deg.tolist() == [-60.0, -60.0]  # at rest: as near straight down as it goes


def test_a_yaw_locked_command_holds_its_earth_yaw_while_the_aircraft_turns():
    g = Gimbal(slew_rate_deg_s=90.0)
    att = _att(-45.0, 0.0)
    cmd = _cmd(-45.0, 90.0, True)  # look east
    for k in range(40):  # the aircraft turns at 5 deg/s
        heading = 5.0 * k * 0.5
        att = slew(att, cmd, heading_deg=heading, gimbal=g, dt_s=0.5)
    assert float(body_yaw_to_earth(att.yaw_deg, heading)[0]) == pytest.approx(90.0)
    # without yaw lock the same numbers are relative to the nose
    att = slew(_att(-45.0, 0.0), _cmd(-45.0, 90.0, False), heading_deg=heading, gimbal=g, dt_s=2.0)
    assert att.yaw_deg[0] == pytest.approx(90.0)


def test_nan_axes_are_held_and_vectorised_over_aircraft():
    g = Gimbal(slew_rate_deg_s=10.0)
    att = GimbalAttitude(pitch_deg=np.array([-20.0, -80.0, -45.0]), yaw_deg=np.array([0.0, 50.0, -90.0]))
    cmd = GimbalCommand(pitch_deg=np.array([math.nan, -90.0, -40.0]), yaw_deg=np.array([30.0, math.nan, -90.0]),
                        yaw_lock=np.array([False, False, False]))
    new = slew(att, cmd, heading_deg=np.zeros(3), gimbal=g, dt_s=1.0)
    assert new.pitch_deg.tolist() == [-20.0, -90.0, -40.0]
    assert new.yaw_deg.tolist() == [10.0, 50.0, -90.0]
    with pytest.raises(InputError, match="dt_s"):
        slew(att, cmd, heading_deg=np.zeros(3), gimbal=g, dt_s=-1.0)


# --------------------------------------------------------------------------- frames and conversions


@settings(max_examples=300, deadline=None)
@given(v=st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False)] * 3).filter(lambda t: math.hypot(*t) > 1e-3))
def test_vectors_and_angles_round_trip(v):
    vec = np.array([v])
    p, y = pitch_yaw_from_vectors(vec)
    assert -90.0 <= p[0] <= 90.0 and -180.0 <= y[0] < 180.0
    # a horizontal part below _HORIZONTAL_EPS counts as vertical (its azimuth the fallback): off by up to twice it
    np.testing.assert_allclose(vectors_from_pitch_yaw(p, y), vec / np.linalg.norm(vec), atol=2 * _HORIZONTAL_EPS + 1e-12)
    p2, y2 = pitch_yaw_from_quaternion(quaternion_from_pitch_yaw(p, y))
    assert p2[0] == pytest.approx(p[0], abs=1e-6)
    if abs(p[0]) < 89.9:  # the yaw of a vertical attitude is arbitrary
        assert abs(wrap_deg(y2[0] - y[0])) < 1e-6


def test_angle_conventions():
    p, y = pitch_yaw_from_vectors([[0.0, 1.0, 0.0], [1.0, 0.0, -1.0], [0.0, -1.0, 0.0], [0.0, 0.0, -5.0]], yaw_fallback_deg=[0, 0, 0, 33])
    assert p.tolist() == pytest.approx([0.0, -45.0, 0.0, -90.0])
    assert y.tolist() == pytest.approx([0.0, 90.0, -180.0, 33.0])  # north, east, south; vertical: the fallback
    assert earth_yaw_to_body([90.0], [80.0])[0] == pytest.approx(10.0)
    assert body_yaw_to_earth([-20.0], [10.0])[0] == pytest.approx(-10.0)
    # MAVLink: q of pitch -90 (down) is a rotation about the y axis (FRD), w = cos 45
    np.testing.assert_allclose(quaternion_from_pitch_yaw([-90.0], [0.0])[0], [math.sqrt(0.5), 0.0, -math.sqrt(0.5), 0.0])
    with pytest.raises(InputError):
        pitch_yaw_from_vectors([[0.0, 0.0, 0.0]])


def test_a_boresight_commanded_is_the_boresight_reached():
    g = Gimbal(slew_rate_deg_s=1e6)
    heading = np.array([10.0, 200.0])
    want = np.array([[0.3, -0.2, -0.9], [-0.5, 0.1, -0.4]])
    want /= np.linalg.norm(want, axis=1)[:, None]
    att = initial_attitude(2, g)
    cmd = command_from_boresight(want, att, heading)
    assert cmd.yaw_lock.all()
    att = slew(att, cmd, heading_deg=heading, gimbal=g, dt_s=1.0)
    np.testing.assert_allclose(attitude_boresight(att, heading), want, atol=1e-12)
    # straight down keeps the yaw the mount has
    down = command_from_boresight(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]]), att, heading)
    np.testing.assert_allclose(wrap_deg(down.yaw_deg - body_yaw_to_earth(att.yaw_deg, heading)), 0.0, atol=1e-9)


# --------------------------------------------------------------------------- command sampling


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(0.1, 20.0), cuts=st.lists(st.floats(0.0, 30.0), min_size=1, max_size=6))
def test_command_instants_of_consecutive_windows_are_the_grid(rate, cuts):
    edges = sorted({0.0, 30.0, *cuts})
    got = np.concatenate([command_instants_s(a, b, rate) for a, b in zip(edges[:-1], edges[1:], strict=True)])
    np.testing.assert_allclose(got, command_instants_s(0.0, 30.0, rate))
    assert len(got) == math.ceil(30.0 * rate - 1e-9)


def test_command_due_at_the_rate():
    assert command_due(0.0, None, 2.0)
    assert not command_due(0.49, 0.0, 2.0) and command_due(0.5, 0.0, 2.0)
    with pytest.raises(InputError, match="command_rate_hz"):
        command_instants_s(0.0, 1.0, 0.0)


# --------------------------------------------------------------------------- config keys


def _config(gimbal: dict | None) -> dict:
    doc = yaml.safe_load(CONFIG.read_text())
    if gimbal is not None:
        doc["camera"]["gimbal"] = gimbal
    return doc


def test_config_defaults_are_the_issues():
    g = config_from_mapping(_config(None)).scenario.camera.gimbal
    assert g == Gimbal(model="slew", pitch_min_deg=-90.0, pitch_max_deg=0.0, yaw_min_deg=None, yaw_max_deg=None,
                       slew_rate_deg_s=90.0, command_rate_hz=2.0)
    g = config_from_mapping(_config({"yaw_min_deg": -170, "yaw_max_deg": 170, "model": "ideal"})).scenario.camera.gimbal
    assert (g.yaw_min_deg, g.yaw_max_deg, g.model, g.yaw_limited) == (-170, 170, "ideal", True)


@pytest.mark.parametrize(("gimbal", "path", "words"), [
    ({"pitch_min_deg": 10, "pitch_max_deg": 0}, "camera.gimbal.pitch_max_deg", "must exceed camera.gimbal.pitch_min_deg"),
    ({"yaw_min_deg": -30}, "camera.gimbal.yaw_max_deg", "give both yaw limits"),
    ({"yaw_max_deg": 30, "yaw_min_deg": None}, "camera.gimbal.yaw_min_deg", "give both yaw limits"),
    ({"yaw_min_deg": 30, "yaw_max_deg": -30}, "camera.gimbal.yaw_max_deg", "must exceed camera.gimbal.yaw_min_deg"),
    ({"yaw_min_deg": -200, "yaw_max_deg": 30}, "camera.gimbal.yaw_min_deg", "at least -180"),
    ({"pitch_min_deg": -120}, "camera.gimbal.pitch_min_deg", "at least -90"),
    ({"slew_rate_deg_s": 0}, "camera.gimbal.slew_rate_deg_s", "above 0"),
    ({"command_rate_hz": -1}, "camera.gimbal.command_rate_hz", "above 0"),
    ({"model": "instant"}, "camera.gimbal.model", "'slew' or 'ideal'"),
    ({"slew_rate": 5}, "camera.gimbal.slew_rate", "did you mean slew_rate_deg_s"),
])
def test_config_mistakes_name_the_key(gimbal, path, words):
    with pytest.raises(ConfigError) as info:
        config_from_mapping(_config(gimbal))
    [problem] = info.value.problems
    assert problem.path == path and words in problem.message, problem


# --------------------------------------------------------------------------- the Monte Carlo


@pytest.mark.slow
def test_a_slow_gimbal_sees_less_than_the_ideal_one_on_the_same_map():
    from gcs_planner.sim.export import load_map  # noqa: F401  (the exports are checked through MapResult.npz)
    from gcs_planner.sim.montecarlo import run_map
    from gcs_planner.sim.settings import MonteCarloSettings

    base = load_scenario(CONFIG)
    mc = MonteCarloSettings(maps=1, minutes=0.75, seed=4, snapshots=0)

    def run(gimbal: Gimbal):
        scenario = replace(base, camera=replace(base.camera, gimbal=gimbal))
        return run_map(scenario, mc, 0, clock=lambda: 0.0)

    ideal = run(Gimbal(model="ideal"))
    slow = run(Gimbal(model="slew", slew_rate_deg_s=3.0, command_rate_hz=0.5))
    default = run(Gimbal())
    assert slow.mean < ideal.mean - 0.05, (slow.mean, ideal.mean)
    assert slow.mean < default.mean
    # the same maps and targets: only the cameras differ
    assert slow.built_fraction == ideal.built_fraction and slow.n_targets == ideal.n_targets
    import io

    with np.load(io.BytesIO(slow.npz)) as z:
        bore, cmd = z["camera_boresight"].astype(float), z["camera_command"].astype(float)
    p, _ = pitch_yaw_from_vectors(bore.reshape(-1, 3))
    assert (p <= 1e-4).all() and (p >= -90.0 - 1e-4).all()
    # the slow mount lags: from the first command the boresight turns at most 3 deg/s on each axis,
    # so the angle between seconds stays under the two axes' combined turn plus the aircraft's own turn
    turn = np.degrees(np.arccos(np.clip(np.einsum("tak,tak->ta", bore[1:], bore[:-1]), -1.0, 1.0)))
    assert turn.max() < 3.0 * math.sqrt(2.0) + 12.0
    assert np.degrees(np.arccos(np.clip(np.einsum("tak,tak->ta", bore, cmd), -1.0, 1.0))).max() > 20.0
    with np.load(io.BytesIO(ideal.npz)) as z:
        np.testing.assert_array_equal(z["camera_boresight"], z["camera_command"])


# --------------------------------------------------------------------------- the demo's judge


def test_the_demo_judges_with_the_reached_boresight_unless_ideal():
    from gcs_planner.app import demo
    from gcs_planner.planning.line_of_sight import LineOfSight

    base = load_scenario(CONFIG)
    scenario = replace(base, buildings=())
    los = LineOfSight.from_buildings((), backend="numpy")
    uav = np.array([[250.0, 350.0, 100.0]])
    targets = np.array([[250.0, 350.0], [480.0, 350.0]])  # below it, and 230 m east, both inside the area
    sample = demo._Sample(t_s=0.0, uav_xyz=uav, targets_xy=targets, modes=("AUTO",), aims=np.array([[480.0, 350.0]]),
                          known_xy=targets[1:], boresight=None)
    pointed = demo._sample_visible(sample, scenario, los)  # ideal: at the known target, at once
    east = demo._sample_visible(replace(sample, boresight=np.array([[1.0, 0.0, -0.25]]) / math.hypot(1.0, 0.25)), scenario, los)
    west = demo._sample_visible(replace(sample, boresight=np.array([[-1.0, 0.0, -0.25]]) / math.hypot(1.0, 0.25)), scenario, los)
    assert (pointed, east, west) == (0.5, 0.5, 0.0)  # a mount still facing away sees neither
