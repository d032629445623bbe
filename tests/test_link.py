"""The Link boundary: the in-memory pair (real codec, scripted faults) and the pymavlink link."""

from __future__ import annotations

import time

import pytest

from gcs_planner.errors import LinkError
from gcs_planner.mavlink.link import Link, MemoryLink, PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m


def _hb() -> m.MAVLink_message:
    return m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _ping(seq: int) -> m.MAVLink_message:
    return m.MAVLink_mission_request_int_message(1, 1, seq, 0)


def _drain(link: MemoryLink) -> list[int]:
    out = []
    while (msg := link.recv()) is not None:
        out.append(msg.seq)
    return out


def test_memory_pair_encodes_with_identity_and_satisfies_protocol():
    gcs, veh = MemoryLink.pair(a_system=255, a_component=190, b_system=7, b_component=1)
    assert isinstance(gcs, Link) and isinstance(veh, Link)
    gcs.send(_hb())
    msg = veh.recv()
    assert (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent()) == ("HEARTBEAT", 255, 190)
    veh.send(m.MAVLink_mission_item_int_message(255, 190, 0, 6, 16, 0, 1, 0.1, 0, 0, 0, 558_737_167, -42_882_000, 100.123456789, 0))
    item = gcs.recv()
    assert item.get_srcSystem() == 7 and item.x == 558_737_167
    assert item.z == pytest.approx(100.123456789, rel=1e-7) and item.z != 100.123456789  # float32 on the wire
    assert veh.recv() is None


def test_scripted_drop_duplicate_and_reorder():
    a, b = MemoryLink.pair()
    a.inject("drop", msg_type="MISSION_REQUEST_INT")
    a.send(_ping(0))
    a.send(_ping(1))
    assert _drain(b) == [1]
    a.inject("duplicate")
    a.send(_ping(2))
    assert _drain(b) == [2, 2]
    a.inject("delay", after=2)
    for seq in (3, 4, 5, 6):
        a.send(_ping(seq))
    assert _drain(b) == [4, 5, 3, 6]
    a.inject("delay", after=5)
    a.send(_ping(7))
    assert _drain(b) == []
    a.release_held()
    assert _drain(b) == [7]


def test_malformed_bytes_are_counted_and_skipped():
    a, b = MemoryLink.pair()
    good = _ping(9).pack(a.mav)
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF  # CRC error
    a.write(b"\x00\x01garbage")
    a.write(bytes(corrupt))
    a.write(bytes([253, 3, 0, 0, 0, 1, 1, 0x55, 0x55, 0x55, 1, 2, 3, 0, 0]))  # unknown message id 0x555555
    a.send(_ping(10))
    got = []
    while (msg := b.recv()) is not None:
        got.append(msg.get_type())
    assert got[-1] == "MISSION_REQUEST_INT"
    assert "MISSION_REQUEST_INT" not in got[:-1]
    assert b.stats.bad_frames >= 2


def test_recv_waits_at_most_its_timeout():
    import time

    a, b = MemoryLink.pair()
    t0 = time.monotonic()
    assert b.recv(0.05) is None
    assert 0.04 <= time.monotonic() - t0 < 1.0


@pytest.mark.parametrize("conn", ["bogus:1.2.3.4:5", "udpin:127.0.0.1", "udpout:127.0.0.1:notaport"])
def test_bad_connection_strings_raise_link_error(conn):
    with pytest.raises(LinkError):
        PymavlinkLink(conn)


@pytest.mark.integration
def test_pymavlink_link_over_udp_and_tcp():
    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.address[1]
    client = PymavlinkLink(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        client.send(_hb())
        msg = server.recv(2.0)
        assert msg is not None and msg.get_srcSystem() == 255
        server.send(_ping(3))  # replies go to the last sender
        back = client.recv(2.0)
        assert back is not None and back.seq == 3 and back.get_srcSystem() == 1
        client.write(b"not mavlink")
        bad = bytearray(_ping(5).pack(client.mav))
        bad[-2] ^= 0xFF  # CRC error
        client.write(bytes(bad))
        client.send(_ping(4))
        got = server.recv(2.0)
        assert got is not None and got.seq == 4
        assert server.stats.bad_frames == 2
        assert server.recv(0.0) is None
    finally:
        client.close()
        server.close()
    tcp_server = PymavlinkLink("tcpin:127.0.0.1:0", source_system=1, source_component=1)
    tport = tcp_server.address[1]
    for attempt in range(2):  # a client that leaves is replaced by the next one
        tcp_client = PymavlinkLink(f"tcp:127.0.0.1:{tport}")
        tcp_client.send(_ping(attempt))
        got = tcp_server.recv(2.0)
        assert got is not None and got.seq == attempt
        tcp_server.send(_ping(20 + attempt))
        assert tcp_client.recv(2.0).seq == 20 + attempt
        tcp_client.close()
        assert tcp_server.recv(0.2) is None
    tcp_server.close()


def test_udp_partial_frame_from_one_sender_cannot_swallow_the_next_datagram() -> None:
    import socket as _socket

    from gcs_planner.mavlink.link import PymavlinkLink
    from gcs_planner.mavlink.link import mavlink2 as _m

    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    port = server.address[1]
    good = _m.MAVLink(None, srcSystem=7, srcComponent=1)
    frame = _m.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(good)
    try:
        with _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM) as rogue, _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM) as gcs:
            rogue.sendto(b"\xfd\x20\x00\x00\x01", ("127.0.0.1", port))  # a frame header promising 32 bytes, then nothing
            gcs.sendto(frame, ("127.0.0.1", port))
            gcs.sendto(frame + frame, ("127.0.0.1", port))  # two whole frames in one datagram
            got = []
            end = time.monotonic() + 3.0
            while len(got) < 3 and time.monotonic() < end:
                msg = server.recv(0.1)
                if msg is not None:
                    got.append(msg)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 3
        assert all(m.get_srcSystem() == 7 for m in got)
        assert server.stats.bad_frames >= 1
    finally:
        server.close()
