"""The project's MAVLink constants agree with pymavlink's common dialect."""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from gcs_planner import mav_enums


_CONSTANTS = [n for n in mav_enums.__all__ if n.startswith("MAV_")]


@pytest.mark.parametrize("name", _CONSTANTS)
def test_constant_matches_pymavlink(name: str) -> None:
    assert getattr(mav_enums, name) == getattr(mavutil.mavlink, name)


def test_every_public_constant_is_listed() -> None:
    public = {n for n in vars(mav_enums) if n.startswith("MAV_")}
    assert public == set(_CONSTANTS)
    assert set(mav_enums.__all__) - public == {"FLOAT_FRAME_OF", "GLOBAL_FRAME_PAIRS", "INT_FRAME_OF"}


def test_frame_pairs_are_the_dialects_float_and_int_twins() -> None:
    names = mavutil.mavlink.enums["MAV_FRAME"]
    pairs = mav_enums.GLOBAL_FRAME_PAIRS
    for f, i in pairs:
        assert names[i].name == names[f].name + "_INT"
    # every global frame of the dialect that has an _INT twin is in the table
    by_name = {e.name: v for v, e in names.items()}
    twins = {(v, by_name[e.name + "_INT"]) for v, e in names.items() if e.name.startswith("MAV_FRAME_GLOBAL") and e.name + "_INT" in by_name}
    assert set(pairs) == twins
    assert dict(mav_enums.INT_FRAME_OF) == {f: i for f, i in pairs}
    assert dict(mav_enums.FLOAT_FRAME_OF) == {i: f for f, i in pairs}
