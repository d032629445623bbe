"""STANAG 4607 codec: a packet assembled by hand from the spec, round trips, robustness, fuzz."""

from __future__ import annotations

import datetime as dt
import struct

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from gcs_planner.geo import geodetic_to_enu
from gcs_planner.model import Origin
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.stanag4607 import (
    MissionSegment,
    PacketHeader,
    Stanag4607Decoder,
    Stanag4607Error,
    decode_packet,
    encode_dwell_packets,
    encode_packet,
    scan_stream,
)

ORIGIN = Origin(lat_deg=55.5, lon_deg=-4.25, alt_m=0.0)
DATE = dt.date(2026, 3, 14)


def _sa32(deg: float) -> bytes:  # spec: signed binary angle, LSB 180/2^32 degrees
    return struct.pack(">i", round(deg * 2**32 / 180.0))


def _ba32(deg: float) -> bytes:  # spec: unsigned binary angle, LSB 360/2^32 degrees
    return struct.pack(">I", round((deg % 360.0) * 2**32 / 360.0))


def _hand_packet() -> bytes:
    """A packet written out field by field from AEDP-7 Ed. 3, tables 2-1, 2-3, 2-4."""
    mission = (b"PLAN-A      " + b"FLIGHT-7    " + bytes([255]) + b"CONFIG    "
               + struct.pack(">H", 2026) + bytes([3, 14]))  # M1-M7
    assert len(mission) == 39
    # D1: D2-D9 (byte 7 all set), D24 D25 (byte 5 bits 1, 0), D26 D27 D32.2 (byte 4 bits 7, 6, 0),
    # D32.3 D32.7 (byte 3 bits 7, 3), D32.12 D32.13 D32.15 (byte 2 bits 6, 5, 3); spare bytes 1, 0 clear
    mask = bytes([0xFF, 0x00, 0x03, 0xC1, 0x88, 0x68, 0x00, 0x00])
    dwell = (
        mask
        + struct.pack(">H", 7)  # D2 revisit index
        + struct.pack(">H", 0)  # D3 dwell index
        + bytes([1])  # D4 last dwell of revisit
        + struct.pack(">H", 2)  # D5 target report count
        + struct.pack(">I", 3_723_456)  # D6 dwell time, ms after midnight: 01:02:03.456
        + _sa32(55.5) + _ba32(-4.55)  # D7, D8 sensor position
        + struct.pack(">i", 800_000)  # D9 sensor altitude, cm
        + _sa32(55.501) + _ba32(-4.25)  # D24, D25 dwell area centre
        + struct.pack(">H", 5 * 128)  # D26 range half extent, 1/128 km
        + struct.pack(">H", round(10.0 * 65536 / 360.0))  # D27 dwell angle half extent, BA16
    )
    targets = b""
    for lat, lon, vlos_cm_s in ((55.501, -4.25, -250), (55.498, -4.247, 1234)):
        targets += (_sa32(lat) + _ba32(lon)  # D32.2, D32.3
                    + struct.pack(">h", vlos_cm_s)  # D32.7 line-of-sight velocity, cm/s
                    + struct.pack(">H", 1500)  # D32.12 slant range uncertainty, cm
                    + struct.pack(">H", 300)  # D32.13 cross range uncertainty, dm
                    + struct.pack(">H", 50))  # D32.15 radial velocity uncertainty, cm/s
    segments = bytes([1]) + struct.pack(">I", 5 + len(mission)) + mission
    segments += bytes([2]) + struct.pack(">I", 5 + len(dwell) + len(targets)) + dwell + targets
    size = 32 + len(segments)
    header = (b"30" + struct.pack(">I", size) + b"XN" + bytes([5]) + b"XN" + struct.pack(">H", 0) + bytes([129])
              + b"TESTPLAT  " + struct.pack(">I", 11) + struct.pack(">I", 22))
    assert len(header) == 32
    return header + segments


def test_hand_assembled_packet_decodes_field_by_field() -> None:
    raw = _hand_packet()
    pkt = decode_packet(raw)
    assert not hasattr(pkt, "reason"), pkt
    h = pkt.header
    assert (h.version_id, h.nationality, h.classification, h.exercise, h.platform_id, h.mission_id, h.job_id) == (
        "30", "XN", 5, 129, "TESTPLAT", 11, 22)
    assert pkt.missions[0].reference_date == DATE and pkt.missions[0].mission_plan == "PLAN-A"
    seg = pkt.dwells[0]
    assert (seg.revisit_index, seg.dwell_index, seg.last_dwell, seg.dwell_time_ms) == (7, 0, True, 3_723_456)
    assert seg.sensor_lat_deg == pytest.approx(55.5, abs=1e-7)
    assert seg.sensor_lon_deg == pytest.approx(-4.55, abs=1e-7)
    assert seg.sensor_alt_m == 8000.0
    assert seg.range_half_extent_km == 5.0
    assert seg.angle_half_extent_deg == pytest.approx(10.0, abs=0.01)
    np.testing.assert_allclose(seg.target_lat_deg, [55.501, 55.498], atol=1e-7)
    np.testing.assert_allclose(seg.target_lon_deg, [-4.25, -4.247], atol=1e-7)
    np.testing.assert_allclose(seg.range_rate_m_s, [-2.5, 12.34])
    np.testing.assert_allclose(seg.slant_sigma_m, [15.0, 15.0])
    np.testing.assert_allclose(seg.cross_sigma_m, [30.0, 30.0])
    np.testing.assert_allclose(seg.range_rate_sigma_m_s, [0.5, 0.5])

    dec = Stanag4607Decoder(ORIGIN)
    (dwell,) = dec.feed(raw)
    assert dwell.t_s == pytest.approx(3723.456)
    e, n, _ = geodetic_to_enu([55.501, 55.498], [-4.25, -4.247], [0.0, 0.0], lat0_deg=55.5, lon0_deg=-4.25, alt0_m=0.0)
    np.testing.assert_allclose(dwell.positions_m, np.column_stack([e, n]), atol=0.02)
    se, sn, su = geodetic_to_enu(55.5, -4.55, 8000.0, lat0_deg=55.5, lon0_deg=-4.25, alt0_m=0.0)
    np.testing.assert_allclose(dwell.sensor_m, [se, sn, su], atol=0.02)
    assert np.all(dwell.track_ids == 0) and np.all(np.isnan(dwell.velocities_m_s))
    # the covariance: 15 m slant range along the ground line of sight (over cos grazing), 30 m across it
    for i in range(2):
        d = dwell.positions_m[i] - dwell.sensor_m[:2]
        g = np.linalg.norm(d)
        u = d / g
        cos_graze = g / np.hypot(g, dwell.sensor_m[2])
        np.testing.assert_allclose(dwell.position_cov_m2[i] @ u, (15.0 / cos_graze) ** 2 * u, rtol=1e-6)
        v = np.array([-u[1], u[0]])
        np.testing.assert_allclose(dwell.position_cov_m2[i] @ v, 30.0**2 * v, rtol=1e-6)
    assert dec.stats.bad == 0 and dec.stats.dwells == 1 and dec.stats.targets == 2


def _aligned_cov(pos: np.ndarray, sensor: np.ndarray, sg: np.ndarray, sc: np.ndarray) -> np.ndarray:
    d = pos - sensor[:2]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    v = np.column_stack([-u[:, 1], u[:, 0]])
    return (sg**2)[:, None, None] * np.einsum("ki,kj->kij", u, u) + (sc**2)[:, None, None] * np.einsum("ki,kj->kij", v, v)


def _dwell(k: int, t_s: float = 12.5, seed: int = 0, sensor=(-20_000.0, 500.0, 8_000.0)) -> Dwell:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-3000, 3000, (k, 2))
    s = np.array(sensor)
    return Dwell(t_s=t_s, positions_m=pos, position_cov_m2=_aligned_cov(pos, s, rng.uniform(2, 50, k), rng.uniform(5, 200, k)),
                 sensor_m=s, range_rate_m_s=rng.normal(0, 8, k), range_rate_sigma_m_s=rng.uniform(0.1, 2, k))


def _packets(d: Dwell, **kw) -> list[bytes]:
    return encode_dwell_packets(d, ORIGIN, header=PacketHeader(), mission=MissionSegment(reference_date=DATE), **kw)


def _assert_same(got: Dwell, want: Dwell) -> None:
    assert got.t_s == pytest.approx(want.t_s, abs=5e-4)
    np.testing.assert_allclose(got.positions_m, want.positions_m, atol=0.01)  # SA32/BA32: ~5 mm
    np.testing.assert_allclose(got.sensor_m, want.sensor_m, atol=0.01)  # altitude in cm
    np.testing.assert_allclose(got.range_rate_m_s, want.range_rate_m_s, atol=0.005 + 1e-9)  # cm/s
    np.testing.assert_allclose(got.range_rate_sigma_m_s, want.range_rate_sigma_m_s, atol=0.005 + 1e-9)
    # the uncertainties along (slant cm / cos grazing) and across (dm) the line of sight
    d = want.positions_m - want.sensor_m[:2]
    g = np.linalg.norm(d, axis=1)
    u = d / g[:, None]
    v = np.column_stack([-u[:, 1], u[:, 0]])
    h = want.sensor_m[2]
    cos_graze = g / np.hypot(g, h)
    # along: the slant uncertainty's cm over cos(grazing), and that cosine moved by the positions' ~5 mm
    # (d cos / dg = h^2 / (g^2 + h^2)^1.5: near the radar a large uncertainty moves by a few mm)
    rel_along = 0.01 * h**2 / (g * (g**2 + h**2)) + 1e-6
    for a, tol, rel in ((u, 0.005 / cos_graze + 1e-6, rel_along), (v, 0.05 + 1e-6, 1e-6)):
        s_got = np.sqrt(np.einsum("ki,kij,kj->k", a, got.position_cov_m2, a))
        s_want = np.sqrt(np.einsum("ki,kij,kj->k", a, want.position_cov_m2, a))
        assert np.all(np.abs(s_got - s_want) <= tol + rel * s_want)


@settings(max_examples=60, deadline=None)
@given(
    k=st.integers(0, 40),
    t_s=st.floats(0.0, 40 * 86_400.0),
    seed=st.integers(0, 2**32 - 1),
    sx=st.floats(-80_000, 80_000), sy=st.floats(-80_000, 80_000), sz=st.floats(500.0, 20_000.0),
)
@example(k=6, t_s=0.0, seed=8388608, sx=0.0, sy=4.0, sz=500.0)  # found in CI: large uncertainties near the radar
def test_round_trip_within_wire_precision(k: int, t_s: float, seed: int, sx: float, sy: float, sz: float) -> None:
    rng = np.random.default_rng(seed)
    sensor = np.array([sx, sy, sz])
    pos = rng.uniform(-5000, 5000, (k, 2))
    pos = pos[np.linalg.norm(pos - sensor[:2], axis=1) > 100.0]  # not right under the radar (grazing ~90 deg)
    k = len(pos)
    want = Dwell(t_s=t_s, positions_m=pos, position_cov_m2=_aligned_cov(pos, sensor, rng.uniform(0.5, 300, k), rng.uniform(1, 3000, k)),
                 sensor_m=sensor, range_rate_m_s=rng.uniform(-300, 300, k), range_rate_sigma_m_s=rng.uniform(0.01, 100, k))
    (packet,) = _packets(want)
    dec = Stanag4607Decoder(ORIGIN)
    (got,) = dec.feed(packet)
    assert dec.stats.bad == 0
    _assert_same(got, want)


def test_fields_not_reported_stay_nan_and_large_dwells_split() -> None:
    d = Dwell(t_s=1.0, positions_m=[[10.0, 20.0]], position_cov_m2=None, sensor_m=[-20_000.0, 0.0, 8000.0])
    (got,) = Stanag4607Decoder(ORIGIN).feed(_packets(d)[0])
    assert np.isnan(got.range_rate_m_s).all() and np.isnan(got.position_cov_m2).all()
    big = _dwell(5000)
    packets = _packets(big, max_packet_bytes=20_000)
    assert len(packets) > 1 and all(len(p) <= 20_000 for p in packets)
    dec = Stanag4607Decoder(ORIGIN)
    parts = dec.feed(b"".join(packets))
    assert sum(len(p) for p in parts) == 5000
    np.testing.assert_allclose(np.vstack([p.positions_m for p in parts]), big.positions_m, atol=0.01)


def test_encoder_refuses_what_the_wire_cannot_say() -> None:
    d = Dwell(t_s=1.0, positions_m=[[0.0, 0.0]], position_cov_m2=None)  # sensor unknown
    with pytest.raises(Stanag4607Error, match="sensor"):
        _packets(d)
    with pytest.raises(Stanag4607Error, match="platform_id"):
        encode_packet(PacketHeader(platform_id="MUCH-TOO-LONG-ID"), [])
    with pytest.raises(Stanag4607Error, match="dwell time"):
        _packets(_dwell(1, t_s=-5.0))


def _segments(raw: bytes) -> list[tuple[int, int]]:
    out, off = [], 32
    while off < len(raw):
        t, n = struct.unpack_from(">BI", raw, off)
        out.append((off, n))
        off += n
    return out


def test_bad_segments_are_skipped_by_their_length_and_counted() -> None:
    good = _packets(_dwell(3))[0]
    (m_off, m_len), (d_off, d_len) = _segments(good)
    mission, dwell = good[m_off:m_off + m_len], good[d_off:d_off + d_len]
    unknown = bytes([77]) + struct.pack(">I", 9) + b"junk"
    bad_mask = bytearray(dwell)
    bad_mask[5] &= 0x7F  # clear D2 (a mandatory field)
    spare = bytearray(dwell)
    spare[12] |= 0x01  # a spare bit
    bad_count = bytearray(dwell)
    bad_count[5 + 8 + 6] += 1  # D5's low byte: one target report more than the segment holds
    far = bytearray(dwell)
    far[5 + 8 + 19] ^= 0x40  # D9's high byte: the sensor ~10,000 km up
    body = b"".join([mission, unknown, bytes(bad_mask), bytes(spare), bytes(bad_count), bytes(far), dwell])
    raw = good[:2] + struct.pack(">I", 32 + len(body)) + good[6:32] + body
    dec = Stanag4607Decoder(ORIGIN)
    dwells = dec.feed(raw)
    assert len(dwells) == 1  # the last, intact dwell segment
    p = dec.stats.problems
    assert p["unknown segment type 77"] == 1
    assert p["dwell existence mask: a mandatory field (D2-D9, D24-D27) is missing"] == 1
    assert p["dwell existence mask: spare bits set"] == 1
    assert p["dwell segment: size does not match its existence mask and target count"] == 1
    assert p["dwell: absurd sensor altitude"] == 1
    assert dec.stats.bad == 5 and sum(p.values()) == dec.stats.bad


def test_absurd_target_locations_drop_only_those_reports() -> None:
    d = _dwell(4)
    raw = bytearray(_packets(d)[0])
    (_, _), (d_off, d_len) = _segments(bytes(raw))
    n_rep = 2 + 8 + 2 + 4 + 2  # index, location, vlos, slant + cross, radial
    first = d_off + d_len - 4 * n_rep
    raw[first + 2] ^= 0x20  # report 0's latitude, most significant byte: ~22 degrees off
    dec = Stanag4607Decoder(ORIGIN)
    (got,) = dec.feed(bytes(raw))
    assert len(got) == 3 and dec.stats.problems["target report: absurd location"] == 1
    np.testing.assert_allclose(got.positions_m, d.positions_m[1:], atol=0.01)


def test_scan_stream_resynchronises_and_waits_for_the_rest() -> None:
    a, b = _packets(_dwell(2, seed=1))[0], _packets(_dwell(3, seed=2))[0]
    buf = b"\x00junk" + a[:40] + a + a[:-3] + b + b[:10]
    scan = scan_stream(buf, final=True)
    assert [off for off, _ in scan.packets] == [5 + 40, 5 + 40 + len(a) + len(a) - 3]
    assert sum(p.nbytes for p in scan.problems) + len(a) + len(b) == len(buf)
    partial = scan_stream(a + b[:50], final=False)
    assert len(partial.packets) == 1 and partial.consumed == len(a) and not partial.problems


def test_stream_chunks_decode_like_one_buffer() -> None:
    packets = [_packets(_dwell(k, t_s=float(k), seed=k))[0] for k in range(1, 6)]
    buf = packets[0] + b"garbage" + b"".join(packets[1:])
    dec = Stanag4607Decoder(ORIGIN)
    got = []
    for i in range(0, len(buf), 13):
        got += dec.feed(buf[i:i + 13], stream="peer", final=False)
    got += dec.feed(b"", stream="peer", final=True)
    assert [d.t_s for d in got] == [1.0, 2.0, 3.0, 4.0, 5.0]
    s = dec.stats
    assert s.bytes_in == s.bytes_packets + s.bytes_skipped + s.bytes_pending and s.bytes_pending == 0


def _mutate(rng: np.random.Generator, good: bytes, others: list[bytes]) -> bytes:
    kind = rng.integers(6)
    b = bytearray(good)
    if kind == 0:  # bit flips
        for i in rng.integers(0, len(b) * 8, rng.integers(1, 9)):
            b[i // 8] ^= 1 << (i % 8)
    elif kind == 1:  # truncation
        b = b[: rng.integers(0, len(b))]
    elif kind == 2:  # a length field changed: the packet's or a segment's
        segs = _segments(good)
        off = 2 if rng.random() < 0.5 else segs[rng.integers(len(segs))][0] + 1
        old = int.from_bytes(b[off:off + 4], "big")
        new = int(rng.integers(0, 2**32)) if rng.random() < 0.3 else max(0, old + int(rng.integers(-40, 41)))
        b[off:off + 4] = new.to_bytes(4, "big")
    elif kind == 3:  # junk
        b = bytearray(rng.integers(0, 256, rng.integers(1, 400), dtype=np.uint8).tobytes())
    elif kind == 4:  # a valid packet spliced into this one
        cut = rng.integers(0, len(b))
        b = b[:cut] + others[rng.integers(len(others))] + b[cut:]
    else:  # junk over a stretch of the packet (segment types, masks, counts)
        at = rng.integers(0, len(b))
        n = rng.integers(1, 12)
        b[at:at + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    return bytes(b)


def _fuzz(n: int, seed: int) -> Stanag4607Decoder:
    rng = np.random.default_rng(seed)
    goods = [_packets(_dwell(k, t_s=100.0 + k, seed=k))[0] for k in range(0, 6)]
    dec = Stanag4607Decoder(ORIGIN)
    for _ in range(n):
        before, after = goods[rng.integers(len(goods))], goods[rng.integers(len(goods))]
        bad = _mutate(rng, goods[rng.integers(len(goods))], goods)
        out = dec.feed(before + bad + after)  # a datagram, or a stretch of a file
        assert len(out) >= 2
        assert out[0].t_s == pytest.approx(100.0 + goods.index(before))
        assert out[-1].t_s == pytest.approx(100.0 + goods.index(after))
        s = dec.stats
        assert s.bytes_in == s.bytes_packets + s.bytes_skipped + s.bytes_pending
        assert sum(s.problems.values()) == s.bad
    return dec


def test_fuzz_quick() -> None:
    dec = _fuzz(300, seed=7)
    assert dec.stats.bad > 50


@pytest.mark.slow
def test_fuzz_4000_mutated_packets() -> None:
    dec = _fuzz(4_000, seed=20_260_314)
    p = dec.stats.problems
    for reason in ("not a packet header", "truncated packet", "segment sizes do not add up to the packet size"):
        assert p[reason] > 0, reason
    assert any(r.startswith("unknown segment type") for r in p)
    assert any(r.startswith("dwell existence mask") for r in p)
    assert dec.stats.dwells >= 8_000
