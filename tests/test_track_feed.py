"""Track feed sources over real loopback sockets and files, and ingestion limits."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from gcs_planner.errors import LinkError
from gcs_planner.model import Origin
from gcs_planner.tracks.feed import TrackIngest, open_track_source
from gcs_planner.tracks.table import TrackTable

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
        ingest = TrackIngest(ORIGIN, TrackTable())
        assert ingest.feed(lines, 1.0) == 2
        assert ingest.stats.malformed == 1 and ingest.stats.scans == 1
        tr = ingest.table.tracks()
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
    ingest = TrackIngest(ORIGIN, TrackTable(), allow=["10.0.0.0/8"], rate_limit_lines_s=5)
    ingest.feed([(_det(1), "127.0.0.1:5000"), (_det(2), "10.1.2.3:5000")], 0.0)
    assert ingest.stats.dropped_sender == 1 and ingest.table.tracks().ids.tolist() == [2]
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
