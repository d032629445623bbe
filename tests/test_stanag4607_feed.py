"""STANAG 4607 through --tracks: real UDP and TCP sockets, a recorded file, the SITL end to end."""

from __future__ import annotations

import datetime as dt
import logging
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.errors import LinkError
from gcs_planner.model import Origin
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.feed import TrackIngest, open_track_source
from gcs_planner.tracks.stanag4607 import MissionSegment, PacketHeader, encode_dwell_packets
from gcs_planner.tracks.tracker import MultiTargetTracker

ORIGIN = Origin(lat_deg=55.87, lon_deg=-4.28, alt_m=10.0)


def _packet(t_s: float, k: int = 3, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    d = Dwell(t_s=t_s, positions_m=rng.uniform(-500, 500, (k, 2)), position_cov_m2=np.tile(np.eye(2) * 25.0, (k, 1, 1)),
              sensor_m=[-20_000.0, 0.0, 8_000.0], range_rate_m_s=rng.normal(0, 5, k))
    return encode_dwell_packets(d, ORIGIN, header=PacketHeader(), mission=MissionSegment(reference_date=dt.date(2026, 1, 1)))[0]


def _moving_packet(t_s: float, k: int, seed: int = 0) -> bytes:
    """k targets at a few m/s, seen by a radar 20 km west: their positions at t_s and consistent range rates."""
    rng = np.random.default_rng(seed)
    base, vel = rng.uniform(-500, 500, (k, 2)), rng.uniform(-3, 3, (k, 2))
    pos = base + vel * t_s
    sensor = np.array([-20_000.0, 0.0, 8_000.0])
    los = np.column_stack([pos - sensor[:2], np.full(k, -sensor[2])])
    rr = np.sum(los[:, :2] * vel, axis=1) / np.linalg.norm(los, axis=1)
    d = Dwell(t_s=t_s, positions_m=pos, position_cov_m2=np.tile(np.eye(2) * 25.0, (k, 1, 1)), sensor_m=sensor,
              range_rate_m_s=rr, range_rate_sigma_m_s=np.full(k, 0.5))
    return encode_dwell_packets(d, ORIGIN, header=PacketHeader(), mission=MissionSegment(reference_date=dt.date(2026, 1, 1)))[0]


def _ingest(src, consumer=None) -> TrackIngest:
    return TrackIngest(ORIGIN, MultiTargetTracker(), format=src.format, stream=src.stream, dwell_consumer=consumer)


def _drain(src, ingest, want_dwells: int, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while ingest.stats.dwells < want_dwells and time.monotonic() < deadline:
        items = src.poll(time.monotonic())
        if items:
            ingest.feed(items, time.monotonic())
        else:
            time.sleep(0.01)


def test_udp_datagrams_of_several_packets_and_a_bad_one() -> None:
    src = open_track_source("stanag4607+udpin:127.0.0.1:0")
    got: list[Dwell] = []
    ingest = _ingest(src, lambda d, stamp: got.append(d))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert src.format == "stanag4607" and not src.stream
        tx.sendto(_packet(1.0) + _packet(2.0, seed=1), src.address)  # two packets in one datagram
        tx.sendto(_packet(3.0)[:-7], src.address)  # truncated
        tx.sendto(b"\x00" * 40 + _packet(4.0, k=5), src.address)  # junk, then a packet
        _drain(src, ingest, 3)
    finally:
        tx.close()
        src.close()
    assert [d.t_s for d in got] == [1.0, 2.0, 4.0]
    assert [len(d) for d in got] == [3, 3, 5]
    assert ingest.stats.malformed == 2 and ingest.decoder.stats.problems["truncated packet"] == 1


def test_udp_dwells_go_to_the_tracker_which_confirms_the_targets_they_show() -> None:
    src = open_track_source("stanag4607+udpin:127.0.0.1:0")
    ingest = _ingest(src)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(_moving_packet(1.0, k=4), src.address)
        _drain(src, ingest, 1)
        assert ingest.tracker.count(time.monotonic()) == 0  # one dwell: tentative tracks only
        for t in (2.0, 3.0, 4.0):
            tx.sendto(_moving_packet(t, k=4), src.address)
        _drain(src, ingest, 4)
    finally:
        tx.close()
        src.close()
    tracks = ingest.tracker.tracks(time.monotonic())
    assert ingest.tracker.dwells == 4 and len(tracks.ids) == 4
    assert np.all(tracks.ids >= ingest.tracker.settings.id_base)


def test_tcp_server_stream_across_chunks_and_reconnect() -> None:
    src = open_track_source("stanag4607+tcpin:127.0.0.1:0")
    assert src.stream
    port = src.listen.getsockname()[1]
    got: list[Dwell] = []
    ingest = _ingest(src, lambda d, stamp: got.append(d))
    stream = _packet(1.0) + b"noise" + _packet(2.0, seed=2) + _packet(3.0, seed=3)[:60]  # ends mid-packet
    try:
        c = socket.create_connection(("127.0.0.1", port))
        for i in range(0, len(stream), 17):
            c.sendall(stream[i:i + 17])
            items = src.poll(0.0)  # chunks land in any grouping
            if items:
                ingest.feed(items, 0.0)
            time.sleep(0.002)
        _drain(src, ingest, 2)
        c.close()
        deadline = time.monotonic() + 3.0
        while ingest.decoder.stats.bytes_pending and time.monotonic() < deadline:  # the disconnect ends the stream
            ingest.feed(src.poll(0.0), 0.0)
            time.sleep(0.01)
        c2 = socket.create_connection(("127.0.0.1", port))
        c2.sendall(_packet(5.0, seed=5))
        _drain(src, ingest, 3)
        c2.close()
    finally:
        src.close()
    assert [d.t_s for d in got] == [1.0, 2.0, 5.0]
    p = ingest.decoder.stats.problems
    assert p["not a packet header"] >= 1 and p["truncated packet"] == 1
    s = ingest.decoder.stats
    assert s.bytes_in == s.bytes_packets + s.bytes_skipped + s.bytes_pending


def test_tcp_client_reads_a_server() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    src = open_track_source(f"stanag4607+tcp:127.0.0.1:{server.getsockname()[1]}")
    conn, _ = server.accept()
    got: list[Dwell] = []
    ingest = _ingest(src, lambda d, stamp: got.append(d))
    try:
        conn.sendall(_packet(7.0) + _packet(8.0))
        _drain(src, ingest, 2)
    finally:
        conn.close()
        server.close()
        src.close()
    assert [d.t_s for d in got] == [7.0, 8.0]


def test_file_replay_is_paced_by_the_dwell_times(tmp_path: Path) -> None:
    path = tmp_path / "rec.4607"
    path.write_bytes(_packet(100.0) + b"junk" * 10 + _packet(101.0) + _packet(103.0) + _packet(99.0)[:50])
    src = open_track_source(f"stanag4607+file:{path}")
    got: list[float] = []
    ingest = _ingest(src, lambda d, stamp: got.append(d.t_s))
    ingest.feed(src.poll(50.0), 50.0)
    assert got == [100.0]
    ingest.feed(src.poll(50.5), 50.5)
    assert got == [100.0]
    ingest.feed(src.poll(51.0), 51.0)
    assert got == [100.0, 101.0]
    ingest.feed(src.poll(53.0), 53.0)
    assert got == [100.0, 101.0, 103.0] and src.finished
    assert ingest.decoder.stats.problems == {"not a packet header": 1, "truncated packet": 1}


def test_bad_packets_are_logged_at_most_once_per_10_s(caplog: pytest.LogCaptureFixture) -> None:
    ingest = TrackIngest(ORIGIN, MultiTargetTracker(), format="stanag4607")
    with caplog.at_level(logging.WARNING, logger="gcs_planner.tracks.feed"):
        for now in (0.0, 1.0, 2.0, 9.9, 10.5):
            ingest.feed([(b"\xff" * 50, "file"), (_packet(now), "file")], now)
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 2
    assert warnings[0].startswith("track feed: 1 bad STANAG 4607") and warnings[1].startswith("track feed: 4 bad STANAG 4607")
    assert ingest.stats.dwells == 5 and ingest.stats.malformed == 5


@pytest.mark.parametrize("spec", ["stanag4607+carrier:1", "stanag4607+file:/nonexistent/x.4607", "stanag4607+udpin:1.2.3:x"])
def test_bad_stanag_sources_raise_link_errors(spec: str) -> None:
    with pytest.raises(LinkError, match="--tracks"):
        open_track_source(spec)


def _sitl_dwells(config: str, origin: Origin, n: int, speedup: float) -> tuple[list[Dwell], TrackIngest]:
    """At least ``n`` dwells that ``gcs-sitl --tracks-format stanag4607`` sends over UDP, as the planner reads them."""
    src = open_track_source("stanag4607+udpin:127.0.0.1:0")
    got: list[Dwell] = []
    ingest = TrackIngest(origin, MultiTargetTracker(), format=src.format, dwell_consumer=lambda d, stamp: got.append(d))
    cmd = [sys.executable, "-m", "sitl.cli", config, "--tracks-format", "stanag4607",
           "--tracks-out", f"udp:127.0.0.1:{src.address[1]}", "--speedup", str(speedup)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while len(got) < n and time.monotonic() < deadline and proc.poll() is None:
            items = src.poll(time.monotonic())
            if items:
                ingest.feed(items, time.monotonic())
            else:
                time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15.0)
        src.close()
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert len(got) >= n and ingest.decoder.stats.bad == 0
    return got, ingest


@pytest.mark.slow
@pytest.mark.integration
def test_sitl_emits_stanag4607_that_the_planner_reads(tmp_path: Path) -> None:
    """The legacy sensor's scans as STANAG 4607 dwells (the radar's: the test below)."""
    from gcs_planner.config.loader import load_config

    doc = yaml.safe_load(Path("configs/paper.yaml").read_text())
    doc["sitl"] = {"gmti": {"model": "legacy"}}
    config = tmp_path / "legacy.yaml"
    config.write_text(yaml.safe_dump(doc, sort_keys=False))
    scenario = load_config(config, require_vehicles=True).scenario
    got, _ = _sitl_dwells(str(config), scenario.origin, 5, 10.0)
    a = scenario.area
    for d in got:
        assert np.all(d.track_ids == 0)
        # the nominal stand-off sensor: 20 km west of the area's centre, 8,000 m up
        np.testing.assert_allclose(d.sensor_m, [0.5 * (a.x_min_m + a.x_max_m) - 20_000.0, 0.5 * (a.y_min_m + a.y_max_m), 8000.0],
                                   atol=50.0)  # the earth's curvature over 20 km is ~31 m
        if len(d):
            inside = ((d.positions_m[:, 0] > a.x_min_m - 100) & (d.positions_m[:, 0] < a.x_max_m + 100)
                      & (d.positions_m[:, 1] > a.y_min_m - 100) & (d.positions_m[:, 1] < a.y_max_m + 100))
            assert inside.mean() > 0.9
            assert np.all(np.isfinite(d.range_rate_m_s)) and np.all(np.abs(d.range_rate_m_s) < 60.0)
            assert np.all(np.isfinite(d.position_cov_m2))
    times = [d.t_s for d in got]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert sum(len(d) for d in got) > 0


@pytest.mark.slow
def test_daemon_tracks_option_takes_stanag4607(tmp_path: Path) -> None:
    from gcs_planner.app.mission_record import MissionRecord
    from gcs_planner.app.runtime import build_daemon
    from gcs_planner.config.loader import load_config

    config = load_config("configs/paper.yaml", require_vehicles=True)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    feed_port = probe.getsockname()[1]
    probe.close()
    daemon = build_daemon(config.scenario, config.runtime, connect=["udpout:127.0.0.1:9"],
                          tracks=f"stanag4607+udpin:127.0.0.1:{feed_port}", record=MissionRecord(tmp_path / "rec.json"))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert daemon.ingest.format == "stanag4607"
        tx.sendto(b"\x01" * 64 + _moving_packet(1.0, k=6), ("127.0.0.1", feed_port))
        deadline = time.monotonic() + 3.0
        for want, t in enumerate((2.0, 3.0, 4.0, None), start=1):
            while daemon.ingest.stats.dwells < want and time.monotonic() < deadline:
                daemon.step()
                time.sleep(0.01)
            if t is not None:
                tx.sendto(_moving_packet(t, k=6), ("127.0.0.1", feed_port))
    finally:
        tx.close()
        daemon.close(grace_s=0.0)
    assert daemon.ingest.stats.dwells == 4 and daemon.ingest.stats.malformed == 1
    assert daemon.track_count() == 6  # the tracker confirmed the six targets of the four dwells


@pytest.mark.slow
@pytest.mark.integration
def test_sitl_radar_dwells_go_out_as_stanag4607_with_the_platform_on_its_orbit(tmp_path: Path) -> None:
    """With ``sitl.gmti.model: radar`` the SITL sends the radar's own dwells: no ids, range rates, the orbit's position."""
    from gcs_planner.config.loader import load_config

    config = tmp_path / "radar.yaml"
    config.write_text(Path("configs/paper.yaml").read_text() + "\nsitl: {gmti: {model: radar}}\n")
    loaded = load_config(config, require_vehicles=True)
    scenario = loaded.scenario
    got, _ = _sitl_dwells(str(config), scenario.origin, 3, 20.0)
    times = np.array([d.t_s for d in got])
    np.testing.assert_allclose(np.diff(times), loaded.runtime.sitl.gmti.revisit_s, atol=0.05)  # one dwell per revisit
    g = loaded.runtime.sitl.gmti
    centre = np.array([0.5 * (scenario.area.x_min_m + scenario.area.x_max_m), 0.5 * (scenario.area.y_min_m + scenario.area.y_max_m)])
    for d in got:
        # (at 0 s the targets have not started moving: the radar sees only clutter, if any)
        assert (len(d) > 0 or d is got[0]) and np.all(d.track_ids == 0) and np.all(np.isnan(d.velocities_m_s))
        assert np.all(np.isfinite(d.range_rate_m_s))
        # a radial speed above the minimum detectable velocity (false alarms' too), within the noise
        assert np.all(np.abs(d.range_rate_m_s) >= g.mdv_m_s - 5 * g.sigma_range_rate_m_s)
        # the platform at its altitude (less the earth's curvature over 20 km), on its stand-off orbit
        assert d.sensor_m[2] == pytest.approx(g.platform_alt_m, abs=80.0)
        assert 10_000.0 < np.linalg.norm(d.sensor_m[:2] - centre) < g.standoff_m + g.orbit_leg_m / 2 + g.orbit_radius_m
    # it flies: a revisit apart, the platform has moved about its speed times the revisit
    moved = np.linalg.norm(np.diff([d.sensor_m[:2] for d in got], axis=0), axis=1)
    np.testing.assert_allclose(moved, g.platform_speed_m_s * g.revisit_s, rtol=0.05)
