"""The feed's radar additions: encode -> parse -> dwell_from_records round trips, validation, config keys, gcs-sitl over UDP."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_config
from gcs_planner.errors import ConfigError
from gcs_planner.model import Area, Origin
from gcs_planner.tracks.gmti import Detection, ScanEnd, TrackFormatError, dwell_from_records, parse_line, split_lines
from sitl.gmti import GmtiSensor, dwell_records, encode_records
from sitl.radar import GmtiRadar, orbit_position
from sitl.settings import GmtiSettings

ROOT = Path(__file__).resolve().parents[1]
AREA = Area(x_min_m=0.0, x_max_m=500.0, y_min_m=0.0, y_max_m=700.0)
ORIGIN = Origin(lat_deg=55.8721, lon_deg=-4.2882, alt_m=35.0)


def _wire(records: list[dict]) -> tuple[list[Detection], ScanEnd]:
    parsed = [parse_line(ln) for chunk in encode_records(records) for ln in split_lines(chunk)]
    *dets, end = parsed
    assert isinstance(end, ScanEnd) and all(isinstance(d, Detection) for d in dets)
    return dets, end  # type: ignore[return-value]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), t_s=st.floats(0.0, 5000.0), n=st.integers(0, 60))
def test_radar_dwell_round_trip_within_the_wire_precision(seed: int, t_s: float, n: int) -> None:
    radar = GmtiRadar(settings=GmtiSettings(model="radar", false_alarms_per_km2=5.0), area=AREA,
                      los=lambda o, t: np.zeros(len(o), bool))
    rng = np.random.default_rng(seed)
    d = radar.dwell(t_s, rng.uniform([0, 0], [500, 700], (n, 2)), rng.normal(0.0, 8.0, (n, 2)), rng)
    records = dwell_records(d, 7, ORIGIN)
    assert all("id" not in r and "ve_m_s" not in r and "vn_m_s" not in r for r in records)
    dets, end = _wire(records)
    assert end.count == len(d) and end.scan == 7
    back = dwell_from_records(dets, end, ORIGIN)
    assert len(back) == len(d)
    assert abs(back.t_s - d.t_s) <= 5e-4
    assert np.abs(back.positions_m - d.positions_m).max(initial=0.0) < 0.02  # 7 decimals of a degree: about 1 cm
    assert np.abs(back.position_cov_m2 - d.position_cov_m2).max(initial=0.0) <= 1e-3
    assert np.abs(back.range_rate_m_s - d.range_rate_m_s).max(initial=0.0) <= 5e-4
    assert np.array_equal(back.range_rate_sigma_m_s, d.range_rate_sigma_m_s)
    assert np.abs(back.sensor_m - d.sensor_m).max() < 0.02
    assert (back.track_ids == 0).all() and np.isnan(back.velocities_m_s).all()


def test_legacy_scan_keeps_ids_and_velocities_in_the_dwell() -> None:
    sensor = GmtiSensor(GmtiSettings(clutter_per_scan=0.0, pd=1.0, sigma_m=4.0), AREA, ORIGIN)
    ids = np.arange(1, 6)
    xy = np.column_stack([np.linspace(10, 490, 5), np.linspace(10, 690, 5)])
    vel = np.column_stack([np.arange(5.0), -np.arange(5.0)])
    records = sensor.scan(3.0, ids, xy, vel, np.random.default_rng(0))
    dets, end = _wire(records)
    d = dwell_from_records(dets, end, ORIGIN)
    assert len(d) == 5 and (d.track_ids > 0).all() and len(set(d.track_ids.tolist())) == 5
    by_id = {r["id"]: r for r in records if r["kind"] == "detection"}
    for j, tid in enumerate(d.track_ids):
        assert d.velocities_m_s[j].tolist() == [by_id[tid]["ve_m_s"], by_id[tid]["vn_m_s"]]
    assert np.allclose(d.position_cov_m2, 16.0 * np.eye(2))
    assert np.isnan(d.sensor_m).all() and np.isnan(d.range_rate_m_s).all()


RADAR_REC = {"v": 1, "kind": "detection", "t_s": 15.0, "scan": 3, "lat_deg": 55.8731234, "lon_deg": -4.2871234,
             "sigma_m": 21.6, "cov_m2": [466.2, -31.0, 102.4], "vr_m_s": -4.213, "sigma_vr_m_s": 0.5}


def test_radar_records_parse_with_null_or_absent_id_and_velocity() -> None:
    d = parse_line(json.dumps(RADAR_REC))
    assert isinstance(d, Detection)
    assert d.track_id is None and not d.velocity_reported and (d.ve_m_s, d.vn_m_s) == (0.0, 0.0)
    assert d.cov_m2 == (466.2, -31.0, 102.4) and d.vr_m_s == -4.213 and d.sigma_vr_m_s == 0.5
    nulls = parse_line(json.dumps({**RADAR_REC, "id": None, "ve_m_s": None, "vn_m_s": None}))
    assert isinstance(nulls, Detection) and nulls.track_id is None and not nulls.velocity_reported
    scan = parse_line(b'{"v":1,"kind":"scan","t_s":15.0,"scan":3,"count":0,"sensor_lat_deg":55.7,"sensor_lon_deg":-4.0,"sensor_alt_m":8030.5}')
    assert isinstance(scan, ScanEnd) and (scan.sensor_lat_deg, scan.sensor_lon_deg, scan.sensor_alt_m) == (55.7, -4.0, 8030.5)
    old = parse_line(b'{"v":1,"kind":"scan","t_s":15.0,"scan":3,"count":0}')
    assert isinstance(old, ScanEnd) and old.sensor_alt_m is None


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"cov_m2": [1.0, 2.0]}, "cov_m2: must be a list [ee, en, nn] of 3 numbers"),
        ({"cov_m2": [1.0, 5.0, 1.0]}, "cov_m2: [1.0, 5.0, 1.0] is not a covariance"),
        ({"cov_m2": [-1.0, 0.0, 1.0]}, "is not a covariance"),
        ({"cov_m2": [1.0, "x", 1.0]}, 'cov_m2: must be a number, got "x"'),
        ({"ve_m_s": 1.0}, "ve_m_s, vn_m_s: give both or neither"),
        ({"vr_m_s": "fast"}, 'vr_m_s: must be a number, got "fast"'),
        ({"vr_m_s": 900.0}, "vr_m_s: 900.0 is outside [-500, 500]"),
        ({"sigma_vr_m_s": -0.1}, "sigma_vr_m_s: -0.1 is outside"),
    ],
)
def test_bad_radar_fields_are_named(patch: dict, message: str) -> None:
    with pytest.raises(TrackFormatError) as info:
        parse_line(json.dumps({**RADAR_REC, **patch}))
    assert message in str(info.value)


def test_partial_sensor_position_is_refused() -> None:
    with pytest.raises(TrackFormatError, match="sensor_lat_deg, sensor_lon_deg, sensor_alt_m: give all three or none"):
        parse_line(b'{"v":1,"kind":"scan","t_s":1.0,"scan":0,"count":0,"sensor_lat_deg":55.7}')


# ------------------------------------------------------------------ config


def _config(tmp_path: Path, gmti: dict) -> Path:
    doc = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    doc["sitl"] = {"gmti": gmti}
    path = tmp_path / "radar.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_radar_keys_reach_the_settings(tmp_path: Path) -> None:
    cfg = load_config(_config(tmp_path, {"model": "radar", "revisit_s": 2, "orbit": "circle", "mdv_m_s": 2.5}))
    g = cfg.runtime.sitl.gmti
    assert (g.model, g.revisit_s, g.orbit, g.mdv_m_s, g.scan_period_s) == ("radar", 2.0, "circle", 2.5, 2.0)
    assert load_config(_config(tmp_path, {})).runtime.sitl.gmti.model == "radar"  # the default sensor (issue 16)
    assert load_config(_config(tmp_path, {"model": "legacy"})).runtime.sitl.gmti.model == "legacy"


@pytest.mark.parametrize(
    ("gmti", "path", "message"),
    [
        ({"model": "jstars"}, "sitl.gmti.model", "legacy"),
        ({"mdv": 2}, "sitl.gmti.mdv", "unknown key (did you mean mdv_m_s?)"),
        ({"orbit": "figure-eight"}, "sitl.gmti.orbit", "racetrack"),
        ({"revisit_s": 0}, "sitl.gmti.revisit_s", ""),
        ({"platform_alt_m": -5}, "sitl.gmti.platform_alt_m", ""),
        ({"mdv_m_s": 25}, "sitl.gmti", "false_alarm_speed_max_m_s (20) must be at least mdv_m_s (25)"),
    ],
)
def test_bad_radar_keys_are_refused_with_a_message(tmp_path: Path, gmti: dict, path: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(_config(tmp_path, gmti))
    [problem] = info.value.problems
    assert problem.path == path and message in problem.message, (problem.path, problem.message)


# ------------------------------------------------------------------ end to end


@pytest.mark.slow
@pytest.mark.integration
def test_gcs_sitl_publishes_radar_dwells_over_udp(tmp_path: Path) -> None:
    feed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    feed.bind(("127.0.0.1", 0))
    feed.settimeout(0.5)
    mav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav.bind(("127.0.0.1", 0))
    config = _config(tmp_path, {"model": "radar", "revisit_s": 5, "false_alarms_per_km2": 4})
    cmd = [sys.executable, "-m", "sitl.cli", str(config), "--out", f"udp:127.0.0.1:{mav.getsockname()[1]}",
           "--tracks-out", f"udp:127.0.0.1:{feed.getsockname()[1]}", "--speedup", "20"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    scans: list[tuple[list[Detection], ScanEnd]] = []
    pending: list[Detection] = []
    try:
        deadline = time.monotonic() + 30.0
        while len(scans) < 3 and time.monotonic() < deadline:
            try:
                data = feed.recv(65536)
            except TimeoutError:
                continue
            for ln in split_lines(data):
                rec = parse_line(ln)
                if isinstance(rec, ScanEnd):
                    scans.append((pending, rec))
                    pending = []
                else:
                    pending.append(rec)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15.0)
        feed.close()
        mav.close()
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert len(scans) >= 3, "fewer than three dwells in 30 s at 20x"
    scans = scans[1:]  # the first may have lost datagrams sent before the socket drained
    origin = load_config(config).scenario.origin
    times = [end.t_s for _, end in scans]
    assert np.allclose(np.diff(times), 5.0, atol=0.05)  # one dwell per revisit period of simulated time
    for dets, end in scans:
        assert end.count == len(dets)
        d = dwell_from_records(dets, end, origin)
        assert (d.track_ids == 0).all() and np.isnan(d.velocities_m_s).all()
        assert np.isfinite(d.range_rate_m_s).all() and np.isfinite(d.position_cov_m2).all()
        area = load_config(config).scenario.area
        grown = Area(x_min_m=area.x_min_m - 150, x_max_m=area.x_max_m + 150, y_min_m=area.y_min_m - 150, y_max_m=area.y_max_m + 150)
        assert grown.contains(d.positions_m).all()  # targets and false alarms in the scanned area, give or take the noise
        expected, _ = orbit_position(replace(GmtiSettings(), model="radar"), load_config(config).scenario.area, end.t_s)
        assert np.linalg.norm(d.sensor_m - expected) < 300.0  # the platform where its orbit puts it (200 m/s, +-dt)
    assert sum(len(dets) for dets, _ in scans) > 0
