"""GMTI feed parser: valid records, each kind of bad record, fuzzed lines."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.tracks.gmti import Detection, ScanEnd, TrackFormatError, parse_line, split_lines

GOOD = {"v": 1, "kind": "detection", "t_s": 12.0, "scan": 12, "id": 17, "lat_deg": 55.8731234, "lon_deg": -4.2871234,
        "ve_m_s": 1.25, "vn_m_s": -0.5, "sigma_m": 5.0, "sigma_v_m_s": 0.5}


def test_detection_and_scan() -> None:
    d = parse_line(json.dumps(GOOD))
    assert isinstance(d, Detection) and d.track_id == 17 and d.lat_deg == 55.8731234
    s = parse_line(b'{"v": 1, "kind": "scan", "t_s": 12.0, "scan": 12, "count": 57}')
    assert isinstance(s, ScanEnd) and s.count == 57


def test_unknown_keys_ignored_and_missing_id_allowed() -> None:
    rec = dict(GOOD, extra="later addition")
    del rec["id"]
    d = parse_line(json.dumps(rec))
    assert d.track_id is None


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"v": 2}, "v: unsupported format version 2"),
        ({"kind": "blip"}, 'kind: unknown record kind "blip"'),
        ({"lat_deg": 95.0}, "lat_deg: 95.0 is outside [-90, 90]"),
        ({"lon_deg": "x"}, 'lon_deg: must be a number, got "x"'),
        ({"id": 0}, "id: 0 is out of range"),
        ({"id": True}, "id: must be a whole number"),
        ({"t_s": None}, "t_s: must be a number"),
        ({"sigma_m": -1}, "sigma_m: -1 is outside"),
    ],
)
def test_bad_fields_are_named(patch: dict, message: str) -> None:
    with pytest.raises(TrackFormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_line(json.dumps({**GOOD, **patch}))


@pytest.mark.parametrize("line", [b"", b"not json", b"[1, 2]", b"\xff\xfe", b'{"v": 1}', b"{" * 5000, b"NaN"])
def test_garbage_lines(line: bytes) -> None:
    with pytest.raises(TrackFormatError):
        parse_line(line)


def test_nan_is_rejected() -> None:
    with pytest.raises(TrackFormatError, match="lat_deg: must be finite"):
        parse_line(json.dumps(GOOD).replace("55.8731234", "NaN"))


def test_split_lines_keeps_valid_neighbours() -> None:
    data = (json.dumps(GOOD) + "\n garbage \n\n" + json.dumps(dict(GOOD, id=18)) + "\n").encode()
    good = []
    for ln in split_lines(data):
        try:
            good.append(parse_line(ln))
        except TrackFormatError:
            pass
    assert [d.track_id for d in good] == [17, 18]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_fuzz_bytes_never_crash(data: bytes) -> None:
    for ln in split_lines(data):
        try:
            rec = parse_line(ln)
        except TrackFormatError:
            continue
        assert isinstance(rec, (Detection, ScanEnd))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=10,
)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(sorted(GOOD)), json_values, max_size=len(GOOD)))
def test_fuzz_records_never_crash(patch: dict) -> None:
    try:
        line = json.dumps({**GOOD, **patch})
    except (ValueError, TypeError):
        return
    try:
        parse_line(line)
    except TrackFormatError:
        pass
