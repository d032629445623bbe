"""Separation end to end (issue 15): the daemon flies built-in SITL aircraft in lock-step, and the flown
positions (the simulator's ground truth, never the daemon's view) are judged against the minima.

* The paper's start (configs/paper.yaml: three aircraft 20 m apart at 100 m, same heading): they take their
  layers (100/80/60 m when the clearance over buildings allows) and from 10 s on no pair is ever inside both
  minima; with the default clearance only two layers clear the city, two aircraft share one and the pair is
  kept apart horizontally, which takes longer than 10 s from that start (measured and pinned below).
* Two aircraft sent head-on to circles behind each other, so that their transitions cross: the layers keep
  them apart vertically when there is time to reach them; when there is not, the plan predicts the loss and
  refuses the later vehicle's mission with its warning.

A pair is inside the vertical minimum below ``vertical_m - altitude_tolerance_m`` (15 m), as in the Monte
Carlo (gcs_planner/sim/metrics.py ``separation_measure``).
"""

from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from gcs_planner.app.plan_runner import InlinePlanRunner
from gcs_planner.app.daemon import Daemon, DaemonOptions
from gcs_planner.config.loader import config_from_mapping
from gcs_planner.exports.plan_json import plan_to_json
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.planning.pipeline import Plan
from gcs_planner.tracks.feed import TrackIngest
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.sim import Simulation
from sitl.testing import MemoryFeed, legacy_sensor

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_daemon_lockstep import _rig  # noqa: E402  the paper's rig, shared with the lock-step tests

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PAPER = yaml.safe_load((ROOT / "configs" / "paper.yaml").read_text())
SAMPLE_S = 0.2
AFTER_S = 10.0  # the paper's start is inside the minima by construction: judged from 10 s after the first plan
# (the daemon plans once the GMTI feed has given it tracks, about 5 s in; the aircraft take their layers then)


@dataclass
class Flight:
    t_s: np.ndarray  # (T,)
    xyz_m: np.ndarray  # (T, n, 3): ground truth, m above the origin
    planned_alt_m: np.ndarray  # (T, n): the daemon's plan's layer for each aircraft at that moment (NaN: none)
    plans: list[tuple[float, Plan]]  # (time, plan) of every plan made
    horizontal_m: float
    vertical_m: float
    tolerance_m: float

    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.xyz_m.shape[1]
        ii, jj = np.triu_indices(n, k=1)
        d = self.xyz_m[:, ii] - self.xyz_m[:, jj]
        return np.hypot(d[..., 0], d[..., 1]), np.abs(d[..., 2]), np.stack([ii, jj], axis=1)

    def inside(self) -> np.ndarray:
        """(T, pairs) inside both minima (with the height-keeping tolerance)."""
        dh, dv, _ = self.pairs()
        return (dh < self.horizontal_m) & (dv < self.vertical_m - self.tolerance_m)

    @property
    def judged_from_s(self) -> float:
        return self.plans[0][0] + AFTER_S

    def closest_after(self, after_s: float) -> tuple[float, float]:
        """The least 3-D distance of any pair from ``after_s`` on, and when."""
        dh, dv, _ = self.pairs()
        d3 = np.sqrt(dh**2 + dv**2).min(axis=1)
        keep = self.t_s >= after_s
        k = int(np.argmin(np.where(keep, d3, np.inf)))
        return float(d3[k]), float(self.t_s[k])

    def summary(self) -> str:
        closest, at = self.closest_after(self.judged_from_s)
        inside = self.inside()
        late = inside & (self.t_s >= self.judged_from_s)[:, None]
        last = round(float(self.t_s[np.flatnonzero(inside.any(axis=1))[-1]]), 1) if inside.any() else None
        return (f"first plan at {self.plans[0][0]:.1f} s; flown closest 3-D approach from {AFTER_S:g} s after it: "
                f"{closest:.1f} m at {at:.1f} s; {SAMPLE_S * late.any(axis=1).sum():.1f} s inside both minima then "
                f"(last inside at {last} s); layers planned {[p.altitudes_m for _, p in self.plans[:3]]}")


def _fly(sim: Simulation, daemon: Daemon, seconds: float, vehicle_ids: list[int]) -> Flight:
    sep = daemon.scenario.planner.separation
    steps = int(round(SAMPLE_S * sim.settings.rate_hz))
    t, xyz, planned, plans = [], [], [], []
    seen = daemon.plans
    for _ in range(int(round(seconds / SAMPLE_S))):
        for _ in range(steps):
            sim.step()
            daemon.step()
            if daemon.plans != seen:
                seen = daemon.plans
                plans.append((sim.now_s, daemon.plan))
        truth = sim.truth()
        t.append(sim.now_s)
        xyz.append(truth.aircraft_xyz_m.copy())
        alts = daemon.plan.altitudes_m if daemon.plan is not None else {}
        planned.append([alts.get(v, np.nan) for v in vehicle_ids])
    return Flight(t_s=np.array(t), xyz_m=np.array(xyz), planned_alt_m=np.array(planned, dtype=float), plans=plans,
                  horizontal_m=sep.horizontal_m, vertical_m=sep.vertical_m, tolerance_m=sep.altitude_tolerance_m)


def _held_layers(flight: Flight, settle_s: float = 20.0) -> float:
    """The worst altitude error (m) against the plan's layer, at instants whose planned layer has not changed
    for ``settle_s`` (the climb or descent to a new layer is over)."""
    worst = 0.0
    k = int(round(settle_s / SAMPLE_S))
    for i in range(flight.xyz_m.shape[1]):
        p = flight.planned_alt_m[:, i]
        for j in range(k, len(p)):
            window = p[j - k:j + 1]
            if np.isfinite(window).all() and np.ptp(window) == 0.0:
                worst = max(worst, abs(float(flight.xyz_m[j, i, 2]) - float(p[j])))
    return worst


# --------------------------------------------------------------------------- the paper's start


def test_paper_start_takes_three_layers_and_stays_separated() -> None:
    # a 10 m clearance lets every leg of this city (buildings up to 50 m) fly the 60 m layer
    scenario, sim, daemon, _, _ = _rig(clearance_m=10.0)
    ids = [v.id for v in scenario.vehicles]
    start = sim.truth().aircraft_xyz_m
    assert np.ptp(start[:, 2]) == 0.0 and np.ptp(start[:, 1]) == pytest.approx(40.0)  # 20 m apart, one altitude
    flight = _fly(sim, daemon, 60.0, ids)
    msg = flight.summary()
    print(msg)
    first = flight.plans[0][1]
    assert sorted(first.altitudes_m.values(), reverse=True) == [100.0, 80.0, 60.0], (first.altitudes_m, msg)
    assert all(sorted(p.altitudes_m.values(), reverse=True) == [100.0, 80.0, 60.0] for _, p in flight.plans), msg
    assert not first.separation.conflicts and first.missions.keys() == set(ids), (first.warnings, msg)
    inside = flight.inside()
    assert inside[0].any(), "the paper's start is inside the minima"
    assert not inside[flight.t_s >= flight.judged_from_s].any(), msg
    closest, _ = flight.closest_after(flight.judged_from_s)
    assert closest >= flight.vertical_m - flight.tolerance_m, msg
    held = _held_layers(flight)
    assert held <= 1.0, (f"layer held within {held:.2f} m", msg)
    # what the plan predicted at the start: apart within the first 10 s, the initial loss only
    doc = plan_to_json(first, scenario)["separation"]
    assert doc["separated"] and len(doc["pairs"]) == 3
    assert all(p["conflict_at_s"] is None and p["initial_loss_s"] <= AFTER_S for p in doc["pairs"]), doc


def test_paper_start_with_the_default_clearance_stays_separated_and_clear_of_the_city() -> None:
    # planner.clearance_m 30 over the city's 40 m buildings, footprints grown by clearance_lateral_m 30 for the
    # autopilots' tracking: fewer layers clear every leg; where two aircraft must share one the plan says so,
    # and from 10 s after the first plan on no pair is inside both minima, and every position flown clears
    # the buildings under it by the clearance
    scenario, sim, daemon, _, _ = _rig()
    assert scenario.planner.clearance_m == 30.0
    ids = [v.id for v in scenario.vehicles]
    flight = _fly(sim, daemon, 60.0, ids)
    msg = flight.summary()
    print(msg)
    for _, plan in flight.plans:
        assert not plan.separation.conflicts, plan.warnings
        alts = sorted(plan.altitudes_m.values())
        if len(set(alts)) < len(alts):
            assert any("fly less than 20 m apart in altitude" in w for w in plan.warnings), plan.warnings
    assert not flight.inside()[flight.t_s >= flight.judged_from_s].any(), msg
    # every leg flown clears the buildings by the clearance at the altitude flown
    from gcs_planner.planning.city import buildings_containing

    heights = np.array([b.height_m for b in scenario.buildings])
    for i in range(len(ids)):
        idx = buildings_containing(scenario.buildings, flight.xyz_m[:, i, :2])
        over = idx >= 0
        assert np.all(flight.xyz_m[over, i, 2] >= heights[idx[over]] + scenario.planner.clearance_m - 1.0), (i, msg)


# --------------------------------------------------------------------------- transitions that cross


def _head_on(offset_m: float, *, alt2_m: float | None = None):
    """Two aircraft at (-offset, 0) heading east and (offset, 0) heading west, still targets round (700, 0) and
    (-700, 0): each flies straight on to the circle behind the other (turning back costs more), head on."""
    doc = copy.deepcopy(PAPER)
    doc["area"] = {"x_m": [-1100, 1100], "y_m": [-600, 600]}
    doc["city"] = {"buildings": []}
    doc["vehicles"] = [{"id": 1, "sysid": 1, "position_m": [-offset_m, 0], "heading_deg": 90, "speed_m_s": 25},
                       {"id": 2, "sysid": 2, "position_m": [offset_m, 0], "heading_deg": 270, "speed_m_s": 25}]
    spots = [(0, 0), (30, 20), (-20, 30), (10, -30)]
    doc["targets"] = [{"id": k + 1, "position_m": [s * 700 + dx, dy], "velocity_m_s": [0, 0]}
                      for k, (s, dx, dy) in enumerate((s, dx, dy) for s in (1, -1) for dx, dy in spots)]
    doc.pop("targets_random", None)
    if alt2_m is not None:
        doc["vehicles"][1]["alt_m"] = alt2_m  # starts there, and asks for it
    doc["planner"].update(groups=2, regroup_period_s=1000)
    config = config_from_mapping(doc)
    scenario = config.scenario
    sim = Simulation(scenario, legacy_sensor(replace(config.runtime.sitl, start="airborne")), world=True)  # stopped targets: seen
    feed = MemoryFeed()
    sim.add_feed(feed)
    gcs, vehicle = MemoryLink.pair(a_system=255, b_system=1)
    sim.attach(vehicle)
    fleet = Fleet([gcs], own_sysid=255, heartbeat_timeout_s=5.0)
    daemon = Daemon(scenario, fleet, feed, TrackIngest(scenario.origin, MultiTargetTracker()), options=DaemonOptions(),
                    clock=lambda: sim.now_s, protocol_clock=lambda: sim.now_s, runner=InlinePlanRunner())
    return scenario, sim, daemon


def test_crossing_transitions_are_kept_apart_by_the_layers() -> None:
    # aircraft 2 already flies (and asks for) the 80 m layer: nothing to wait for, the layers keep them apart
    scenario, sim, daemon = _head_on(300.0, alt2_m=80.0)
    assert sim.truth().aircraft_xyz_m[:, 2].tolist() == [100.0, 80.0]
    flight = _fly(sim, daemon, 40.0, [1, 2])
    msg = flight.summary()
    print(msg)
    t_plan, first = flight.plans[0]
    assert {a.vehicle_id: a.group_id for a in first.assignment.assignments}, first
    targets = {a.vehicle_id: first.circles[[c.group for c in first.circles].index(a.group_id)].center_m[0]
               for a in first.assignment.assignments}
    assert targets[1] > 0 > targets[2], ("each to the circle behind the other", targets)
    [pair] = first.separation.pairs
    # the prediction: their paths cross (closer than the horizontal minimum) but on layers 20 m apart by then
    assert pair.min_horizontal_m < 150.0 and pair.conflict_at_s is None and pair.initial_loss_s == 0.0, pair
    assert sorted(first.altitudes_m.values()) == [80.0, 100.0] and first.missions.keys() == {1, 2}, first.warnings
    dh, dv, _ = flight.pairs()
    assert dh[:, 0].min() < 150.0, msg  # flown: they did pass inside the horizontal minimum
    assert float(dv[:, 0][np.argmin(dh[:, 0])]) >= 19.0, msg
    assert not flight.inside().any(), msg


def test_a_crossing_too_soon_for_the_layers_is_flown_with_the_shorter_loss_and_watched() -> None:
    # 600 m apart, closing at 50 m/s: inside the horizontal minimum some 5 s after the first plan, before the
    # descent to the 80 m layer (20 m at the predicted 3 m/s) is over, and no other way onto the circle keeps
    # clear: the plan predicts the loss and compares the new mission with the current one flown on as it is
    scenario, sim, daemon = _head_on(300.0)
    import logging

    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("gcs_planner")
    logger.addHandler(handler)
    try:
        flight = _fly(sim, daemon, 30.0, [1, 2])
    finally:
        logger.removeHandler(handler)
    _, first = flight.plans[0]
    [pair] = first.separation.pairs
    assert pair.conflict_at_s is not None and pair.min_horizontal_m < 150.0, pair
    assert first.separation.conflicts and plan_to_json(first, scenario)["separation"]["separated"] is False
    [w] = [w for w in first.warnings if w.startswith("vehicles 1 and 2: predicted loss of separation in")]
    if first.missions.keys() == {1, 2}:  # the new missions' loss is the shortest: uploaded all the same, and said so
        assert "uploaded all the same, either keeping its current mission would be longer inside" in w, w
    else:  # one of them keeps its current mission, the shortest loss
        [kept] = {1, 2} - set(first.missions)
        assert f"no mission uploaded to vehicle {kept}; it keeps its current one" in w, w
    # the live watch warns the operator in time, on a line of its own
    live = [r.getMessage() for r in records if r.levelname == "WARNING" and "sys 1 and sys 2: predicted loss of separation" in r.getMessage()]
    assert live, [r.getMessage() for r in records]
    # what was flown: the loss the plan could not avoid is short, and over within 10 s of the first plan
    inside = flight.inside()[:, 0]
    assert SAMPLE_S * inside.sum() <= 6.0, flight.summary()
    assert not inside[flight.t_s >= flight.judged_from_s].any(), flight.summary()
