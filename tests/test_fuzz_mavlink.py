"""Fuzz the SITL's MAVLink receive path: garbage in, no crash, no hang, valid traffic still served.

Three kinds of input, all fed to a live simulated aircraft:

* random bytes sprinkled with MAVLink start bytes (0xFD, 0xFE) and whole frames;
* mutated valid frames (bit flips, truncation, changed length, message id or
  flags), with the CRC recomputed or not;
* well-formed frames with valid CRC of every message type the vehicle
  handles, with random payload bytes: random field values (NaN, huge counts,
  bad strings) reach the handlers.

After the garbage, 280 zero bytes (the longest frame) end whatever partial
frame the parser waits for: a stream parser cannot know where garbage ends,
and this is the resynchronisation any byte stream needs.  Then valid
commands must be answered.  A valid command *before* the garbage must be
answered too.  Optionally with signing on (random frames flagged signed).

``GCS_FUZZ_EXAMPLES=5000 python -m pytest tests/test_fuzz_mavlink.py`` fuzzes
longer; ``tests/atheris_mavlink.py`` drives the same receive path with
atheris (coverage-guided, optional).
"""

from __future__ import annotations

import os
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import MemoryLink, PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.mavlink.signing import SigningKey, SigningPolicy
from sitl.settings import SitlSettings
from sitl.sim import Simulation

SCENARIO = load_scenario("configs/paper.yaml")
KEY = SigningKey(secret=bytes(range(100, 132)))
_BY_NAME = {cls.msgname: (mid, cls) for mid, cls in m.mavlink_map.items()}
_PROBE = Simulation(SCENARIO, SitlSettings(), vehicles=1, world=False)
HANDLED = sorted(_BY_NAME[n][0] for n in _PROBE.servers[0]._handlers if n in _BY_NAME)
RESYNC = bytes(280)
FUZZ = settings(max_examples=int(os.environ.get("GCS_FUZZ_EXAMPLES", "120")), deadline=2000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _frame(msg_id: int, payload: bytes, *, seq: int = 0, incompat: int = 0, sysid: int = 255, signature: bytes = b"") -> bytes:
    """A MAVLink 2 frame with a valid CRC (for a known id) around ``payload``."""
    header = bytes([0xFD, len(payload), incompat, 0, seq & 0xFF, sysid, 190, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
    cls = m.mavlink_map.get(msg_id)
    crc = m.x25crc(header[1:] + payload)
    if cls is not None:
        crc.accumulate(bytes([cls.crc_extra]))
    return header + payload + crc.crc.to_bytes(2, "little") + signature


@st.composite
def random_payload_frames(draw):
    msg_id = draw(st.sampled_from(HANDLED))
    size = m.mavlink_map[msg_id].unpacker.size
    payload = draw(st.binary(min_size=1, max_size=min(255, size + 3)))
    frame = _frame(msg_id, payload, seq=draw(st.integers(0, 255)), sysid=draw(st.sampled_from([255, 1, 0, 254])))
    if draw(st.booleans()):  # address it to the vehicle, so the handler runs, fields otherwise random
        codec = m.MAVLink(None, srcSystem=255, srcComponent=190)
        msg = codec.parse_buffer(frame)[0]
        if hasattr(msg, "target_system"):
            msg.target_system = 1
            if hasattr(msg, "target_component"):
                msg.target_component = draw(st.sampled_from([0, 1]))
            frame = msg.pack(codec)
    if draw(st.booleans()):  # flagged signed, with a random signature block
        body = bytearray(frame)
        body[2] |= 1
        frame = _frame(int.from_bytes(body[7:10], "little"), bytes(body[10:-2]), seq=body[4], incompat=1, sysid=body[5],
                       signature=draw(st.binary(min_size=13, max_size=13)))
    return frame


def _valid_messages():
    return [
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 11, 0, 0, 0, 0, 0),
        m.MAVLink_mission_count_message(1, 1, 3, 0),
        m.MAVLink_param_set_message(1, 1, b"WP_LOITER_RAD", 150.0, m.MAV_PARAM_TYPE_REAL32),
        m.MAVLink_mission_item_int_message(1, 1, 1, 6, 16, 0, 1, 0, 0, 0, 0, 558_730_000, -42_880_000, 100, 0),
        m.MAVLink_set_mode_message(1, 1, 10),
        m.MAVLink_request_data_stream_message(1, 1, 0, 4, 1),
        m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
    ]


@st.composite
def mutated_frames(draw):
    codec = m.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = draw(st.sampled_from(_valid_messages()))
    buf = bytearray(msg.pack(codec))
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["flip", "truncate", "extend", "length", "msgid", "flags"]))
        if kind == "flip" and buf:
            i = draw(st.integers(0, len(buf) - 1))
            buf[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "truncate":
            del buf[draw(st.integers(0, len(buf))):]
        elif kind == "extend":
            buf += draw(st.binary(max_size=40))
        elif kind == "length" and len(buf) > 1:
            buf[1] = draw(st.integers(0, 255))
        elif kind == "msgid" and len(buf) > 9:
            buf[7:10] = draw(st.integers(0, 2**24 - 1)).to_bytes(3, "little")
        elif kind == "flags" and len(buf) > 2:
            buf[2] = draw(st.integers(0, 255))
    if draw(st.booleans()) and len(buf) >= 12 and buf[0] == 0xFD:  # make the CRC right again
        mid = int.from_bytes(buf[7:10], "little")
        buf = bytearray(_frame(mid, bytes(buf[10 : 10 + min(buf[1], len(buf) - 12)]), seq=buf[4], incompat=buf[2] & 1))
    return bytes(buf)


garbage = st.lists(
    st.one_of(
        st.binary(max_size=64),
        st.sampled_from([b"\xfd", b"\xfe", b"\xfd\xff", b"\xfe\xff"]),
        mutated_frames(),
        random_payload_frames(),
    ),
    min_size=1,
    max_size=25,
).map(b"".join)


def _acks(gcs: MemoryLink, sim: Simulation, command: int, steps: int = 10) -> int:
    n = 0
    for _ in range(steps):
        sim.step()
        while (msg := gcs.recv(0.0)) is not None:
            if msg.get_type() == "COMMAND_ACK" and msg.command == command and msg.result == m.MAV_RESULT_ACCEPTED:
                n += 1
    return n


def _request(codec: m.MAVLink, msg_id: int) -> bytes:
    return m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0).pack(codec)


@pytest.mark.slow
@FUZZ
@given(data=garbage, signing=st.booleans())
def test_garbage_into_the_vehicle_never_crashes_and_valid_commands_around_it_are_answered(data, signing):
    sim = Simulation(SCENARIO, SitlSettings(), vehicles=1, world=False)
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    if signing:
        sim.enable_signing(KEY)
        gcs.enable_signing(SigningPolicy(key=KEY, require=False))
    sim.advance(1.2)
    t0 = time.monotonic()
    before = _request(gcs.mav, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    after = _request(gcs.mav, m.MAVLINK_MSG_ID_HOME_POSITION)
    gcs.write(before + data + RESYNC + after)
    assert _acks(gcs, sim, m.MAV_CMD_REQUEST_MESSAGE) >= 2
    # and the aircraft still talks: heartbeats keep coming
    sim.advance(1.5)
    types = set()
    while (msg := gcs.recv(0.0)) is not None:
        types.add(msg.get_type())
    assert "HEARTBEAT" in types
    assert time.monotonic() - t0 < 2.0  # no hang


@pytest.mark.slow
@FUZZ
@given(chunks=st.lists(random_payload_frames(), min_size=1, max_size=40))
def test_well_formed_frames_with_random_fields_reach_the_handlers_without_harm(chunks):
    sim = Simulation(SCENARIO, SitlSettings(), vehicles=1, world=False)
    gcs, veh = MemoryLink.pair()
    sim.attach(veh)
    sim.advance(1.2)
    for c in chunks:
        gcs.write(c)
    sim.advance(0.5)
    s = sim.state
    assert all(map(lambda v: v == v, (float(s.x_m[0]), float(s.y_m[0]), float(s.alt_m[0]))))  # no NaN state
    gcs.write(RESYNC + _request(gcs.mav, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert _acks(gcs, sim, m.MAV_CMD_REQUEST_MESSAGE) == 1


@pytest.mark.integration
@settings(max_examples=25, deadline=3000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(datagrams=st.lists(garbage, min_size=1, max_size=8))
def test_garbage_datagrams_over_udp_then_a_real_client_is_served(datagrams):
    sim = Simulation(SCENARIO, SitlSettings(), vehicles=1, world=False)
    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    sim.attach(server)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client = PymavlinkLink(f"udpout:127.0.0.1:{server.address[1]}")
    try:
        for d in datagrams:
            attacker.sendto(d[:65000], server.address)
        attacker.sendto(RESYNC, server.address)
        for _ in range(5):
            sim.step()
        client.send(m.MAVLink_command_long_message(1, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
        ack = None
        for _ in range(50):
            sim.step()
            msg = client.recv(0.01)
            while msg is not None and ack is None:
                if msg.get_type() == "COMMAND_ACK" and msg.command == m.MAV_CMD_REQUEST_MESSAGE:
                    ack = msg
                msg = client.recv(0.0)
            if ack is not None:
                break
        assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED
    finally:
        attacker.close()
        client.close()
        sim.close()
