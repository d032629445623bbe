"""The planning pipeline: one function from tracks and vehicle states to a plan.

``gcs-planner plan``, the daemon, ``demo`` and the Monte Carlo all call
:func:`build_plan`; only where its inputs come from differs.  Pure but for the
clock, which the caller passes in (``time.perf_counter`` at the edges, a fake
in tests) to time each stage.
"""

from __future__ import annotations

__all__ = ["Clock", "build_plan"]

from collections.abc import Callable, Sequence

import numpy as np

from ..model import Plan, Scenario, Tracks, VehicleState
from .grouping import group_targets

Clock = Callable[[], float]
"""A monotonic clock in seconds (``time.perf_counter``)."""


def build_plan(
    tracks: Tracks,
    vehicles: Sequence[VehicleState],
    scenario: Scenario,
    *,
    rng: np.random.Generator,
    clock: Clock,
) -> Plan:
    """Run the pipeline once.

    Parameters
    ----------
    tracks : Tracks
        Every known target; only those inside ``scenario.area`` are planned for
        (the paper's "inside X").
    vehicles : sequence of VehicleState
        The aircraft to plan for.
    scenario : Scenario
        City, airframe, camera and planner settings.
    rng : numpy.random.Generator
        All randomness of the run.
    clock : callable returning seconds
        Used only to fill ``Plan.timing_ms``.

    Returns
    -------
    Plan
    """
    t_start = clock()
    inside = scenario.area.contains(tracks.positions_m)
    planned = tracks.subset(inside)
    warnings: list[str] = []
    if len(planned) == 0:
        warnings.append("no targets inside the area: nothing to group")
    t0 = clock()
    grouping = group_targets(
        planned.positions_m,
        scenario.planner.groups,
        rng=rng,
        ids=planned.ids,
        settings=scenario.planner.grouping,
    )
    t1 = clock()
    if grouping.stop_reason == "fewer_targets_than_groups":
        warnings.append(
            f"only {len(planned)} target(s) inside the area for {scenario.planner.groups} groups: "
            f"planned {len(grouping.groups)} group(s)"
        )
    elif grouping.stop_reason == "no_positive_split":
        warnings.append(
            f"stopped at {len(grouping.groups)} of {scenario.planner.groups} groups: no further split raises modularity"
        )
    return Plan(
        grouping=grouping,
        tracks=planned,
        outside_ids=tuple(int(i) for i in tracks.ids[~inside]),
        timing_ms={"grouping": 1e3 * (t1 - t0), "total": 1e3 * (clock() - t_start)},
        warnings=tuple(warnings),
    )
