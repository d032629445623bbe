"""Targets, the GMTI sensor and feed, fast geodetic conversion."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.geo import enu_to_geodetic
from gcs_planner.planning.city import buildings_containing
from sitl.settings import GmtiSettings, SitlSettings, SitlModel, TargetSettings, settings_from_model
from sitl.fastgeo import EnuToGeodetic
from sitl.gmti import GmtiSensor, encode_records, open_feed
from sitl.sim import Simulation


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def _never_blocked(origins, targets):
    return np.zeros(len(origins), bool)


def test_targets_stay_on_free_ground_within_speed_and_are_seeded(scenario):
    runs = []
    for _ in range(2):
        sim = Simulation(scenario, SitlSettings(seed=3, targets=TargetSettings(evasion="none")), world=True, los=_never_blocked)
        prev = sim.world.targets.positions_m.copy()
        for _ in range(30):
            sim.advance(1.0)
            pos = sim.truth().target_xy_m
            assert (buildings_containing(scenario.buildings, pos) < 0).all()
            assert (np.linalg.norm(pos - prev, axis=1) <= 20.0 * 1.0 + 1e-6).all()
            prev = pos.copy()
        runs.append(pos)
    np.testing.assert_array_equal(runs[0], runs[1])
    moved = np.linalg.norm(runs[0] - scenario.targets.positions_m, axis=1)
    assert (moved > 1.0).mean() > 0.9


def test_hide_policy_sends_seen_targets_out_of_sight(scenario):
    """With a stand-in LOS (blocked north of y = 400 m), seen targets flee north of it."""

    def wall(origins, targets):
        return targets[:, 1] > 400.0

    settings = SitlSettings(targets=TargetSettings(evasion="hide", hide_search_m=300.0))
    sim = Simulation(scenario, settings, world=True, los=wall)
    sim.advance(0.2)
    seen0 = sim.truth().target_seen.copy()
    assert seen0.any()
    sim.advance(40.0)
    t = sim.truth()
    fled = t.target_xy_m[seen0]
    assert (fled[:, 1] > 400.0).mean() > 0.6
    none = Simulation(scenario, SitlSettings(targets=TargetSettings(evasion="none")), world=True, los=wall)
    none.advance(40.2)
    assert (none.truth().target_xy_m[seen0][:, 1] > 400.0).mean() < (fled[:, 1] > 400.0).mean()


def test_gmti_sensor_pd_noise_clutter_and_ids(scenario):
    rng = np.random.default_rng(0)
    s = GmtiSettings(pd=0.8, sigma_m=5.0, clutter_per_scan=3.0, id_renew_prob=0.0, drop_after_misses=2)
    sensor = GmtiSensor(s, scenario.area, scenario.origin)
    ids = np.arange(1, 201)
    pos = np.column_stack([np.full(200, 250.0), np.full(200, 350.0)])
    vel = np.zeros((200, 2))
    n_det, ids_seen = [], []
    for k in range(40):
        recs = sensor.scan(float(k), ids, pos, vel, rng)
        assert recs[-1] == {"v": 1, "kind": "scan", "t_s": float(k), "scan": k, "count": len(recs) - 1}
        dets = recs[:-1]
        n_det.append(len(dets))
        ids_seen.append({r["id"] for r in dets})
        for r in dets:
            assert set(r) == {"v", "kind", "t_s", "scan", "id", "lat_deg", "lon_deg", "ve_m_s", "vn_m_s", "sigma_m", "sigma_v_m_s"}
    assert np.mean(n_det) == pytest.approx(200 * 0.8 + 3.0, rel=0.05)
    lat0, lon0, _ = enu_to_geodetic(250.0, 350.0, 0.0, lat0_deg=scenario.origin.lat_deg, lon0_deg=scenario.origin.lon_deg, alt0_m=0.0)
    last = [r for r in recs[:-1]]
    err_m = np.array([(r["lat_deg"] - float(lat0)) * 111_320.0 for r in last])
    core = np.abs(err_m) < 30
    assert core.mean() > 0.9 and np.std(err_m[core]) == pytest.approx(5.0, rel=0.25)
    renewed = len(set.union(*ids_seen)) - 200
    assert renewed > 3 * 40  # clutter ids and tracks renewed after two misses in a row


def test_feed_records_over_udp_are_whole_json_lines(scenario):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    feed = open_feed(f"udp:127.0.0.1:{rx.getsockname()[1]}")
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=True, los=_never_blocked)
    sim.add_feed(feed)
    sim.advance(1.0)
    lines = []
    try:
        while True:
            data = rx.recv(65536)
            assert len(data) <= 1400 and data.endswith(b"\n")
            lines += [json.loads(x) for x in data.decode().splitlines()]
            if lines[-1]["kind"] == "scan":
                break
    finally:
        rx.close()
        sim.close()
    assert all(r["v"] == 1 for r in lines)
    assert lines[-1]["count"] == len(lines) - 1
    assert len(encode_records([{"a": "x" * 900}, {"b": "y" * 900}])) == 2


def test_truth_maps_track_ids_to_targets(scenario):
    sim = Simulation(scenario, SitlSettings(gmti=GmtiSettings(model="legacy", pd=1.0, clutter_per_scan=0.0)), world=True,
                     los=_never_blocked)  # the legacy sensor hands out track ids
    sim.add_feed(type("Null", (), {"publish": lambda self, r: None, "close": lambda self: None})())
    sim.advance(1.0)
    t = sim.truth()
    assert (t.target_track_ids > 0).all() and len(set(t.target_track_ids)) == len(t.target_ids)


def test_fast_geodetic_matches_pymap3d(scenario):
    o = scenario.origin
    conv = EnuToGeodetic(o.lat_deg, o.lon_deg, o.alt_m)
    rng = np.random.default_rng(1)
    for e, n, u in rng.uniform([-5000, -5000, 0], [5000, 5000, 500], (50, 3)):
        lat, lon, alt = enu_to_geodetic(e, n, u, lat0_deg=o.lat_deg, lon0_deg=o.lon_deg, alt0_m=o.alt_m)
        got = conv(e, n, u)
        assert got[0] == pytest.approx(float(lat), abs=1e-9)
        assert got[1] == pytest.approx(float(lon), abs=1e-9)
        assert got[2] == pytest.approx(float(alt), abs=1e-3)


def test_settings_schema_defaults_and_validation():
    assert settings_from_model(SitlModel()) == SitlSettings()
    s = settings_from_model(SitlModel.model_validate({"start": "ground", "wind": {"speed_m_s": 5}, "gmti": {"pd": 0.5}}))
    assert (s.start, s.wind_speed_m_s, s.gmti.pd) == ("ground", 5.0, 0.5)
    with pytest.raises(ValueError):
        SitlModel.model_validate({"start": "sideways"})
    with pytest.raises(ValueError):
        SitlModel.model_validate({"rate_hz": 20})
    with pytest.raises(ValueError):
        SitlModel.model_validate({"targets": {"evasion": "teleport"}})
