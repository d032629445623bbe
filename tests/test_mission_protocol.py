"""Mission protocol state machines with scripted lost, duplicated and reordered messages.

The vehicle side here is a script (a test double): the real vehicle-side
behaviour is tested against the built-in SITL and third-party clients.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from gcs_planner.mavlink.link import MemoryLink, mavlink2 as M
from gcs_planner.mavlink.mission_protocol import (
    ClearMachine,
    DownloadMachine,
    RetryPolicy,
    UploadMachine,
    WireItem,
    run,
    same_mission,
)

VEHICLE = 1
POLICY = RetryPolicy(timeout_s=1.5, retries=3)


def _items(n: int) -> list[WireItem]:
    return [
        WireItem(seq=i, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                 param1=0, param2=0, param3=0, param4=0, x=558721000 + 100 * i, y=-42882000 - 50 * i, z=100.0)
        for i in range(n)
    ]


class _Vehicle:
    """Scripted vehicle end: encodes real MAVLink frames from system 1."""

    def __init__(self) -> None:
        self.mav = M.MAVLink(None, srcSystem=VEHICLE, srcComponent=1)

    def msg(self, m: M.MAVLink_message) -> M.MAVLink_message:
        # round-trip through bytes so the machine sees exactly what a socket would deliver
        buf = m.pack(self.mav)
        parser = M.MAVLink(None)
        return parser.parse_buffer(buf)[0]

    def request(self, seq: int, legacy: bool = False) -> M.MAVLink_message:
        cls = M.MAVLink_mission_request_message if legacy else M.MAVLink_mission_request_int_message
        return self.msg(cls(255, 190, seq, 0))

    def ack(self, code: int) -> M.MAVLink_message:
        return self.msg(M.MAVLink_mission_ack_message(255, 190, code, 0))


def _types(out: list[M.MAVLink_message]) -> list[str]:
    return [m.get_type() for m in out]


def test_upload_happy_path_with_legacy_requests() -> None:
    v = _Vehicle()
    up = UploadMachine(_items(3), target_system=VEHICLE, policy=POLICY)
    assert _types(up.start(0.0)) == ["MISSION_COUNT"]
    for seq in range(3):
        out = up.on_message(v.request(seq, legacy=True), 0.1 * seq)
        assert _types(out) == ["MISSION_ITEM_INT"] and out[0].seq == seq
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 0.5)
    assert up.done and up.result.ok and up.result.reason == "accepted"


def test_upload_lost_request_resends_then_recovers() -> None:
    v = _Vehicle()
    up = UploadMachine(_items(2), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    assert up.on_tick(1.0) == []
    assert _types(up.on_tick(1.6)) == ["MISSION_COUNT"]  # request lost: count again
    up.on_message(v.request(0), 1.7)
    assert _types(up.on_tick(3.3)) == ["MISSION_ITEM_INT"]  # next request lost: item again
    up.on_message(v.request(1), 3.4)
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 3.5)
    assert up.result.ok and up.result.resends == 2


def test_upload_duplicated_and_out_of_order_requests() -> None:
    v = _Vehicle()
    up = UploadMachine(_items(3), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    assert up.on_message(v.request(1), 0.1)[0].seq == 1
    assert up.on_message(v.request(0), 0.2)[0].seq == 0
    assert up.on_message(v.request(0), 0.3)[0].seq == 0  # duplicate answered again
    assert up.on_message(v.request(7), 0.35) == []  # beyond the count: ignored
    up.on_message(v.request(2), 0.4)
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 0.5)
    assert up.result.ok


def test_upload_error_ack_then_more_requests_is_tolerated() -> None:
    v = _Vehicle()
    up = UploadMachine(_items(2), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    up.on_message(v.request(0), 0.1)
    up.on_message(v.ack(M.MAV_MISSION_INVALID_SEQUENCE), 0.2)  # ArduPilot complains mid-upload...
    assert not up.done
    up.on_message(v.request(1), 0.3)  # ...and goes on requesting
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 0.4)
    assert up.result.ok


@pytest.mark.parametrize(
    "code", [M.MAV_MISSION_ERROR, M.MAV_MISSION_NO_SPACE, M.MAV_MISSION_UNSUPPORTED, M.MAV_MISSION_INVALID_PARAM5_X, M.MAV_MISSION_DENIED]
)
def test_upload_each_nack_code_fails_clearly(code: int) -> None:
    v = _Vehicle()
    up = UploadMachine(_items(2), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    up.on_message(v.ack(code), 0.1)
    assert not up.done
    up.on_tick(1.7)
    assert up.done and not up.result.ok and up.result.ack == code
    assert M.enums["MAV_MISSION_RESULT"][code].name in up.result.reason


def test_upload_timeout_after_retries() -> None:
    up = UploadMachine(_items(1), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    sent = [up.on_tick(1.5 * k + 0.01) for k in range(1, 6)]
    assert [len(s) for s in sent] == [1, 1, 1, 0, 0]
    assert up.done and up.result.reason == "timeout" and up.result.ack is None


def test_messages_from_other_systems_are_ignored() -> None:
    other = M.MAVLink(None, srcSystem=7, srcComponent=1)
    up = UploadMachine(_items(1), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    stray = M.MAVLink(None).parse_buffer(M.MAVLink_mission_request_int_message(255, 190, 0, 0).pack(other))[0]
    assert up.on_message(stray, 0.1) == []


def test_download_with_lost_item_and_legacy_items() -> None:
    v = _Vehicle()
    dl = DownloadMachine(target_system=VEHICLE, policy=POLICY)
    assert _types(dl.start(0.0)) == ["MISSION_REQUEST_LIST"]
    out = dl.on_message(v.msg(M.MAVLink_mission_count_message(255, 190, 2, 0)), 0.1)
    assert _types(out) == ["MISSION_REQUEST_INT"] and out[0].seq == 0
    legacy = M.MAVLink_mission_item_message(255, 190, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1, 0, 0, 0, 0, 55.8721, -4.2882, 100, 0)
    out = dl.on_message(v.msg(legacy), 0.2)
    assert out[0].seq == 1
    assert _types(dl.on_tick(1.8)) == ["MISSION_REQUEST_INT"]  # item 1 lost: asked again
    item1 = M.MAVLink_mission_item_int_message(255, 190, 1, 6, 17, 0, 1, 0, 0, -200, 0, 558722000, -42881000, 100, 0)
    out = dl.on_message(v.msg(item1), 1.9)
    assert _types(out) == ["MISSION_ACK"]
    items = dl.result.items
    assert dl.result.ok and len(items) == 2
    # a legacy item carries float32 degrees: about 1e-5 deg of resolution at this latitude
    assert abs(items[0].x - 558721000) <= 60 and abs(items[0].y - -42882000) <= 60 and items[0].frame == 3
    assert items[1].param3 == -200


def test_same_mission_tolerates_ardupilot_frames_and_home() -> None:
    planned = _items(3)
    back = [WireItem(**{**_asdict(it), "frame": M.MAV_FRAME_GLOBAL_RELATIVE_ALT}) for it in planned]
    back[0] = WireItem(**{**_asdict(planned[0]), "x": 0, "y": 0, "z": 0.0})
    assert same_mission(planned, back, skip_home=True)
    assert not same_mission(planned, back, skip_home=False)
    moved = list(back)
    moved[2] = WireItem(**{**_asdict(back[2]), "x": back[2].x + 50})
    assert not same_mission(planned, moved, skip_home=True)


def _asdict(it: WireItem) -> dict:
    return {f: getattr(it, f) for f in WireItem.__slots__}


@dataclass
class _FakeClock:
    t: float = 0.0

    def __call__(self) -> float:
        self.t += 0.01
        return self.t


def _serve(vehicle: MemoryLink, count_ack: int | None = None) -> None:
    """A minimal scripted vehicle over the memory link: answers one upload."""
    msg = None
    while msg is None:
        msg = vehicle.recv(1.0)
    assert msg.get_type() == "MISSION_COUNT"
    if count_ack is not None:
        vehicle.send(M.MAVLink_mission_ack_message(255, 190, count_ack, 0))
        return
    for seq in range(msg.count):
        vehicle.send(M.MAVLink_mission_request_message(255, 190, seq, 0))
        got = None
        while got is None or got.get_type() != "MISSION_ITEM_INT" or got.seq != seq:
            got = vehicle.recv(1.0)
    vehicle.send(M.MAVLink_mission_ack_message(255, 190, M.MAV_MISSION_ACCEPTED, 0))


def test_run_over_memory_link_with_duplicated_request() -> None:
    import threading

    gcs, vehicle = MemoryLink.pair(b_system=VEHICLE)
    vehicle.inject("duplicate", msg_type="MISSION_REQUEST", count=1)
    t = threading.Thread(target=_serve, args=(vehicle,), daemon=True)
    t.start()
    res = run(UploadMachine(_items(4), target_system=VEHICLE, policy=POLICY), gcs, _FakeClock())
    t.join(5)
    assert res.ok and res.reason == "accepted"


def test_run_over_memory_link_no_space() -> None:
    import threading

    gcs, vehicle = MemoryLink.pair(b_system=VEHICLE)
    t = threading.Thread(target=_serve, args=(vehicle, M.MAV_MISSION_NO_SPACE), daemon=True)
    t.start()
    res = run(UploadMachine(_items(2), target_system=VEHICLE, policy=RetryPolicy(timeout_s=0.2, retries=1)), gcs, _FakeClock())
    t.join(5)
    assert not res.ok and res.ack == M.MAV_MISSION_NO_SPACE and "NO_SPACE" in res.reason


def test_clear() -> None:
    v = _Vehicle()
    c = ClearMachine(target_system=VEHICLE, policy=POLICY)
    assert _types(c.start(0.0)) == ["MISSION_CLEAR_ALL"]
    c.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 0.1)
    assert c.result.ok


def test_upload_lost_final_ack_recovers_by_resending_the_last_item() -> None:
    v = _Vehicle()
    up = UploadMachine(_items(2), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    up.on_message(v.request(0), 0.1)
    up.on_message(v.request(1), 0.2)
    # the vehicle's MISSION_ACK is lost: on timeout the last item goes again...
    again = up.on_tick(1.8)
    assert _types(again) == ["MISSION_ITEM_INT"] and again[0].seq == 1
    # ...and the vehicle, seeing the item again, re-sends its ACK
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 1.9)
    assert up.result.ok and up.result.resends == 1


def test_upload_wrong_sequence_numbers() -> None:
    """A request that skips ahead is answered with what it asks for; the ACK comes only
    when every item was requested at least once."""
    v = _Vehicle()
    up = UploadMachine(_items(3), target_system=VEHICLE, policy=POLICY)
    up.start(0.0)
    assert up.on_message(v.request(2), 0.1)[0].seq == 2
    up.on_message(v.ack(M.MAV_MISSION_ACCEPTED), 0.2)
    assert up.done and not up.result.ok and "never requested" in up.result.reason


def test_download_duplicated_item_is_harmless() -> None:
    v = _Vehicle()
    dl = DownloadMachine(target_system=VEHICLE, policy=POLICY)
    dl.start(0.0)
    dl.on_message(v.msg(M.MAVLink_mission_count_message(255, 190, 2, 0)), 0.1)
    item0 = M.MAVLink_mission_item_int_message(255, 190, 0, 6, 16, 0, 1, 0, 0, 0, 0, 1, 2, 100, 0)
    first = dl.on_message(v.msg(item0), 0.2)
    second = dl.on_message(v.msg(item0), 0.3)  # duplicated on the link
    assert first[0].seq == 1 and second[0].seq == 1
    item1 = M.MAVLink_mission_item_int_message(255, 190, 1, 6, 17, 0, 1, 0, 0, -200, 0, 3, 4, 100, 0)
    assert _types(dl.on_message(v.msg(item1), 0.4)) == ["MISSION_ACK"]
    assert [it.seq for it in dl.result.items] == [0, 1]


def test_download_timeout_gives_a_clear_failure() -> None:
    dl = DownloadMachine(target_system=VEHICLE, policy=RetryPolicy(timeout_s=0.5, retries=2))
    dl.start(0.0)
    resent = [dl.on_tick(0.51 * k) for k in range(1, 5)]
    assert [len(r) for r in resent] == [1, 1, 0, 0]
    assert dl.done and dl.result.reason == "timeout" and not dl.result.ok


# --------------------------------------------------------------------------- adaptive timeout (issue 12)

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from gcs_planner.mavlink.mission_protocol import RttEstimator  # noqa: E402


def test_rtt_estimator_follows_rfc_6298() -> None:
    rtt = RttEstimator()
    assert rtt.rto_s() == 1.5  # no sample yet: the guide's timeout
    rtt.sample(0.4)
    assert (rtt.srtt_s, rtt.rttvar_s) == (0.4, 0.2)
    assert rtt.rto_s() == pytest.approx(1.2)  # 0.4 + 4 * 0.2
    rtt.sample(0.2)
    assert rtt.rttvar_s == pytest.approx(0.75 * 0.2 + 0.25 * 0.2)
    assert rtt.srtt_s == pytest.approx(0.875 * 0.4 + 0.125 * 0.2)
    for _ in range(60):
        rtt.sample(0.02)
    assert rtt.rto_s() == 0.2  # the floor
    rtt.on_timeout()
    assert rtt.rto_s() == pytest.approx(0.4)  # the floored RTO doubled
    for _ in range(5):
        rtt.on_timeout()
    assert rtt.rto_s() == 1.5  # capped
    rtt.ambiguous(0.01)  # an answer right after the last copy: the earlier ones were lost
    assert rtt.backoff == 0 and rtt.rto_s() == 0.2
    rtt.on_timeout()
    rtt.on_timeout()
    rtt.ambiguous(0.9)  # an answer long after the last copy: the round trip may have grown, keep backing off
    assert rtt.backoff == 2
    rtt.sample(0.03)
    assert rtt.backoff == 0


def test_rtt_estimator_keeps_backing_off_when_every_answer_is_ambiguous() -> None:
    """A round trip that grew beyond the RTO (Karn's problem) still gets measured."""
    rtt = RttEstimator()
    for _ in range(20):
        rtt.sample(0.02)
    for _ in range(20):  # every exchange resent once, answered at once after the resend
        rtt.on_timeout()
        rtt.ambiguous(0.0)
    assert rtt.backoff > 0 and rtt.rto_s() > 0.2


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.tuples(st.just("sample"), st.one_of(st.floats(min_value=0, max_value=100), st.sampled_from([float("nan"), float("inf"), -1.0]))),
                          st.tuples(st.just("timeout"), st.just(0.0)),
                          st.tuples(st.just("ambiguous"), st.floats(min_value=0, max_value=100))), max_size=60))
def test_rto_always_within_the_floor_and_the_cap(events) -> None:
    rtt = RttEstimator()
    for kind, value in events:
        if kind == "sample":
            rtt.sample(value)
        elif kind == "timeout":
            rtt.on_timeout()
        else:
            rtt.ambiguous(value)
        assert 0.2 <= rtt.rto_s() <= 1.5
        assert 0.2 <= rtt.rto_s(min_s=0.2, max_s=1.5) <= 1.5



def _drive_upload(n_items: int, *, rtt_s: float, rtt: RttEstimator, policy: RetryPolicy = RetryPolicy()) -> UploadMachine:
    """Answer every message after ``rtt_s`` (perfect link): a scripted vehicle on a fake clock."""
    v = _Vehicle()
    up = UploadMachine(_items(n_items), target_system=VEHICLE, policy=policy, rtt=rtt)
    t = 0.0
    inflight: list[tuple[float, M.MAVLink_message]] = []
    expected = 0

    def vehicle_reply(out: list[M.MAVLink_message], now: float) -> None:
        nonlocal expected
        for m in out:
            if m.get_type() == "MISSION_COUNT":
                inflight.append((now + rtt_s, v.request(0)))
            elif m.get_type() == "MISSION_ITEM_INT":
                if m.seq == expected:
                    expected += 1
                    inflight.append((now + rtt_s, v.request(expected) if expected < n_items else v.ack(M.MAV_MISSION_ACCEPTED)))
                # duplicates of items already received are ignored, as ArduPilot does

    vehicle_reply(up.start(t), t)
    while not up.done and t < 120.0:
        t = round(t + 0.01, 6)
        for due, msg in [x for x in inflight if x[0] <= t]:
            inflight.remove((due, msg))
            vehicle_reply(up.on_message(msg, t), t)
        vehicle_reply(up.on_tick(t), t)
    return up


def test_adaptive_upload_on_a_fast_link_learns_the_round_trip_without_resends() -> None:
    rtt = RttEstimator()
    up = _drive_upload(10, rtt_s=0.05, rtt=rtt)
    assert up.result.ok and up.result.resends == 0
    assert rtt.samples == 11 and rtt.srtt_s == pytest.approx(0.05, abs=0.011) and rtt.rto_s() == 0.2


def test_adaptive_upload_on_a_1_s_round_trip_makes_no_spurious_resends() -> None:
    rtt = RttEstimator()
    up = _drive_upload(10, rtt_s=1.0, rtt=rtt)
    assert up.result.ok and up.result.resends == 0
    assert 1.0 < rtt.rto_s() <= 1.5


def test_adaptive_timeout_resends_sooner_and_keeps_the_guides_patience() -> None:
    rtt = RttEstimator()
    for _ in range(20):
        rtt.sample(0.03)
    up = UploadMachine(_items(2), target_system=VEHICLE, rtt=rtt)  # the default policy: adaptive, 1.5 s x 5
    up.start(0.0)
    assert up.next_deadline_s == pytest.approx(0.2)  # not the guide's 1.5 s
    t = 0.0
    sends = []
    while not up.done:
        t = round(t + 0.01, 6)
        if up.on_tick(t):
            sends.append(t)
    assert up.result.reason == "timeout"
    assert t == pytest.approx(9.0, abs=0.02)  # (5 + 1) x 1.5 s of silence, as with the fixed policy
    assert sends[0] == pytest.approx(0.2, abs=0.011) and len(sends) >= 6


def test_fixed_policy_keeps_the_guides_timing() -> None:
    up = UploadMachine(_items(2), target_system=VEHICLE, policy=RetryPolicy(timeout_s=1.5, retries=5, adaptive=False))
    up.start(0.0)
    rtt_before = up.rtt.samples
    assert up.next_deadline_s == 1.5
    resent = [t for t in (1.5 * k + 0.001 for k in range(1, 8)) if up.on_tick(t)]
    assert len(resent) == 5 and up.done and up.result.reason == "timeout" and up.rtt.samples == rtt_before
