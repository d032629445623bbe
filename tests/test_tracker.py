"""The multi-target tracker (gcs_planner.tracks.tracker): properties, seeded regressions, the clock, the config."""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from scipy.optimize import linear_sum_assignment
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import config_from_mapping
from gcs_planner.errors import ConfigError
from gcs_planner.settings import TrackerSettings
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.tracker import MultiTargetTracker

SENSOR = np.array([-20_000.0, 0.0, 8_000.0])


def _dwell(t_s: float, z: np.ndarray, *, sigma_m: float = 3.0, rr: np.ndarray | None = None, ids=None, vel=None) -> Dwell:
    z = np.asarray(z, float).reshape(-1, 2)
    k = len(z)
    return Dwell(
        t_s=t_s,
        positions_m=z,
        position_cov_m2=np.broadcast_to(np.eye(2) * sigma_m**2, (k, 2, 2)),
        sensor_m=SENSOR,
        range_rate_m_s=rr,
        range_rate_sigma_m_s=None if rr is None else np.full(k, 0.5),
        track_ids=ids,
        velocities_m_s=vel,
    )


def _range_rates(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    d = p - SENSOR[:2]
    return (d * v).sum(1) / np.sqrt((d**2).sum(1) + SENSOR[2] ** 2)


def _all_pd(tr: MultiTargetTracker) -> bool:
    p = tr._p
    sym = np.allclose(p, p.transpose(0, 2, 1), atol=1e-9 * max(1.0, float(np.abs(p).max(initial=1.0))))
    return sym and bool((np.linalg.eigvalsh(p) > 0).all())


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_targets=st.integers(0, 6),
    n_clutter=st.integers(0, 8),
    dt=st.floats(0.5, 10.0),
    use_rr=st.booleans(),
    maneuver=st.sampled_from([0.0, 20.0]),
    stop=st.sampled_from([0.0, 0.2]),
)
def test_covariance_stays_symmetric_positive_definite(seed, n_targets, n_clutter, dt, use_rr, maneuver, stop):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 300, (n_targets, 2))
    v = rng.uniform(-12, 12, (n_targets, 2))
    tr = MultiTargetTracker(TrackerSettings(clutter_per_km2=50.0, maneuver_noise_m2_s3=maneuver, stop_probability=stop))
    for k in range(12):
        t = k * dt
        seen = rng.random(n_targets) < 0.8
        z = np.vstack([p[seen] + v[seen] * t + rng.normal(0, 3, (seen.sum(), 2)), rng.uniform(0, 300, (n_clutter, 2))])
        rr = np.concatenate([_range_rates(p[seen] + v[seen] * t, v[seen]), rng.uniform(-20, 20, n_clutter)]) if use_rr else None
        tr.update(_dwell(t, z, rr=rr))
        assert _all_pd(tr)
        e = tr.estimates(t + dt / 2)
        assert np.isfinite(e.positions_m).all() and (np.linalg.eigvalsh(e.covariances) > 0).all()


@settings(max_examples=25, deadline=None)
@given(coast_s=st.floats(5.0, 60.0), dt=st.floats(1.0, 8.0))
def test_undetected_track_coasts_with_growing_covariance_then_is_deleted(coast_s, dt):
    tr = MultiTargetTracker(TrackerSettings(coast_s=coast_s))
    for k in range(5):  # a mature track (young ones, fewer than confirm_n detections, do not coast)
        tr.update(_dwell(5.0 * k, [[100.0 + 50.0 * k, 0.0]]))
    last_seen, trace, t = 20.0, 0.0, 20.0
    while True:
        t += dt
        tr.update(_dwell(t, np.zeros((0, 2))))
        e = tr.estimates(t)
        if t - last_seen > coast_s:
            assert len(e) == 0 and len(tr) == 0  # deleted once the coast time is over
            break
        assert len(e) == 1 and e.coasting[0]
        assert e.since_update_s[0] == pytest.approx(t - last_seen)
        new_trace = float(np.trace(e.covariances[0]))
        assert new_trace > trace  # the uncertainty grows
        trace = new_trace
        assert e.positions_m[0, 0] == pytest.approx(300.0 + 10.0 * (t - last_seen), abs=5.0)  # predicted on at 10 m/s


@settings(max_examples=40, deadline=None)
@given(
    ids=st.lists(st.integers(1, 50), min_size=1, max_size=8),
    seed=st.integers(0, 2**32 - 1),
    with_velocity=st.booleans(),
)
def test_id_bearing_report_always_updates_its_track(ids, seed, with_velocity):
    rng = np.random.default_rng(seed)
    tr = MultiTargetTracker()
    # first: some id-less detections and an earlier report of some of the ids
    tr.update(_dwell(0.0, rng.uniform(0, 500, (5, 2))))
    tr.update(_dwell(1.0, rng.uniform(0, 500, (len(ids), 2)), ids=ids))
    z = rng.uniform(0, 500, (len(ids), 2))
    vel = rng.uniform(-10, 10, (len(ids), 2)) if with_velocity else None
    tr.update(_dwell(2.0, z, ids=ids, vel=vel, sigma_m=0.01))
    e = tr.estimates(2.0)
    for i, tid in enumerate(ids):
        last = len(ids) - 1 - ids[::-1].index(tid)  # the newest report of the id wins
        (row,) = np.flatnonzero(e.ids == tid)
        assert e.since_update_s[row] == 0.0 and not e.coasting[row]
        assert np.allclose(e.positions_m[row], z[last], atol=0.05)
    assert len(set(e.ids.tolist())) == len(e.ids)


def _crossing(seed: int, n_dwells: int = 24, n_clutter: int = 10, use_rr: bool = True):
    """Two pairs of targets crossing at right angles (at 60 s and 80 s) in a 400 x 400 m area, with clutter.

    Returns per dwell the estimates, the distances (tracks x targets) and the true positions.
    """
    rng = np.random.default_rng(seed)
    meet = np.array([[150.0, 200.0], [150.0, 200.0], [280.0, 120.0], [280.0, 120.0]])
    t_meet = np.array([60.0, 60.0, 80.0, 80.0])
    v = np.array([[3.0, 3.0], [-3.0, 3.0], [2.5, -2.5], [2.5, 2.5]]) * np.sqrt(2.0)
    p0 = meet - v * t_meet[:, None]
    tr = MultiTargetTracker(TrackerSettings(clutter_per_km2=n_clutter / 0.16))
    out = []
    for k in range(n_dwells):
        t = 5.0 * k
        p = p0 + v * t
        seen = rng.random(4) < 0.9
        z = np.vstack([p[seen] + rng.normal(0, 3, (seen.sum(), 2)), rng.uniform(0, 400, (n_clutter, 2))])
        rr = np.concatenate([_range_rates(p[seen], v[seen]), rng.uniform(-30, 30, n_clutter)]) if use_rr else None
        tr.update(_dwell(t, z, rr=rr))
        e = tr.estimates(t)
        d = np.linalg.norm(e.positions_m[:, None, :] - p[None, :, :], axis=2)
        out.append((e, d, p))
    return out


def _matches(d: np.ndarray, cutoff_m: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """Tracks matched to targets one to one (minimum total distance, pairs under ``cutoff_m`` only), as GOSPA does."""
    c = np.minimum(d, cutoff_m)
    rows, cols = linear_sum_assignment(c)
    ok = d[rows, cols] < cutoff_m
    return rows[ok], cols[ok]


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize(("use_rr", "n_clutter"), [(True, 10), (False, 2)])
def test_crossing_targets_in_clutter_keep_their_identities(seed, use_rr, n_clutter):
    # identity is judged only where the targets can be told apart: at the dwell of a crossing two
    # targets stand within a metre of each other and no measurement says which is which (what
    # must hold is that each track is back on its own target at the next dwell, 40 m apart)
    owner: dict[int, int] = {}
    for k, (e, d, p) in enumerate(_crossing(seed, use_rr=use_rr, n_clutter=n_clutter)):
        rows, cols = _matches(d)
        if k >= 4:
            assert len(cols) == 4, f"dwell {k}: targets {sorted(set(range(4)) - set(cols.tolist()))} have no track"
        sep = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(4) * 1e9
        for row, truth in zip(rows.tolist(), cols.tolist(), strict=True):
            if sep[truth].min() < 10.0:
                continue
            tid = int(e.ids[row])
            assert owner.setdefault(tid, truth) == truth, f"dwell {k}: track {tid} switched from target {owner[tid]} to {truth}"
        assert len(set(owner)) == 4 or k < 4, f"dwell {k}: {len(set(owner))} track ids for 4 targets"


@pytest.mark.parametrize("seed", [1, 2])
def test_crossing_targets_in_clutter_track_count_equals_true_count(seed):
    for k, (e, _d, _p) in enumerate(_crossing(seed, use_rr=True, n_clutter=10)):
        if k >= 4:  # confirmed by then (3 of 5)
            assert len(e) == 4, f"dwell {k}: {len(e)} tracks for 4 targets"


def test_tracks_age_by_the_feed_clock_only(monkeypatch):
    """Dwells at simulated 0, 5, 10 ... s, fed as fast as the machine goes: ages are feed time."""
    def no_wall_clock(*_a, **_k):
        raise AssertionError("the tracker read the wall clock")

    tr = MultiTargetTracker(TrackerSettings(coast_s=30.0))
    for name in ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns"):
        monkeypatch.setattr(time, name, no_wall_clock)
    for k in range(5):
        tr.update(_dwell(5.0 * k, [[10.0 * k, 0.0]]))
    e = tr.estimates(20.0)
    assert len(e) == 1 and e.since_update_s[0] == 0.0
    for k in range(5, 11):  # not detected any more: 5 s of feed time per dwell
        tr.update(_dwell(5.0 * k, np.zeros((0, 2))))
        e = tr.estimates(5.0 * k)
        assert len(e) == 1 and e.since_update_s[0] == pytest.approx(5.0 * k - 20.0)
    tr.update(_dwell(55.0, np.zeros((0, 2))))  # 35 s after its last detection: past the coast time
    assert len(tr.estimates(55.0)) == 0
    monkeypatch.undo()


def test_out_of_order_dwell_is_refused_and_counted():
    tr = MultiTargetTracker()
    tr.update(_dwell(10.0, [[0.0, 0.0]]))
    tr.update(_dwell(5.0, [[100.0, 0.0]]))
    assert tr.out_of_order_dwells == 1 and len(tr) == 1 and tr.time_s == 10.0


def test_tentative_tracks_from_clutter_are_deleted_and_not_reported():
    rng = np.random.default_rng(5)
    tr = MultiTargetTracker(TrackerSettings(clutter_per_km2=30 / 0.25))
    for k in range(20):
        tr.update(_dwell(5.0 * k, rng.uniform(0, 500, (30, 2))))
    e = tr.estimates(95.0)
    assert len(e) <= 2  # clutter only: hardly ever confirmed
    assert len(tr) < 30 * 4  # tentative tracks die within their first 5 dwells


def test_range_rate_narrows_the_velocity_of_a_new_track():
    v = np.array([[-8.0, 3.0]])
    p = np.array([[100.0, 50.0]])
    with_rr = MultiTargetTracker(TrackerSettings(confirm_m=1))
    without = MultiTargetTracker(TrackerSettings(confirm_m=1, range_rate="ignore"))
    for tr in (with_rr, without):
        tr.update(_dwell(0.0, p, rr=_range_rates(p, v)))
    a, b = with_rr.estimates(0.0), without.estimates(0.0)
    assert a.covariances[0, 2, 2] < 0.1 * b.covariances[0, 2, 2]  # east is nearly the line of sight
    assert a.velocities_m_s[0, 0] == pytest.approx(-8.0, abs=1.0)


def _turning_target_track_ids(maneuver_noise_m2_s3: float, stitch_noise_m2_s3: float = 0.0) -> tuple[list[list[int]], list[int]]:
    """A target at 12 m/s east that turns north between two dwells (at 32.5 s).

    Returns per dwell the ids of the tracks within 15 m of it, and the number of tracks reported.
    """
    tr = MultiTargetTracker(
        TrackerSettings(maneuver_noise_m2_s3=maneuver_noise_m2_s3, stitch_noise_m2_s3=stitch_noise_m2_s3, clutter_per_km2=50.0)
    )
    out, counts = [], []
    for k in range(14):
        t = 5.0 * k
        if t <= 32.5:
            p, v = np.array([12.0 * t, 0.0]), np.array([12.0, 0.0])
        else:
            p, v = np.array([12.0 * 32.5, 12.0 * (t - 32.5)]), np.array([0.0, 12.0])
        tr.update(_dwell(t, p[None], rr=_range_rates(p[None], v[None])))
        e = tr.estimates(t)
        out.append(e.ids[np.linalg.norm(e.positions_m - p, axis=1) < 15.0].tolist())
        counts.append(len(e))
    return out, counts


def test_maneuver_pass_keeps_a_turning_target_on_its_track():
    plain, n_plain = _turning_target_track_ids(0.0)
    widened, n_widened = _turning_target_track_ids(20.0)
    # without the second pass the turn breaks the track: a new one takes over after it is confirmed
    assert len({i for ids in plain for i in ids}) == 2 and [] in plain[7:] and 2 in n_plain  # the old one coasts on
    # with it, one track follows the target through the turn, on it at every dwell after confirmation
    assert all(len(ids) == 1 for ids in widened[2:]) and len({i for ids in widened for i in ids}) == 1 and max(n_widened) == 1


def test_stitching_hands_a_turned_target_its_old_id():
    ids, n = _turning_target_track_ids(0.0, stitch_noise_m2_s3=20.0)
    # the turn breaks the track; the new one, once confirmed, continues the coasting one under its id
    assert [] in ids[7:]
    assert len({i for d in ids for i in d}) == 1 and ids[-1] != [] and max(n) == 1


@pytest.mark.parametrize("stop_probability", [0.0, 0.3])
def test_stop_hypothesis_coasts_a_vanished_target_near_where_it_vanished(stop_probability):
    tr = MultiTargetTracker(TrackerSettings(stop_probability=stop_probability))
    for k in range(6):
        tr.update(_dwell(5.0 * k, [[10.0 * 5.0 * k, 0.0]]))  # 10 m/s east, last seen at x = 250 m, t = 25 s
    for k in range(6, 10):
        tr.update(_dwell(5.0 * k, np.zeros((0, 2))))
    e = tr.estimates(45.0)
    assert len(e) == 1 and _all_pd(tr)
    run_on = 250.0 + 10.0 * 20.0
    if stop_probability == 0.0:
        assert e.positions_m[0, 0] == pytest.approx(run_on, abs=5.0)
    else:  # the velocity shrinks miss by miss: it stays much nearer where it vanished, its uncertainty covers both
        assert 250.0 <= e.positions_m[0, 0] < 250.0 + 0.5 * (run_on - 250.0)
        assert np.sqrt(e.covariances[0, 0, 0]) > 0.2 * (run_on - e.positions_m[0, 0])


@pytest.mark.parametrize("horizon_s", [0.0, 7.0])
def test_coasting_track_is_reported_still_after_the_coast_prediction_horizon(horizon_s):
    """``coast_predict_s``: a lost target is reported where its track had got to ``horizon_s`` after its last
    detection, still; the filter itself coasts on, and a detected track is reported as the filter has it."""
    free, held = MultiTargetTracker(TrackerSettings()), MultiTargetTracker(TrackerSettings(coast_predict_s=horizon_s))
    for k in range(6):  # 10 m/s east, last seen at x = 250 m, t = 25 s; a second target, standing, always seen
        for tr in (free, held):
            tr.update(_dwell(5.0 * k, [[10.0 * 5.0 * k, 0.0], [0.0, 300.0]]))
    for k in range(6, 10):
        for tr in (free, held):
            tr.update(_dwell(5.0 * k, [[0.0, 300.0]]))
    a, b = free.estimates(47.0), held.estimates(47.0)
    ia, ib = np.argsort(a.positions_m[:, 1]), np.argsort(b.positions_m[:, 1])
    a_pos, b_pos, b_vel = a.positions_m[ia], b.positions_m[ib], b.velocities_m_s[ib]
    assert list(b.coasting[ib]) == [True, False] and b.since_update_s[ib][0] == pytest.approx(22.0)
    v = a.velocities_m_s[ia][0]
    assert v[0] == pytest.approx(10.0, abs=1.0)
    np.testing.assert_allclose(b_pos[0], a_pos[0] - v * (22.0 - horizon_s), atol=1e-9)  # the prediction stopped at horizon_s
    assert b_vel[0].tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(b_pos[1], a_pos[1])  # the detected track: as it is
    np.testing.assert_array_equal(b.covariances[ib], a.covariances[ia])  # the uncertainty still grows
    np.testing.assert_array_equal(held._x, free._x)  # the filter's state: unchanged


def _config(tracker: dict) -> dict:
    with open("configs/paper.yaml") as f:
        d = yaml.safe_load(f)
    d["tracks"] = {"tracker": tracker}
    return d


def test_config_keys(monkeypatch):
    monkeypatch.chdir(__file__.rsplit("/tests/", 1)[0])
    cfg = config_from_mapping(_config({"coast_s": 45, "confirm_m": 2, "confirm_n": 4, "range_rate": "gate", "coast_predict_s": 5}))
    t = cfg.runtime.tracks.tracker
    assert (t.coast_s, t.confirm_m, t.confirm_n, t.range_rate, t.coast_predict_s) == (45, 2, 4, "gate", 5)
    assert config_from_mapping(_config({})).runtime.tracks.tracker.coast_predict_s is None
    with pytest.raises(ConfigError, match="tracks.tracker.coast_predict_s"):
        config_from_mapping(_config({"coast_predict_s": -1}))
    with pytest.raises(ConfigError, match="tracks.tracker.coast: unknown key"):
        config_from_mapping(_config({"coast": 45}))
    with pytest.raises(ConfigError, match="confirm_m 6 must be between 1 and confirm_n"):
        config_from_mapping(_config({"confirm_m": 6}))
