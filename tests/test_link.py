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


# --------------------------------------------------------------------------- connection strings (issue 12)


@pytest.mark.parametrize(
    ("conn", "expected"),
    [
        ("udp:127.0.0.1:70000", "udp:127.0.0.1:70000: port 70000 is out of range 1-65535"),
        ("udpout:127.0.0.1:0", "udpout:127.0.0.1:0: port 0 is out of range 1-65535"),
        ("tcp:127.0.0.1:-1", "tcp:127.0.0.1:-1: port -1 is out of range 1-65535"),
        ("udpin:127.0.0.1:14x50", "udpin:127.0.0.1:14x50: port '14x50' is not a whole number"),
        ("udpout:127.0.0.1:", "udpout:127.0.0.1:: no port after the last ':'"),
        ("tcpin:localhost", "tcpin:localhost: expected tcpin:HOST:PORT"),
        ("/dev/ttyUSB0,fast", "/dev/ttyUSB0,fast: baud rate 'fast' is not a positive whole number"),
    ],
)
def test_bad_connection_strings_say_what_is_wrong(conn: str, expected: str) -> None:
    with pytest.raises(LinkError) as info:
        PymavlinkLink(conn)
    assert str(info.value).startswith(expected)


def test_the_track_feed_and_the_sitl_share_the_port_messages() -> None:
    from gcs_planner.errors import SitlError
    from gcs_planner.tracks.feed import open_track_source
    from sitl.endpoints import port_for
    from sitl.endpoints import _normalise as normalise

    with pytest.raises(LinkError, match=r"^--tracks udpin:127\.0\.0\.1:70000: port 70000 is out of range 1-65535$"):
        open_track_source("udpin:127.0.0.1:70000")
    with pytest.raises(LinkError, match=r"^--tracks tcp:127\.0\.0\.1:0: port 0 is out of range"):
        open_track_source("tcp:127.0.0.1:0")
    with pytest.raises(SitlError, match=r"^--out udp:127\.0\.0\.1:99999: port 99999 is out of range 1-65535$"):
        normalise("udp:127.0.0.1:99999", "out")
    with pytest.raises(SitlError, match=r"^--listen tcpin:0\.0\.0\.0:port: port 'port' is not a whole number"):
        normalise("tcpin:0.0.0.0:port", "listen")
    with pytest.raises(SitlError, match=r"vehicle 1 would need port 65540, above 65535"):
        port_for("udpout:127.0.0.1:65530", 1, "per-vehicle")
    assert port_for("udpout:127.0.0.1:14550", 2, "per-vehicle") == "udpout:127.0.0.1:14570"
    assert normalise("udp:127.0.0.1:14550", "out") == "udpout:127.0.0.1:14550"


def test_cli_names_the_option_and_exits_2_without_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_planner.app.cli import main

    for conn, why in [
        ("udp:127.0.0.1:70000", "--connect udp:127.0.0.1:70000: port 70000 is out of range 1-65535"),
        ("/dev/ttyGCSPLANNER_NONE,57600", "--connect /dev/ttyGCSPLANNER_NONE,57600: serial device /dev/ttyGCSPLANNER_NONE does not exist"),
    ]:
        assert main(["--connect", conn, "--config", "configs/paper.yaml"]) == 2
        out, err = capsys.readouterr()
        assert out == ""
        assert err.startswith(why) and err.count("\n") == 1, err
        assert "Traceback" not in err


def test_an_unopenable_serial_device_is_a_link_error(tmp_path) -> None:
    not_a_tty = tmp_path / "radio"
    not_a_tty.write_text("")
    with pytest.raises(LinkError, match=r"cannot open serial device .*radio"):
        PymavlinkLink(f"{not_a_tty},57600")


@pytest.mark.integration
def test_serial_link_over_a_pseudo_terminal_passes_frames_both_ways() -> None:
    """A pty stands in for a telemetry radio: the project's Link opens the
    slave end through pymavlink's serial link (pyserial), a vehicle codec
    speaks on the master end."""
    import os

    pytest.importorskip("serial")  # a declared dependency: its absence fails test_pyserial_is_a_dependency
    master, slave = os.openpty()
    name = os.ttyname(slave)
    link = PymavlinkLink(f"{name},57600", source_system=255, source_component=190)
    vehicle = m.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        link.send(_hb())
        buf = b""
        got = []
        end = time.monotonic() + 3.0
        while not got and time.monotonic() < end:
            import select as _select

            if _select.select([master], [], [], 0.1)[0]:
                buf += os.read(master, 1024)
                got = [msg for msg in (vehicle.parse_buffer(buf) or []) if msg.get_type() == "HEARTBEAT"]
        assert got and got[0].get_srcSystem() == 255 and got[0].get_srcComponent() == 190
        os.write(master, _ping(42).pack(vehicle))
        msg = link.recv(3.0)
        assert msg is not None and msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 42 and msg.get_srcSystem() == 1
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_pyserial_is_a_dependency() -> None:
    import tomllib
    from pathlib import Path

    deps = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["dependencies"]
    assert any(d.lower().startswith("pyserial") for d in deps)
    import serial  # noqa: F401 - installed with the project


# --------------------------------------------------------------------------- TCP outages (issue 12)


class _TcpPeer:
    """A loopback TCP server: ``mode`` ``close`` accepts and closes at once, ``serve`` keeps the client and talks MAVLink."""

    def __init__(self) -> None:
        import socket as _socket
        import threading

        self.sock = _socket.socket(_socket.AF_INET, _socket.SOCK_STREAM)
        self.sock.setsockopt(_socket.SOL_SOCKET, _socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.mode = "close"
        self.accepts: list[float] = []
        self.received = b""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import socket as _socket

        codec = m.MAVLink(None, srcSystem=1, srcComponent=1)
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except (TimeoutError, _socket.timeout):
                continue
            except OSError:
                return
            self.accepts.append(time.monotonic())
            if self.mode == "close":
                conn.close()
                continue
            conn.settimeout(0.05)
            with conn:
                while not self._stop.is_set():
                    try:
                        conn.sendall(_ping(7).pack(codec))
                        data = conn.recv(4096)
                        if not data:
                            break
                        self.received += data
                    except (TimeoutError, _socket.timeout):
                        continue
                    except OSError:
                        break

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


@pytest.mark.slow
@pytest.mark.integration
def test_a_closed_tcp_link_is_reported_once_and_reconnected_with_backoff(capfd, caplog) -> None:
    import logging

    peer = _TcpPeer()
    caplog.set_level(logging.DEBUG, logger="gcs_planner.mavlink.link")
    link = PymavlinkLink(f"tcp:127.0.0.1:{peer.port}")
    try:
        end = time.monotonic() + 4.2
        while time.monotonic() < end:  # the daemon's loop: recv(0) and a heartbeat now and then
            assert link.recv(0.0) is None
            link.send(_hb())
            time.sleep(0.005)
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1, [r.getMessage() for r in warnings]
        import re

        assert re.match(  # closed, or reset when our heartbeat hit the closed socket first
            rf"link tcp:127\.0\.0\.1:{peer.port}: TCP connection (closed by the peer|failed: Connection reset by peer); "
            r"reconnecting \(after 0\.5 s, doubling to 10 s\)$",
            warnings[0].getMessage(),
        ), warnings[0].getMessage()
        gaps = [b - a for a, b in zip(peer.accepts, peer.accepts[1:])]
        assert 3 <= len(peer.accepts) <= 5, gaps  # at 0, 0.5, 1.5, 3.5 s: not a reconnect storm
        assert all(g2 > 1.6 * g1 for g1, g2 in zip(gaps, gaps[1:])), gaps  # doubling
        assert gaps[0] == pytest.approx(0.5, abs=0.2)
        peer.mode = "serve"  # the peer comes back
        got = None
        end = time.monotonic() + 12.0
        while got is None and time.monotonic() < end:
            got = link.recv(0.05)
            link.send(_ping(3))
        assert got is not None and got.seq == 7
        end = time.monotonic() + 2.0
        while b"" == peer.received and time.monotonic() < end:
            link.send(_ping(3))
            time.sleep(0.05)
        assert peer.received  # and our frames reach it again
        assert any("reconnected after" in r.getMessage() for r in caplog.records)
        assert len([r for r in caplog.records if r.levelno >= logging.WARNING]) == 1
    finally:
        link.close()
        peer.stop()
    out, _err = capfd.readouterr()
    assert out == ""  # pymavlink's "EOF on TCP socket" prints never happen
