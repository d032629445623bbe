"""MAVLink forwarding (``--forward``): raw frames both ways, routing, signing across it, failures, bounded buffers.

The fleet's aircraft are scripted on in-memory links; the other ground station
is a real loopback socket (UDP or TCP) on the forward endpoint.
"""

from __future__ import annotations

import logging
import socket
import time

import pytest

from gcs_planner.errors import LinkError
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.forward import changes_aircraft, open_forwarder
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.mavlink.signing import SigningKey, SigningPolicy, signing_timestamp

KEY = SigningKey(secret=bytes.fromhex("0f1e2d3c4b5a69788796a5b4c3d2e1f00112233445566778899aabbccddeeff0"))
PEER_SYSID = 254


def _codec(system: int, component: int = 1, key: SigningKey | None = None) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key.secret
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = signing_timestamp(time.time())
    return mav


def _hb(mav: M.MAVLink) -> bytes:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10, 4, 3).pack(mav)


def _gcs_hb(mav: M.MAVLink) -> bytes:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3).pack(mav)


def _signed(buf: bytes) -> bool:
    return buf[0] == 0xFD and bool(buf[2] & 0x01)


class _UdpStation:
    """The other ground station: a UDP socket listening where ``--forward udp:`` sends."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.port = self.sock.getsockname()[1]
        self.spec = f"udp:127.0.0.1:{self.port}"
        self.peer: tuple[str, int] | None = None

    def datagrams(self, wait_s: float = 0.15) -> list[bytes]:
        """Every datagram received until ``wait_s`` passes without one."""
        out = []
        self.sock.settimeout(wait_s)
        while True:
            try:
                data, self.peer = self.sock.recvfrom(65535)
            except TimeoutError:
                return out
            out.append(data)

    def frames(self, wait_s: float = 0.15) -> list[bytes]:
        """The frames of every datagram received, as raw bytes, in order."""
        parser = M.MAVLink(None)  # no key: signed frames are split off as they are
        return [bytes(m.get_msgbuf()) for d in self.datagrams(wait_s) for m in parser.parse_buffer(d) or ()]

    def send(self, frame: bytes) -> None:
        assert self.peer is not None, "the forwarder has not sent anything yet"
        self.sock.sendto(frame, self.peer)

    def close(self) -> None:
        self.sock.close()


def _fleet(n: int, forward: list[str], *, signing: bool = False, **fw):
    """A fleet of ``n`` aircraft (sysid i+1 on link i), discovered, with the forwarder; returns (fleet, vehicle ends, codecs)."""
    gcs_ends, veh_ends, codecs = [], [], []
    for i in range(n):
        gcs, veh = MemoryLink.pair(b_system=i + 1)
        if signing:
            gcs.enable_signing(SigningPolicy(key=KEY, require=True))
            veh.enable_signing(SigningPolicy(key=KEY, require=True))
        gcs_ends.append(gcs)
        veh_ends.append(veh)
        codecs.append(_codec(i + 1, key=KEY if signing else None))
    fleet = Fleet(gcs_ends, download_on_discovery=False, forwarder=open_forwarder(forward, **{"period_s": 0.0, **fw}))
    for veh, mav in zip(veh_ends, codecs, strict=True):
        veh.write(_hb(mav))
    assert sorted(e.sysid for e in fleet.poll(0.0) if e.kind == "discovered") == list(range(1, n + 1))
    for veh in veh_ends:
        _drain(veh)
    return fleet, veh_ends, codecs


def _drain(link: MemoryLink) -> list[M.MAVLink_message]:
    out = []
    while (msg := link.recv(0.0)) is not None:
        out.append(msg)
    return out


def _from_peer(link: MemoryLink) -> list[M.MAVLink_message]:
    return [m for m in _drain(link) if m.get_srcSystem() == PEER_SYSID]


@pytest.fixture()
def station():
    s = _UdpStation()
    yield s
    s.close()


def test_signed_frames_cross_unchanged_both_ways_and_are_routed_by_target(station):
    fleet, vehs, codecs = _fleet(2, [station.spec], signing=True)
    try:
        sent = [_hb(codecs[0]), M.MAVLink_global_position_int_message(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(codecs[1])]
        vehs[0].write(sent[0])
        vehs[1].write(sent[1])
        fleet.poll(1.0)
        got = [f for f in station.frames() if f[5] in (1, 2)]  # the aircraft's (the discovery heartbeats were forwarded too)
        assert sent[0] in got and sent[1] in got
        assert all(_signed(f) for f in got)
        # the other station signs with the aircraft's key; its command to sys 2 reaches sys 2 alone, signature intact
        peer = _codec(PEER_SYSID, 190, key=KEY)
        cmd = M.MAVLink_command_long_message(2, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 12, 0, 0, 0, 0, 0).pack(peer)
        station.send(cmd)
        deadline = time.monotonic() + 2.0
        events = []
        while not events and time.monotonic() < deadline:
            events = fleet.poll(1.1)
        assert [(e.kind, e.sysid, e.detail) for e in events] == [
            ("operator_command", 2, f"COMMAND_LONG MAV_CMD_DO_SET_MODE from {station.spec}")]
        at_2 = _from_peer(vehs[1])  # the aircraft's side requires valid signatures: it admitted the frame
        assert [bytes(m.get_msgbuf()) for m in at_2] == [cmd] and at_2[0].get_signed()
        assert _from_peer(vehs[0]) == []
        assert vehs[1].stats.dropped_unsigned == 0
    finally:
        fleet.close()


def test_broadcasts_go_to_every_aircraft_and_are_never_taken_for_an_aircraft(station):
    fleet, vehs, _ = _fleet(3, [station.spec])
    try:
        fleet.tick(0.0)  # our heartbeat goes out: the station learns where we are
        station.frames(0.2)
        peer = _codec(PEER_SYSID, 190)
        frames = [
            _gcs_hb(peer),  # no target: every aircraft
            M.MAVLink_command_long_message(0, 0, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(peer),
            _hb(_codec(7)),  # looks like an aircraft, but came from the other station's side
            M.MAVLink_mission_request_list_message(9, 1, 0).pack(peer),  # an aircraft not heard yet: every link
            M.MAVLink_param_request_list_message(255, 0).pack(peer),  # for us: no aircraft gets it
        ]
        for f in frames:
            station.send(f)
        events = []
        deadline = time.monotonic() + 2.0
        while len(events) < 3 and time.monotonic() < deadline:
            events += fleet.poll(0.1)
        assert sorted((e.kind, e.sysid) for e in events) == [("operator_command", s) for s in (1, 2, 3)]
        assert {e.detail for e in events} == {f"COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM from {station.spec}"}
        for veh in vehs:
            got = [bytes(m.get_msgbuf()) for m in _drain(veh) if m.get_srcSystem() in (PEER_SYSID, 7)]
            assert got == frames[:4]
        assert 7 not in fleet.vehicles and sorted(fleet.vehicles) == [1, 2, 3]
    finally:
        fleet.close()


def test_our_traffic_is_shown_to_the_station_once_and_not_sent_to_the_aircraft_twice(station):
    fleet, vehs, _ = _fleet(3, [station.spec])
    try:
        station.frames(0.2)
        fleet.tick(5.0)
        fleet.poll(5.0)  # what the loop queued goes out at its next pass
        got = station.frames()
        ours = [M.MAVLink(None).parse_buffer(f)[0] for f in got if f[5] == 255]
        assert [m.get_type() for m in ours].count("HEARTBEAT") == 1  # three links, one heartbeat shown
        for veh in vehs:
            assert [m.get_type() for m in _drain(veh)].count("HEARTBEAT") == 1
        fleet.send(1, [M.MAVLink_mission_count_message(2, 1, 3, 0)])
        fleet.poll(5.1)
        shown = [M.MAVLink(None).parse_buffer(f)[0] for f in station.frames()]
        assert [(m.get_type(), m.target_system) for m in shown] == [("MISSION_COUNT", 2)]
        assert [m.get_type() for m in _drain(vehs[1])] == ["MISSION_COUNT"]
    finally:
        fleet.close()


def test_frames_go_out_batched_in_whole_frame_datagrams_at_most_every_period(station):
    now = [0.0]
    fleet, vehs, codecs = _fleet(1, [station.spec], period_s=0.01, clock=lambda: now[0])
    try:
        station.frames(0.2)
        sent = [M.MAVLink_global_position_int_message(i, 2, 3, 4, 5, 6, 7, 8, 9).pack(codecs[0]) for i in range(100)]
        for f in sent:
            vehs[0].write(f)
        now[0] = 1.0
        fleet.poll(1.0)
        grams = station.datagrams()
        assert len(grams) == -(-sum(map(len, sent)) // (1400 // len(sent[0]) * len(sent[0])))  # full datagrams, then the rest
        assert all(len(g) <= 1400 for g in grams) and b"".join(grams) == b"".join(sent)  # whole frames, in order
        vehs[0].write(sent[0])
        now[0] = 1.005
        fleet.poll(1.0)  # within the period: queued, not sent
        assert station.datagrams(0.1) == []
        now[0] = 1.011
        fleet.poll(1.0)
        assert station.datagrams() == [sent[0]]
    finally:
        fleet.close()


def test_a_station_not_listening_is_warned_about_once_and_the_loop_goes_on(caplog):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there now (ECONNREFUSED)
    caplog.set_level(logging.INFO, logger="gcs_planner.mavlink.forward")
    fleet, vehs, codecs = _fleet(1, [f"udp:127.0.0.1:{port}"])
    try:
        for i in range(50):
            vehs[0].write(_hb(codecs[0]))
            fleet.poll(float(i))
            fleet.tick(float(i))
        assert fleet.vehicles[1].telemetry.last_heartbeat_s == 49.0  # the aircraft's side went on
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1 and f"--forward udp:127.0.0.1:{port}" in warnings[0].getMessage()
        assert "refused" in warnings[0].getMessage()
        late = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the ground station starts after all
        late.bind(("127.0.0.1", port))
        late.settimeout(1.0)
        try:
            vehs[0].write(_hb(codecs[0]))
            fleet.poll(50.0)
            data, addr = late.recvfrom(65535)
            assert 1 in [m.get_srcSystem() for m in M.MAVLink(None).parse_buffer(data)]  # the aircraft's heartbeat arrives
            late.sendto(_gcs_hb(_codec(PEER_SYSID, 190)), addr)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline and not _from_peer(vehs[0]):
                fleet.poll(51.0)
        finally:
            late.close()
        assert any("works again" in r.getMessage() for r in caplog.records)
        assert len([r for r in caplog.records if r.levelno == logging.WARNING]) == 1
    finally:
        fleet.close()


def test_tcpin_serves_several_stations_and_a_slow_one_loses_frames_without_stalling(caplog):
    caplog.set_level(logging.INFO, logger="gcs_planner.mavlink.forward")
    fleet, vehs, codecs = _fleet(1, ["tcpin:127.0.0.1:0"], buffer_bytes=16_384)
    fw = fleet.forwarder
    assert fw is not None
    port = fw.address(0)[1]
    fast = socket.create_connection(("127.0.0.1", port))
    slow = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    slow.connect(("127.0.0.1", port))
    try:
        deadline = time.monotonic() + 2.0
        while fw.clients < 2 and time.monotonic() < deadline:
            fleet.poll(0.0)
        assert fw.clients == 2
        frame = M.MAVLink_global_position_int_message(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(codecs[0])
        fast.settimeout(0.0)
        received = bytearray()
        t0 = time.perf_counter()
        for i in range(5000):  # about 200 kB: far beyond what the slow station's socket and our buffer hold
            vehs[0].write(frame)
            fleet.poll(1.0)
            try:
                received += fast.recv(65535)
            except BlockingIOError:
                pass
        elapsed_s = time.perf_counter() - t0
        assert elapsed_s < 5.0  # nothing blocked (5,000 passes; about 0.3 s when the machine is quiet)
        fast.settimeout(0.05)
        deadline = time.monotonic() + 2.0
        while len(received) < 5000 * len(frame) and time.monotonic() < deadline:
            fleet.poll(1.0)
            try:
                received += fast.recv(65535)
            except TimeoutError:
                pass
        assert bytes(received).count(frame) == 5000  # the fast station missed nothing
        assert fw.dropped > 0
        slow_warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(slow_warnings) == 1 and "reads too slowly" in slow_warnings[0].getMessage()
        slow.settimeout(0.2)
        got = 0
        while True:  # the slow station reads now: the buffer drains, the drop count is told
            try:
                chunk = slow.recv(65535)
            except TimeoutError:
                break
            got += len(chunk)
            fleet.poll(2.0)
        assert any("caught up" in r.getMessage() for r in caplog.records)
        # both stations can talk to the aircraft
        peer = _codec(PEER_SYSID, 190)
        fast.sendall(M.MAVLink_set_mode_message(1, 1, 11).pack(peer))
        slow.sendall(_gcs_hb(peer))
        events, at_aircraft = [], []
        deadline = time.monotonic() + 2.0
        while len(at_aircraft) < 2 and time.monotonic() < deadline:
            events += fleet.poll(3.0)
            at_aircraft += _from_peer(vehs[0])
        assert [(e.kind, e.sysid) for e in events] == [("operator_command", 1)]
        assert events[0].detail.startswith("SET_MODE from tcpin:127.0.0.1:0 (client 127.0.0.1:")
        assert sorted(m.get_type() for m in at_aircraft) == ["HEARTBEAT", "SET_MODE"]
        fast.close()  # a station that leaves is told at INFO; the port keeps listening for the next
        deadline = time.monotonic() + 2.0
        while fw.clients > 1 and time.monotonic() < deadline:
            fleet.poll(4.0)
        assert fw.clients == 1 and any("disconnected" in r.getMessage() for r in caplog.records)
    finally:
        fast.close()
        slow.close()
        fleet.close()


def test_what_changes_an_aircraft():
    cmd = lambda c: M.MAVLink_command_long_message(1, 1, c, 0, 0, 0, 0, 0, 0, 0, 0)  # noqa: E731
    cmd_int = M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    changing = [
        (M.MAVLink_set_mode_message(1, 1, 11), "SET_MODE"),
        (M.MAVLink_mission_count_message(1, 1, 3, 0), "MISSION_COUNT"),
        (M.MAVLink_mission_clear_all_message(1, 1, 0), "MISSION_CLEAR_ALL"),
        (M.MAVLink_mission_set_current_message(1, 1, 2), "MISSION_SET_CURRENT"),
        (M.MAVLink_mission_item_int_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 0, 0, 100, 0), "MISSION_ITEM_INT"),
        (M.MAVLink_mission_item_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 0, 0, 100, 0), "MISSION_ITEM"),
        (cmd(M.MAV_CMD_DO_SET_MODE), "COMMAND_LONG MAV_CMD_DO_SET_MODE"),
        (cmd(M.MAV_CMD_DO_SET_MISSION_CURRENT), "COMMAND_LONG MAV_CMD_DO_SET_MISSION_CURRENT"),
        (cmd(M.MAV_CMD_NAV_RETURN_TO_LAUNCH), "COMMAND_LONG MAV_CMD_NAV_RETURN_TO_LAUNCH"),
        (cmd(M.MAV_CMD_NAV_LOITER_UNLIM), "COMMAND_LONG MAV_CMD_NAV_LOITER_UNLIM"),
        (cmd(M.MAV_CMD_COMPONENT_ARM_DISARM), "COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM"),
        (cmd_int, "COMMAND_INT MAV_CMD_MISSION_START"),
    ]
    for msg, what in changing:
        assert changes_aircraft(msg) == what
    asking = [M.MAVLink_mission_request_list_message(1, 1, 0), M.MAVLink_mission_request_int_message(1, 1, 0, 0),
              M.MAVLink_param_request_list_message(1, 1), cmd(M.MAV_CMD_REQUEST_MESSAGE),
              cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL), M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)]
    assert [changes_aircraft(m) for m in asking] == [None] * len(asking)


def test_an_endpoint_that_cannot_be_opened_is_one_clear_line():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        with pytest.raises(LinkError) as err:
            open_forwarder(["udp:127.0.0.1:14550", f"tcpin:127.0.0.1:{port}"])
        assert str(err.value) == f"--forward tcpin:127.0.0.1:{port}: cannot listen: Address already in use"
    for spec, why in (("tcp:127.0.0.1:5760", "expected udp:HOST:PORT"), ("udp:127.0.0.1", "no ':' before a port"),
                      ("udp:127.0.0.1:0", "port 0 is out of range"), ("udp:no.such.host.invalid:14550", "cannot open")):
        with pytest.raises(LinkError) as err:
            open_forwarder([spec])
        assert str(err.value).startswith(f"--forward {spec}: ") and why in str(err.value)


def test_the_command_line_names_a_bad_forward_endpoint_in_one_line(capsys):
    from gcs_planner.app.cli import main

    code = main(["--connect", "udpout:127.0.0.1:9", "--config", "configs/paper.yaml", "--json-log",
                 "--forward", "udp:127.0.0.1:14550", "--forward", "tcp:127.0.0.1:5760"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1] == ("--forward tcp:127.0.0.1:5760: expected udp:HOST:PORT (send to a ground station listening there) "
                       "or tcpin:HOST:PORT (listen for ground stations)")
    assert not any("Traceback" in line for line in err)
