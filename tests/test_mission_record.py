"""The record of uploaded missions (gcs_planner.app.mission_record) and the round-trip matcher.

The matcher is :func:`gcs_planner.mavlink.mission_protocol.same_mission` (the
same comparison verifies every upload): a mission round-tripped through what
ArduPlane 4.8 and PX4 1.16 SITL were seen to do to it matches; any change an
operator could make to an item does not.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.app.mission_record import MissionRecord, default_record_path
from gcs_planner.config.loader import load_config
from gcs_planner.errors import ConfigError
from gcs_planner.mav_enums import INT_FRAME_OF
from gcs_planner.mavlink.mission_protocol import WireItem, same_mission
from gcs_planner.model import MissionItem

F_GLOBAL, F_MISSION, F_REL, F_INT, F_REL_INT = 0, 2, 3, 5, 6
FLOAT_OF = {i: f for f, i in INT_FRAME_OF.items()}
ROOT = Path(__file__).resolve().parents[1]


def _f32(v: float) -> float:
    return float(np.float32(v))


def _ardupilot(it: MissionItem) -> WireItem:
    """What ArduPlane 4.8 SITL sent back for an item (measured, README "Mission record")."""
    glob = it.frame in FLOAT_OF
    return WireItem(
        seq=it.seq, frame=FLOAT_OF.get(it.frame, F_GLOBAL),  # 6 -> 3, 5 -> 0; a frame-less command: 0
        command=it.command, current=0, autocontinue=it.autocontinue,
        param1=_f32(it.param1), param2=_f32(it.param2), param3=_f32(it.param3), param4=_f32(it.param4),
        x=it.x if glob else int(np.float32(it.x)), y=it.y if glob else int(np.float32(it.y)),
        z=_f32(math.trunc(float(np.float32(it.z) * np.float32(100.0))) / 100.0),  # whole centimetres, truncated
    )


def _px4(it: MissionItem) -> WireItem:
    """What PX4 1.16 SITL sent back: float32 params, x/y of MAV_FRAME_MISSION as float params 5/6."""
    glob = it.frame in FLOAT_OF
    return WireItem(
        seq=it.seq, frame=it.frame, command=it.command, current=int(it.seq == 0), autocontinue=it.autocontinue,
        param1=_f32(it.param1), param2=_f32(it.param2), param3=_f32(it.param3), param4=_f32(it.param4),
        x=it.x if glob else int(np.float32(it.x)), y=it.y if glob else int(np.float32(it.y)), z=_f32(it.z),
    )


_lat = st.integers(-900_000_000, 900_000_000)
_lon = st.integers(-1_800_000_000, 1_800_000_000)
_param = st.one_of(st.integers(-500, 500).map(float), st.floats(-1e4, 1e4, allow_nan=False, width=32))
_nav = st.builds(
    lambda frame, command, p, x, y, z: MissionItem(seq=0, frame=frame, command=command, param1=p[0], param2=p[1], param3=p[2],
                                                   param4=p[3], x=x, y=y, z=z),
    st.sampled_from([F_REL_INT, F_INT]), st.sampled_from([16, 17, 21, 22, 189]), st.tuples(_param, _param, _param, _param),
    _lat, _lon, st.floats(-100, 9000, allow_nan=False),
)
_do = st.builds(  # a command without a position: DO_CHANGE_SPEED, DO_LAND_START in MAV_FRAME_MISSION
    lambda command, p, x, y: MissionItem(seq=0, frame=F_MISSION, command=command, param1=p[0], param2=p[1], x=x, y=y),
    st.sampled_from([178, 189]), st.tuples(_param, _param), _lat, _lon,
)
_missions = st.lists(st.one_of(_nav, _do), min_size=1, max_size=12).map(
    lambda items: tuple(replace(it, seq=i) for i, it in enumerate(
        [MissionItem(seq=0, frame=F_GLOBAL, command=16, x=-353632610, y=1491652300, z=584.0), *items])))


def _changes(it: MissionItem) -> list[MissionItem]:
    """Every way an operator could change one item that must not pass for the same mission."""
    rel_abs = F_INT if it.frame == F_REL_INT else F_REL_INT
    out = [replace(it, command=it.command + 1 if it.command != 16 else 17),
           replace(it, autocontinue=1 - it.autocontinue),
           replace(it, x=it.x + (2 if it.frame in FLOAT_OF else 2 + abs(it.x) // 2**20)),
           replace(it, y=it.y - (2 if it.frame in FLOAT_OF else 2 + abs(it.y) // 2**20)),
           replace(it, param1=it.param1 + 1.0 + 0.01 * abs(it.param1)),
           replace(it, param2=-it.param2 if abs(it.param2) > 0.01 else it.param2 + 5.0)]
    if it.frame in FLOAT_OF:
        out += [replace(it, z=it.z + 0.05 + 1e-6 * abs(it.z)), replace(it, frame=rel_abs),
                replace(it, param3=-it.param3 if abs(it.param3) > 0.01 else it.param3 + 150.0)]
    return out


@settings(max_examples=150, deadline=None)
@given(_missions, st.integers(0, 10**6), st.sampled_from(["ardupilot", "px4"]))
def test_an_uploaded_mission_matches_its_round_trip_and_a_changed_item_does_not(items, pick: int, flavour: str) -> None:
    if flavour == "px4":
        items = tuple(replace(it, seq=i) for i, it in enumerate(items[1:]))  # no home item
        if not items:
            return
        back = [_px4(it) for it in items]
    else:
        back = [_ardupilot(it) for it in items]
        back[0] = replace(back[0], x=back[0].x + 12345, y=back[0].y - 999, z=601.3)  # home: the aircraft's own
    skip_home = flavour == "ardupilot"
    assert same_mission(items, back, skip_home=skip_home)
    first = 1 if skip_home else 0
    if len(items) == first:
        return
    k = first + pick % (len(items) - first)
    for changed in _changes(items[k]):
        onboard = list(back)
        onboard[k] = (_px4 if flavour == "px4" else _ardupilot)(changed)
        assert not same_mission(items, onboard, skip_home=skip_home), (items[k], changed)
    assert not same_mission(items, back[:-1], skip_home=skip_home)  # an item fewer
    assert not same_mission(items, [*back, back[-1]], skip_home=skip_home)  # one more


def test_measured_round_trips_match() -> None:
    """Items and the downloads that ArduPlane 4.8 and PX4 1.16 SITL gave for them (by hand, in scratch)."""
    up = [MissionItem(seq=0, frame=6, command=22, param1=12.5, x=-353631376, y=1491651523, z=60.37),
          MissionItem(seq=1, frame=5, command=16, x=-353602610, y=1491664645, z=664.123),
          MissionItem(seq=2, frame=2, command=178, param1=1.0, param2=17.3, param3=-1.0),
          MissionItem(seq=3, frame=6, command=17, param3=-150.0, x=-353578610, y=1491652300, z=100.0),
          MissionItem(seq=4, frame=2, command=189, x=473977417, y=85376475)]
    ardupilot = [WireItem(seq=0, frame=3, command=22, current=0, autocontinue=1, param1=12.0, param2=0, param3=0, param4=0,
                          x=-353631376, y=1491651523, z=60.369998931884766),
                 WireItem(seq=1, frame=0, command=16, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0,
                          x=-353602610, y=1491664645, z=664.1199951171875),
                 WireItem(seq=2, frame=0, command=178, current=0, autocontinue=1, param1=1.0, param2=17.299999237060547,
                          param3=-1.0, param4=0, x=0, y=0, z=0.0),
                 WireItem(seq=3, frame=3, command=17, current=0, autocontinue=1, param1=0, param2=0, param3=-150.0, param4=0,
                          x=-353578610, y=1491652300, z=100.0),
                 WireItem(seq=4, frame=0, command=189, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0,
                          x=473977417, y=85376475, z=0.0)]
    assert same_mission(up[1:], ardupilot[1:], skip_home=False)
    assert not same_mission(up, ardupilot, skip_home=False)  # ArduPlane keeps a whole-degree takeoff pitch: 12.5 -> 12
    px4_land_start = WireItem(seq=4, frame=2, command=189, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0,
                              x=473977408, y=85376472, z=0.0)
    assert same_mission(up[4:], [px4_land_start], skip_home=False)


# ---------------------------------------------------------------------------- the file


def _mission(dx: int = 0) -> tuple[MissionItem, ...]:
    return (MissionItem(seq=0, frame=0, command=16, x=-353632610, y=1491652300, z=584.0),
            MissionItem(seq=1, frame=6, command=22, param1=15.0, x=-353632610, y=1491652300, z=100.0),
            MissionItem(seq=2, frame=6, command=17, param3=-150.0, x=-353578610 + dx, y=1491652300, z=100.0))


def _download(items: tuple[MissionItem, ...]) -> list[WireItem]:
    return [_ardupilot(it) for it in items]


def test_record_survives_a_restart_and_matches_item_by_item(tmp_path: Path) -> None:
    path = tmp_path / "state" / "missions.json"
    a = MissionRecord(path, wallclock=lambda: 1.7e9)
    a.sent(1, _mission(), flavour="ardupilot")
    assert [m.state for m in MissionRecord(path).missions(1)] == ["sent"]  # on disk before the first item goes out
    a.verified(1, _mission(), flavour="ardupilot")
    b = MissionRecord(path)  # a restarted ground station
    [m] = b.missions(1)
    assert m.state == "verified" and m.items == _mission() and m.uploaded_utc == "2023-11-14T22:13:20Z"
    assert b.match(1, _download(_mission()), skip_home=True) is not None
    assert b.match(1, _download(_mission(dx=2)), skip_home=True) is None  # 2e-7 deg away: another mission
    assert b.match(2, _download(_mission()), skip_home=True) is None  # another aircraft
    assert not list(path.parent.glob(".missions.json.*"))  # no temporary file left behind


def test_an_upload_in_progress_is_kept_beside_the_verified_mission(tmp_path: Path) -> None:
    path = tmp_path / "missions.json"
    r = MissionRecord(path)
    r.verified(3, _mission(), flavour="ardupilot")
    r.sent(3, _mission(dx=500), flavour="ardupilot")
    r.sent(3, _mission(dx=900), flavour="ardupilot")  # the previous one failed: only the verified one stays beside it
    again = MissionRecord(path)
    assert [m.state for m in again.missions(3)] == ["verified", "sent"]
    for dx in (0, 900):
        assert again.match(3, _download(_mission(dx=dx)), skip_home=True) is not None
    assert again.match(3, _download(_mission(dx=500)), skip_home=True) is None


def test_a_batch_of_updates_is_written_once_at_its_end(tmp_path: Path) -> None:
    path = tmp_path / "missions.json"
    r = MissionRecord(path)
    r.verified(1, _mission(), flavour="ardupilot")
    with r.batch():  # a plan's uploads to ten aircraft: one write
        for sysid in (1, 2, 3):
            r.sent(sysid, _mission(dx=sysid), flavour="ardupilot")
        with r.batch():  # nested: the outer one writes
            r.sent(4, _mission(dx=4), flavour="px4")
        assert [m.state for m in MissionRecord(path).missions(1)] == ["verified"] and not MissionRecord(path).missions(2)
    again = MissionRecord(path)
    assert sorted(again.aircraft) == [1, 2, 3, 4]
    assert [m.state for m in again.missions(1)] == ["verified", "sent"] and again.missions(4)[0].flavour == "px4"
    assert not list(tmp_path.glob(".missions.json.*"))


def test_two_ground_stations_keep_each_others_aircraft(tmp_path: Path) -> None:
    path = tmp_path / "missions.json"
    one, two = MissionRecord(path), MissionRecord(path)
    one.verified(1, _mission(), flavour="ardupilot")
    two.verified(2, _mission(dx=7), flavour="px4")
    both = MissionRecord(path)
    assert sorted(both.aircraft) == [1, 2] and both.missions(2)[0].flavour == "px4"


@pytest.mark.parametrize("text, problem", [
    ("{not json", "is not JSON"),
    ("[]", "is not a mission record"),
    (json.dumps({"format": "gcs-planner mission record", "version": 9, "aircraft": {}}), "version 9"),
    (json.dumps({"format": "gcs-planner mission record", "version": 1, "aircraft": {"1": [{"state": "verified"}]}}),
     "aircraft 1 mission 0"),
    (json.dumps({"format": "gcs-planner mission record", "version": 1, "aircraft": {"1": [
        {"state": "sent", "uploaded_utc": "x", "flavour": "px4", "items": [{"seq": "one"}]}]}}), "aircraft 1 mission 0 item 0"),
    (b"\xff\xfe\x00garbage", "cannot be read"),
])
def test_a_corrupt_record_is_one_warning_and_an_empty_start(tmp_path: Path, caplog: pytest.LogCaptureFixture,
                                                            text: str | bytes, problem: str) -> None:
    path = tmp_path / "missions.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with caplog.at_level(logging.WARNING):
        r = MissionRecord(path)
    [warning] = [rec for rec in caplog.records if rec.levelno >= logging.WARNING]
    assert str(path) in warning.getMessage() and problem in warning.getMessage() and "empty" in warning.getMessage()
    assert r.aircraft == {}
    r.verified(1, _mission(), flavour="ardupilot")  # rewritten at the next upload
    assert MissionRecord(path).match(1, _download(_mission()), skip_home=True) is not None


def test_an_unwritable_record_is_one_warning_and_the_daemon_goes_on(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    blocker = tmp_path / "state"
    blocker.write_text("a file where the record's folder should be\n")
    r = MissionRecord(blocker / "missions.json")
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        for dx in range(3):
            r.verified(1, _mission(dx=dx), flavour="ardupilot")
    warnings = [rec.getMessage() for rec in caplog.records if rec.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "cannot be written" in warnings[0] and str(blocker) in warnings[0]
    assert r.match(1, _download(_mission(dx=2)), skip_home=True) is not None  # still in memory


def test_default_record_path_follows_xdg_state_home(tmp_path: Path) -> None:
    assert default_record_path({"XDG_STATE_HOME": str(tmp_path)}) == tmp_path / "gcs-planner" / "missions.json"
    home = Path.home() / ".local" / "state" / "gcs-planner" / "missions.json"
    assert default_record_path({}) == home and default_record_path({"XDG_STATE_HOME": "relative/dir"}) == home


def _config(tmp_path: Path, daemon: dict) -> Path:
    doc = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
    doc["daemon"] = daemon
    (tmp_path / "cfg").mkdir(exist_ok=True)
    path = tmp_path / "cfg" / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_config_keys_take_over_and_mission_record(tmp_path: Path) -> None:
    d = load_config(_config(tmp_path, {})).runtime.daemon
    assert d.take_over is True and d.mission_record is None
    d = load_config(_config(tmp_path, {"take_over": False, "mission_record": "state/m.json"})).runtime.daemon
    assert d.take_over is False and d.mission_record == str(tmp_path / "cfg" / "state" / "m.json")  # beside the config
    d = load_config(_config(tmp_path, {"mission_record": "~/m.json"})).runtime.daemon
    assert d.mission_record == str(Path.home() / "m.json")
    for bad, field in (({"take_over": "no"}, "daemon.take_over"), ({"mission_record": ""}, "daemon.mission_record"),
                       ({"mission_record": 5}, "daemon.mission_record")):
        with pytest.raises(ConfigError) as info:
            load_config(_config(tmp_path, bad))
        assert [p.path for p in info.value.problems] == [field]
