"""The plan as JSON: the document ``gcs-planner plan --json`` writes.

Its keys are a contract (README, "Plan JSON"); add keys, never rename them.
"""

from __future__ import annotations

__all__ = ["plan_to_json"]

from typing import Any

from .model import Plan, Scenario

PLAN_FORMAT_VERSION = 1


def plan_to_json(plan: Plan, scenario: Scenario) -> dict[str, Any]:
    """A JSON-ready dict of one plan.

    Parameters
    ----------
    plan : Plan
    scenario : Scenario
        For the name, origin and requested group count.

    Returns
    -------
    dict
        ``groups``, ``modularity``, ``timing_ms`` and the context around them.
    """
    g = plan.grouping
    return {
        "format_version": PLAN_FORMAT_VERSION,
        "name": scenario.name,
        "origin": {"lat_deg": scenario.origin.lat_deg, "lon_deg": scenario.origin.lon_deg, "alt_m": scenario.origin.alt_m},
        "groups": [
            {
                "id": grp.id,
                "target_ids": list(grp.target_ids),
                "centroid_m": [round(grp.centroid_m[0], 3), round(grp.centroid_m[1], 3)],
                "size": len(grp.target_ids),
            }
            for grp in g.groups
        ],
        "modularity": g.modularity,
        "grouping": {
            "method": "refined" if g.refined else "paper",
            "groups_requested": g.n_requested,
            "groups_made": len(g.groups),
            "stop_reason": g.stop_reason,
            "graph": g.graph,
            "edges": int(len(g.edges)),
        },
        "targets": {
            "total": len(plan.tracks) + len(plan.outside_ids),
            "inside": len(plan.tracks),
            "outside": len(plan.outside_ids),
            "outside_ids": list(plan.outside_ids),
        },
        "warnings": list(scenario.warnings) + list(plan.warnings),
        "timing_ms": {k: round(v, 3) for k, v in plan.timing_ms.items()},
    }
