"""The project's MAVLink constants agree with pymavlink's common dialect."""

from __future__ import annotations

import pytest
from pymavlink import mavutil

from gcs_planner import mav_enums


@pytest.mark.parametrize("name", mav_enums.__all__)
def test_constant_matches_pymavlink(name: str) -> None:
    assert getattr(mav_enums, name) == getattr(mavutil.mavlink, name)


def test_every_public_constant_is_listed() -> None:
    public = {n for n in vars(mav_enums) if n.startswith("MAV_")}
    assert public == set(mav_enums.__all__)
