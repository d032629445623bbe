"""A fleet of N aircraft from a config's vehicles (``gcs-planner montecarlo --aircraft N``; pure).

The config's aircraft stand in a line (``configs/paper.yaml``: three, 20 m
apart along north at x = 0 m).  N aircraft stand on the same line, at the same
spacing, centred where the config's are; aircraft ``k`` (0-based) copies the
config's vehicle ``k mod n`` (heading, speed, altitude, flavour, own airframe,
altitude request) and gets id and sysid ``k + 1``.  One configured aircraft (no
line): the line runs across its heading, 20 m apart.  ``planner.groups``
follows N when the config has as many groups as aircraft (the paper's one group
per aircraft); a config with another number of groups keeps it.
"""

from __future__ import annotations

__all__ = ["MAX_AIRCRAFT", "spread_fleet"]

import math
from dataclasses import replace

import numpy as np

from gcs_planner.errors import InputError
from gcs_planner.scenario import Scenario

MAX_AIRCRAFT = 254
"""Vehicle sysids run 1..254 (255 is the ground station's)."""

_SPACING_M = 20.0  # between aircraft when the config has only one


def spread_fleet(scenario: Scenario, count: int) -> Scenario:
    """The scenario with ``count`` aircraft spread like its own (see the module's docstring).

    Parameters
    ----------
    scenario : Scenario
        At least one vehicle.
    count : int
        Aircraft, 1 to :data:`MAX_AIRCRAFT`.

    Returns
    -------
    Scenario
        Its ``vehicles`` (ids and sysids ``1..count``) and, when its groups
        followed the aircraft, ``planner.groups`` replaced.

    Raises
    ------
    InputError
        ``count`` out of range or no vehicle to copy.
    """
    if not 1 <= count <= MAX_AIRCRAFT:
        raise InputError(f"--aircraft {count}: must be a whole number in 1..{MAX_AIRCRAFT}")
    vs = scenario.vehicles
    if not vs:
        raise InputError("--aircraft needs at least one aircraft under vehicles in the config to copy")
    xy = np.array([v.position_m for v in vs], dtype=float)
    first, last = xy[0], xy[-1]
    span = float(np.hypot(*(last - first)))
    if len(vs) >= 2 and span > 0:
        step = (last - first) / (len(vs) - 1)
    else:  # across the first aircraft's heading
        c = vs[0].course_rad
        step = _SPACING_M * np.array([-math.sin(c), math.cos(c)])
    centre = xy.mean(axis=0)
    offsets = np.arange(count, dtype=float) - (count - 1) / 2.0
    vehicles = tuple(
        replace(vs[k % len(vs)], id=k + 1, sysid=k + 1,
                position_m=(float(centre[0] + o * step[0]), float(centre[1] + o * step[1])))
        for k, o in enumerate(offsets)
    )
    planner = scenario.planner
    if planner.groups == len(vs):
        planner = replace(planner, groups=count)
    return replace(scenario, vehicles=vehicles, planner=planner)
