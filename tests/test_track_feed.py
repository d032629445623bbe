"""Track feed sources over real loopback sockets and files, and ingestion limits."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.errors import LinkError
from gcs_planner.model import Origin
from gcs_planner.tracks.feed import TrackIngest, open_track_source
from gcs_planner.tracks.tracker import MultiTargetTracker

ORIGIN = Origin(lat_deg=55.8721, lon_deg=-4.2882, alt_m=0.0)


def _det(i: int, t: float = 1.0) -> bytes:
    return json.dumps({"v": 1, "kind": "detection", "t_s": t, "scan": int(t), "id": i, "lat_deg": 55.8721 + 1e-4 * i,
                       "lon_deg": -4.2882, "ve_m_s": 1.0, "vn_m_s": 0.0, "sigma_m": 5.0, "sigma_v_m_s": 0.5}).encode()


def _poll_until(src, n: int, timeout_s: float = 3.0) -> list[tuple[bytes, str]]:
    out: list[tuple[bytes, str]] = []
    end = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < end:
        out += src.poll(time.monotonic())
        time.sleep(0.01)
    return out


def test_udp_datagrams_with_good_and_bad_lines() -> None:
    src = open_track_source("udpin:127.0.0.1:0")
    port = src.address[1]
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(_det(1) + b"\n" + b"garbage\n" + _det(2) + b"\n", ("127.0.0.1", port))
            s.sendto(b'{"v": 1, "kind": "scan", "t_s": 1.0, "scan": 1, "count": 2}\n', ("127.0.0.1", port))
        lines = _poll_until(src, 4)
        ingest = TrackIngest(ORIGIN, MultiTargetTracker())
        assert ingest.feed(lines, 1.0) == 2
        assert ingest.stats.malformed == 1 and ingest.stats.scans == 1
        tr = ingest.tracker.tracks(1.0)  # the scan record closed the dwell; feed ids skip association
        assert tr.ids.tolist() == [1, 2]
        assert tr.positions_m[1, 1] == pytest.approx(22.3, abs=0.2)  # 2e-4 deg north
        assert lines[0][1].startswith("127.0.0.1:")
    finally:
        src.close()


def test_oversize_datagrams_are_dropped() -> None:
    src = open_track_source("udpin:127.0.0.1:0", max_datagram_bytes=512)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"x" * 2000, ("127.0.0.1", src.address[1]))
            s.sendto(_det(5) + b"\n", ("127.0.0.1", src.address[1]))
        lines = _poll_until(src, 1)
        assert [json.loads(ln)["id"] for ln, _ in lines] == [5]
        assert src.oversize == 1
    finally:
        src.close()


def test_tcp_client_reads_lines_across_chunks() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    src = open_track_source(f"tcp:127.0.0.1:{server.getsockname()[1]}")
    conn, _ = server.accept()
    try:
        payload = _det(7) + b"\n" + _det(8) + b"\n"
        conn.sendall(payload[:50])
        time.sleep(0.05)
        conn.sendall(payload[50:])
        lines = _poll_until(src, 2)
        assert [json.loads(ln)["id"] for ln, _ in lines] == [7, 8]
    finally:
        conn.close()
        server.close()
        src.close()


def test_tcp_server_accepts_a_new_client_after_one_leaves() -> None:
    src = open_track_source("tcpin:127.0.0.1:0")
    port = src.listen.getsockname()[1]
    try:
        for i in (1, 2):
            with socket.create_connection(("127.0.0.1", port)) as c:
                c.sendall(_det(i) + b"\n")
                lines = _poll_until(src, 1)
                assert [json.loads(ln)["id"] for ln, _ in lines] == [i]
            _poll_until(src, 1, timeout_s=0.2)  # notices the disconnect
    finally:
        src.close()


def test_file_replay_is_paced_by_the_records_time(tmp_path: Path) -> None:
    path = tmp_path / "recorded.jsonl"
    path.write_bytes(b"\n".join([_det(1, 10.0), _det(2, 11.0), _det(3, 12.0), b"not json"]) + b"\n")
    src = open_track_source(f"file:{path}")
    assert [json.loads(ln)["id"] for ln, _ in src.poll(100.0)] == [1]
    assert src.poll(100.5) == []
    assert [json.loads(ln)["id"] for ln, _ in src.poll(101.0)] == [2]
    rest = src.poll(105.0)
    assert len(rest) == 2 and src.finished


def test_allow_list_and_rate_limit() -> None:
    ingest = TrackIngest(ORIGIN, MultiTargetTracker(), allow=["10.0.0.0/8"], rate_limit_lines_s=5)
    ingest.feed([(_det(1), "127.0.0.1:5000"), (_det(2), "10.1.2.3:5000")], 0.0)
    assert ingest.flush(2.0) == 1 and ingest.stats.unended_scans == 1  # no scan record: taken after scan_wait_s
    assert ingest.stats.dropped_sender == 1 and ingest.tracker.tracks(2.0).ids.tolist() == [2]
    ingest.feed([(_det(i), "10.1.2.3:5000") for i in range(10, 30)], 0.0)
    assert ingest.stats.dropped_rate > 0


@pytest.mark.parametrize("spec", ["carrier-pigeon:1", "udpin:127.0.0.1:notaport", "file:/nonexistent/feed.jsonl"])
def test_bad_sources_raise_link_errors(spec: str) -> None:
    with pytest.raises(LinkError, match="--tracks"):
        open_track_source(spec)


def test_port_in_use() -> None:
    first = open_track_source("udpin:127.0.0.1:0")
    try:
        with pytest.raises(LinkError, match="cannot listen"):
            open_track_source(f"udpin:127.0.0.1:{first.address[1]}")
    finally:
        first.close()


def _radar(x_m: float, t: float, scan: int) -> bytes:
    """An id-less radar record (no velocity) at x_m east of the origin, about."""
    return json.dumps({"v": 1, "kind": "detection", "t_s": t, "scan": scan, "lat_deg": ORIGIN.lat_deg,
                       "lon_deg": ORIGIN.lon_deg + x_m / 62_500.0, "sigma_m": 5.0}).encode()


def _scan(t: float, scan: int, count: int) -> bytes:
    return json.dumps({"v": 1, "kind": "scan", "t_s": t, "scan": scan, "count": count}).encode()


def test_json_scans_become_dwells_and_the_tracker_confirms_id_less_targets() -> None:
    from dataclasses import replace

    from gcs_planner.tracks.dwell import Dwell

    got: list[tuple[Dwell, float]] = []
    tracker = MultiTargetTracker()

    def take(d: Dwell, stamp: float) -> None:  # what the default consumer does, recorded
        got.append((d, stamp))
        tracker.update(replace(d, t_s=stamp))

    ingest = TrackIngest(ORIGIN, tracker, dwell_consumer=take)
    for k in range(4):  # two targets, one standing 300 m east of the other, every 5 s
        t = 5.0 * k
        lines = [(_radar(0.0, t, k), "udp:1"), (_radar(300.0, t, k), "udp:1"), (_scan(t, k, 2), "udp:1")]
        assert ingest.feed(lines, 100.0 + t) == 2
    assert [len(d) for d, _ in got] == [2, 2, 2, 2] and [s for _, s in got] == [100.0, 105.0, 110.0, 115.0]
    assert np.all(got[0][0].track_ids == 0)  # no ids: the tracker associates them
    tr = tracker.tracks(115.0)
    assert len(tr.ids) == 2 and np.all(tr.ids >= tracker.settings.id_base)
    assert sorted(tr.positions_m[:, 0].round(-1).tolist()) == pytest.approx([0.0, 300.0], abs=15.0)
    # an empty scan is a dwell (both missed); a scan without its scan record is taken when the next one begins
    ingest.feed([(_scan(20.0, 4, 0), "udp:1"), (_radar(0.0, 25.0, 5), "udp:1"), (_radar(0.0, 30.0, 6), "udp:1")], 130.0)
    assert [len(d) for d, _ in got[4:]] == [0, 1] and ingest.stats.unended_scans == 1
    assert ingest.flush(131.0) == 0 and ingest.flush(132.0) == 1 and len(got) == 7  # scan 6, 2 s after its record
    # a scan record that counts more detections than arrived (a lost datagram) is counted
    ingest.feed([(_radar(0.0, 35.0, 7), "udp:1"), (_scan(35.0, 7, 3), "udp:1")], 135.0)
    assert ingest.stats.incomplete_scans == 1 and ingest.stats.dwells == 8
