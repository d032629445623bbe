"""MAVLink 2 signing: key loading, verification and replays, links, and a signed SITL aircraft."""

from __future__ import annotations

import logging
import os
import time

import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.errors import SigningKeyError
from gcs_planner.mavlink.link import MemoryLink, PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.mavlink.mission_protocol import RetryPolicy
from gcs_planner.mavlink.signing import (
    SignatureVerifier,
    SigningKey,
    SigningPolicy,
    load_key,
    parse_key,
    signing_timestamp,
)
from sitl.settings import SitlSettings
from sitl import cli as sitl_cli
from sitl.sim import Simulation
from sitl.testing import LockstepGcs, SimThread, loiter_mission, upload_verified

KEY_HEX = "0f1e2d3c4b5a69788796a5b4c3d2e1f00112233445566778899aabbccddeeff0"
KEY = SigningKey(secret=bytes.fromhex(KEY_HEX))
OTHER = SigningKey(secret=bytes(range(32)))


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("configs/paper.yaml")


def _codec(key: SigningKey | None, *, system: int = 255, timestamp: int | None = None) -> m.MAVLink:
    mav = m.MAVLink(None, srcSystem=system, srcComponent=190)
    if key is not None:
        mav.signing.secret_key = key.secret
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = signing_timestamp(time.time()) if timestamp is None else timestamp
    return mav


def _cmd(mode: int = 10) -> m.MAVLink_message:
    return m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0)


# --------------------------------------------------------------------------- keys


def test_key_inline_or_file_with_comments(tmp_path):
    assert load_key(KEY_HEX).secret == KEY.secret
    assert load_key(KEY_HEX.upper() + "\n").secret == KEY.secret
    f = tmp_path / "key.hex"
    f.write_text(f"# fleet key\n  {KEY_HEX[:32]}\n{KEY_HEX[32:]}  \n")
    os.chmod(f, 0o600)
    assert load_key(f) == KEY and load_key(str(f)) == KEY
    assert KEY_HEX not in repr(KEY) and KEY_HEX not in str(KEY)
    assert len(KEY.fingerprint) == 8 and KEY.fingerprint not in KEY_HEX
    assert KEY.fingerprint != OTHER.fingerprint


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (KEY_HEX[:-1], "found 63 characters"),
        (KEY_HEX + "00", "found 66 characters"),
        (KEY_HEX[:-2] + "zz", "2 of them not hexadecimal"),
        ("", "found 0 characters"),
    ],
)
def test_bad_key_files_name_the_problem_never_the_key(tmp_path, content, message):
    f = tmp_path / "bad.key"
    f.write_text(content)
    with pytest.raises(SigningKeyError) as err:
        load_key(f)
    assert message in str(err.value) and str(f) in str(err.value)
    if len(content) > 8:
        assert content[:40] not in str(err.value)


def test_missing_file_directory_and_mistyped_inline_key(tmp_path):
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_key(tmp_path / "nope.key")
    with pytest.raises(SigningKeyError, match="is a directory"):
        load_key(tmp_path)
    with pytest.raises(SigningKeyError, match="inline signing key: expected 64 hexadecimal characters, found 62") as err:
        load_key(KEY_HEX[:62])
    assert KEY_HEX[:62] not in str(err.value)
    with pytest.raises(SigningKeyError, match="not ASCII"):
        (tmp_path / "bin.key").write_bytes(b"\xff\xfe" * 32)
        load_key(tmp_path / "bin.key")
    with pytest.raises(SigningKeyError):
        SigningKey(secret=b"short")
    with pytest.raises(SigningKeyError, match="config link.signing_key"):
        parse_key("abc", source="config link.signing_key")


def test_world_readable_key_file_warns_without_the_key(tmp_path, caplog):
    f = tmp_path / "open.key"
    f.write_text(KEY_HEX)
    os.chmod(f, 0o644)
    with caplog.at_level(logging.WARNING):
        assert load_key(f) == KEY
    assert "readable by other users" in caplog.text and KEY_HEX not in caplog.text


# --------------------------------------------------------------------------- verifier


def test_verifier_accepts_signed_and_rejects_unsigned_tampered_wrong_key_and_replays():
    v = SignatureVerifier(KEY)
    tx = _codec(KEY)
    good = bytearray(_cmd().pack(tx))
    assert v.check_frame(good) == "signed"
    assert v.check_frame(good) == "replayed"  # the same frame again
    assert v.check_frame(_cmd().pack(_codec(None))) == "unsigned"
    assert v.check_frame(_cmd().pack(_codec(OTHER))) == "bad_signature"
    tampered = bytearray(_cmd(11).pack(tx))
    tampered[14] ^= 0x01  # inside the payload; the signature no longer matches
    assert v.check_frame(tampered) == "bad_signature"
    assert v.check_frame(_cmd(11).pack(tx)) == "signed"  # the stream goes on


def test_forged_future_timestamp_does_not_lock_out_the_genuine_stream():
    """pymavlink records a frame's timestamp before checking its signature; we do not."""
    v = SignatureVerifier(KEY)
    tx = _codec(KEY)
    assert v.check_frame(_cmd().pack(tx)) == "signed"
    forged = _codec(OTHER, timestamp=2**47)  # same stream (link 0, 255/190), far future, wrong key
    assert v.check_frame(_cmd().pack(forged)) == "bad_signature"
    assert v.check_frame(_cmd().pack(tx)) == "signed"


def test_new_stream_more_than_a_minute_old_is_a_replay():
    now = time.time()
    v = SignatureVerifier(KEY, wall_clock=lambda: now)
    stale = _codec(KEY, timestamp=signing_timestamp(now - 120.0))
    assert v.check_frame(_cmd().pack(stale)) == "replayed"
    recent = _codec(KEY, system=254, timestamp=signing_timestamp(now - 30.0))
    assert v.check_frame(_cmd().pack(recent)) == "signed"


def test_memory_link_require_drops_what_is_not_signed_and_signs_what_it_sends():
    gcs, veh = MemoryLink.pair(a_system=255, b_system=1)
    gcs.enable_signing(SigningPolicy(key=KEY, require=True))
    veh.send(m.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3))  # unsigned
    assert gcs.recv() is None and gcs.stats.dropped_unsigned == 1
    veh.enable_signing(SigningPolicy(key=KEY, require=False))
    veh.send(m.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3))
    got = gcs.recv()
    assert got is not None and got.get_signed() and gcs.signing.counts["signed"] == 1
    gcs.send(_cmd())
    seen = veh.recv()
    assert seen is not None and seen.get_signed()
    veh.signing.policy = SigningPolicy(key=OTHER, require=False)  # the verifier keeps KEY
    gcs.write(_cmd().pack(_codec(OTHER)))  # wrong key, require=False: passed on, marked unsigned
    seen = veh.recv()
    assert seen is not None and not seen.get_signed()


def test_outgoing_timestamp_follows_the_wall_clock():
    gcs, veh = MemoryLink.pair()
    gcs.enable_signing(SigningPolicy(key=KEY))
    gcs.mav.signing.timestamp = 5  # as if it had lagged far behind
    gcs.send(_cmd())
    assert gcs.mav.signing.timestamp >= signing_timestamp(time.time()) - 100_000


# --------------------------------------------------------------------------- a signed SITL aircraft


def _signed_sim(scenario):
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
    sim.enable_signing(KEY)
    good_gcs, good_veh = MemoryLink.pair()
    good_gcs.enable_signing(SigningPolicy(key=KEY, require=True))
    rogue_gcs, rogue_veh = MemoryLink.pair()
    sim.attach(good_veh)
    sim.attach(rogue_veh)
    sim.advance(1.5)  # past INITIALISING
    return sim, LockstepGcs(sim, good_gcs), LockstepGcs(sim, rogue_gcs)


def test_unsigned_rogue_cannot_change_mode_or_mission_while_signed_gcs_can(scenario, caplog):
    sim, good, rogue = _signed_sim(scenario)
    ap = sim.autopilots[0]
    o = scenario.origin
    mission_a = loiter_mission(o, 1, (250.0, 350.0), 200.0, 100.0, waypoint_m=(100.0, 200.0))
    mission_b = loiter_mission(o, 1, (900.0, 900.0), 150.0, 80.0)
    with caplog.at_level(logging.INFO):
        assert good.upload(mission_a) == m.MAV_MISSION_ACCEPTED
        assert len(ap.items) == 2
        before = ap.mode
        # the rogue: no reply, no effect
        assert rogue.set_mode(10) is None
        rogue.send(m.MAVLink_set_mode_message(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11))
        assert rogue.upload(mission_b, timeout_s=3.0) is None
        rogue.send(m.MAVLink_mission_clear_all_message(1, 1, 0))
        rogue.send(m.MAVLink_param_set_message(1, 1, b"WP_LOITER_RAD", 10.0, m.MAV_PARAM_TYPE_REAL32))
        sim.advance(1.0)
        assert ap.mode == before and len(ap.items) == 2 and sim.params[0]["WP_LOITER_RAD"] != 10.0
        assert good.download() is not None and len(good.download()) == 3
        # ... while the signed ground station commands as usual
        assert good.set_mode(10) == m.MAV_RESULT_ACCEPTED
        assert ap.mode == 10
    rejected = sim.servers[0].rejected_unsigned
    for name in ("COMMAND_LONG", "SET_MODE", "MISSION_COUNT", "MISSION_CLEAR_ALL", "PARAM_SET"):
        assert rejected.get(name, 0) >= 1, name
    assert "rejected COMMAND_LONG from 255/190: not validly signed" in caplog.text
    assert KEY_HEX not in caplog.text and KEY_HEX.upper() not in caplog.text


def test_rogue_with_wrong_key_or_replayed_frames_is_rejected_but_may_watch(scenario):
    sim, good, rogue = _signed_sim(scenario)
    rogue.link.enable_signing(SigningPolicy(key=OTHER, require=False))
    ap = sim.autopilots[0]
    assert rogue.set_mode(11) is None and ap.mode != 11
    # replay a genuine signed frame captured from the good link, on the rogue's link
    frame = _cmd(11).pack(good.link.mav)
    good.link.write(frame)
    assert good.wait(lambda x: x.get_type() == "COMMAND_ACK") is not None and ap.mode == 11
    assert good.set_mode(12) == m.MAV_RESULT_ACCEPTED
    rogue.link.write(frame)
    sim.advance(1.0)
    assert ap.mode == 12
    # an observer without the key still gets telemetry (marked unsigned) and may download
    hb = rogue.wait_type("HEARTBEAT", 2.0)
    assert hb is not None and not hb.get_signed()
    assert rogue.download() is not None
    signed_hb = good.wait_type("HEARTBEAT", 2.0)
    assert signed_hb is not None and signed_hb.get_signed()


@pytest.mark.slow
@pytest.mark.integration
def test_signed_gcs_and_unsigned_rogue_over_udp(scenario):
    """Real sockets, the SITL paced in a thread: the signed client uploads and switches to AUTO."""
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    sim.attach(server)
    sim.enable_signing(KEY)
    port = server.address[1]
    rogue = PymavlinkLink(f"udpout:127.0.0.1:{port}")
    good = PymavlinkLink(f"udpout:127.0.0.1:{port}", signing=SigningPolicy(key=KEY, require=True))
    ap = sim.autopilots[0]
    items = loiter_mission(scenario.origin, 1, (250.0, 350.0), 200.0, 100.0, waypoint_m=(100.0, 200.0))

    def replies(link, names, wait_s):
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            msg = link.recv(0.05)
            if msg is not None and msg.get_type() in names:
                return msg
        return None

    try:
        with SimThread(sim, speedup=4.0):
            time.sleep(0.5)
            rogue.send(_cmd(10))
            rogue.send(m.MAVLink_mission_count_message(1, 1, 2, 0))
            assert replies(rogue, {"COMMAND_ACK", "MISSION_REQUEST", "MISSION_ACK"}, 1.5) is None
            assert ap.mode != 10 and not ap.items
            good.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            result = upload_verified(good, items, target_system=1, policy=RetryPolicy(timeout_s=0.5, retries=5))
            assert result.ok, result.reason
            good.send(_cmd(10))
            ack = replies(good, {"COMMAND_ACK"}, 3.0)
            assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED and ap.mode == 10
            assert good.stats.dropped_unsigned == 0 and good.signing.counts["signed"] > 0
    finally:
        rogue.close()
        good.close()
    assert sim.servers[0].rejected_unsigned.get("COMMAND_LONG", 0) >= 1


def test_gcs_sitl_signing_key_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "short.key"
    bad.write_text(KEY_HEX[:40])
    assert sitl_cli.main(["configs/paper.yaml", "--signing-key", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "expected 64 hexadecimal characters" in err and KEY_HEX[:40] not in err
    assert sitl_cli.main(["configs/paper.yaml", "--signing-key", str(tmp_path / "missing.key")]) == 2
    assert "cannot read" in capsys.readouterr().err
