"""Tracker benchmark: this project's vectorised tracker against a Stone Soup GNN tracker,
in one process, on the same simulated radar dwells.

    pip install -e '.[bench]'                                   # Stone Soup (skipped with a note when missing)
    nice -n -5 python benchmarks/tracker.py --stone-soup-dwells 12   # the README's table (Stone Soup: minutes)
    python benchmarks/tracker.py --no-stone-soup                # ours only, seconds
    python benchmarks/tracker.py --false-alarms 0               # the SITL's default clutter (1 per km^2) is ~0.35

The scene (seeded) is the SITL's: the paper's area (500 x 700 m, configs/paper.yaml)
with its 200 targets, moved by the SITL's own target model
(:class:`sitl.world.World`, no buildings): each wanders from goal to random
goal at a cruise speed drawn in 5-15 m/s; now and then (rate 1/300 s, a random
stand-in for "a camera saw it") one dashes off at 20 m/s and hides for 30 s
(stopped).  The radar is the SITL's (:class:`sitl.radar.GmtiRadar` with
``sitl.gmti`` defaults, no buildings to shadow): a platform on a racetrack 20
km south at 8,000 m, a dwell every 5 s, pd 0.9, MDV 1.5 m/s (stopped and
tangentially moving targets are not detected), 10 m of range, 1 mrad of
azimuth (about 21 m across the line of sight), 0.5 m/s of range rate; false
alarms ``--false-alarms`` per dwell on average (Poisson, uniform over the
area; default 50, the issue's budget case).

Rows: ours (gcs_planner.tracks.tracker with its defaults, told the scene's
clutter density and pd; the range rate as a measurement, as a gate term
only, and ignored; and with the two opt-in keys maneuver_noise_m2_s3 and
stop_probability), Stone Soup built from its components (constant-velocity
transition model with our process noise, Kalman predictor and updater,
Mahalanobis-gated GNN with 2-D assignment (its KD-tree GNN refuses
detections with measurement models of their own, as a radar's are), a
multi-measurement initiator confirming on 3 detections, deletion 30 s after
the last update; positions only), and two references: the dwell's
detections taken as tracks, and no tracks at all.

Printed, one row each: the mean and worst wall time of one update (update
plus estimates; the machine's load is noise in them); GOSPA (c = 25 m, p = 2,
alpha = 2) against every target, stopped ones included, mean over the
dwells after the first 5; the mean reported track count (confirmed and
coasting) against the true 200; identity switches (a target's GOSPA-assigned
track changing from one id to another, summed over the targets and dwells).
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import time
from dataclasses import dataclass, replace

import numpy as np
from rich.console import Console
from rich.table import Table

from gcs_planner.model import Area, Camera, Tracks
from gcs_planner.settings import TrackerSettings
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.gospa import gospa
from gcs_planner.tracks.tracker import MultiTargetTracker
from sitl.radar import GmtiRadar
from sitl.settings import GmtiSettings, TargetSettings
from sitl.world import World

AREA = Area(x_min_m=0.0, x_max_m=500.0, y_min_m=0.0, y_max_m=700.0)  # the paper's scene (configs/paper.yaml)
AREA_KM2 = (AREA.x_max_m - AREA.x_min_m) * (AREA.y_max_m - AREA.y_min_m) * 1e-6
N_TARGETS = 200
N_FALSE = 50
RADAR = GmtiSettings(model="radar")  # the SITL's defaults: 20 km stand-off at 8,000 m, 10 m, 1 mrad, 0.5 m/s, MDV 1.5 m/s, pd 0.9, 5 s
HIDE_RATE_S = 1.0 / 300.0  # a target starts to hide with this rate (per second)
STEP_S = 0.5
GOSPA_C_M, GOSPA_P, GOSPA_ALPHA = 25.0, 2.0, 2.0
WARM_UP = 5
COAST_S = 30.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Scan:
    dwell: Dwell
    truth_m: np.ndarray  # (200, 2)


def simulate(n_dwells: int, rng: np.random.Generator, false_alarms: float = N_FALSE) -> list[Scan]:
    """The dwells and the true positions at each: the SITL's own targets (:class:`sitl.world.World`) and radar."""
    start = rng.uniform([AREA.x_min_m, AREA.y_min_m], [AREA.x_max_m, AREA.y_max_m], (N_TARGETS, 2))
    truth = Tracks(ids=np.arange(1, N_TARGETS + 1), positions_m=start, velocities_m_s=np.zeros((N_TARGETS, 2)))
    trigger = np.random.default_rng(rng.integers(2**63))

    def seen_at_random(origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        # the SITL's trigger is a camera's view; here a camera that sees everything below it through a line of sight
        # open at random, so some targets dash off and hide for 30 s ("blocked" is the line-of-sight function's answer)
        return trigger.random(len(origins)) >= HIDE_RATE_S * STEP_S

    world = World(
        buildings=[], area=AREA, camera=Camera(fov_deg=179.0, range_max_m=5_000.0), tracks=truth,
        settings=TargetSettings(), los=_clear, camera_los=seen_at_random, rng=rng,
    )
    down = np.array([[0.0, 0.0, -1.0]])
    radar = GmtiRadar(settings=replace(RADAR, false_alarms_per_km2=false_alarms / AREA_KM2), area=AREA, los=_clear)
    uav = np.array([[250.0, 350.0, 100.0]])  # the point the hiding targets run from
    scans, t = [], 0.0
    for k in range(n_dwells):
        t_dwell = k * RADAR.revisit_s
        while t < t_dwell - 1e-9:
            world.step(uav, t, STEP_S, boresight=down)
            t += STEP_S
        tg = world.targets
        dwell = radar.dwell(t_dwell, tg.positions_m, tg.velocities_m_s, rng)
        scans.append(Scan(dwell=dwell, truth_m=tg.positions_m.copy()))
    return scans


def _clear(origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """No buildings: every line of sight is clear."""
    return np.zeros(len(origins), bool)


@dataclass(frozen=True, slots=True, kw_only=True)
class Result:
    name: str
    times_ms: list[float]
    gospa_m: list[float]
    counts: list[int]
    switches: int | None


def _score(name: str, times_ms: list[float], outputs: list[tuple[np.ndarray, np.ndarray]], scans: list[Scan]) -> Result:
    g_all, counts, switches = [], [], 0
    last_id = np.full(N_TARGETS, -1, np.int64)
    for (ids, pos), scan in zip(outputs, scans, strict=True):
        g = gospa(pos, scan.truth_m, c=GOSPA_C_M, p=GOSPA_P, alpha=GOSPA_ALPHA)
        g_all.append(g.distance)
        counts.append(len(ids))
        now = np.where(g.truth_to_estimate >= 0, ids[np.maximum(g.truth_to_estimate, 0)] if len(ids) else -1, -1)
        switches += int(((now >= 0) & (last_id >= 0) & (now != last_id)).sum())
        last_id = np.where(now >= 0, now, last_id)
    return Result(name=name, times_ms=times_ms, gospa_m=g_all[WARM_UP:], counts=counts[WARM_UP:], switches=switches)


def run_reference(scans: list[Scan], kind: str) -> Result:
    """The dwell's detections as tracks (``"detections"``), or no tracks (``"none"``)."""
    outputs = []
    for scan in scans:
        pos = scan.dwell.positions_m if kind == "detections" else np.zeros((0, 2))
        outputs.append((np.arange(len(pos)), pos))
    r = _score(f"reference: {'the dwell' + chr(39) + 's detections' if kind == 'detections' else 'no tracks'}",
               [math.nan] * len(scans), outputs, scans)
    return replace(r, switches=None)


def tracker_settings(false_alarms: float = N_FALSE, **overrides) -> TrackerSettings:
    """The tracker's defaults, told the scene's clutter density and pd (as a user would configure them)."""
    scene = {"coast_s": COAST_S, "clutter_per_km2": false_alarms / AREA_KM2, "detection_probability": RADAR.pd}
    return replace(TrackerSettings(), **{**scene, **overrides})


def run_ours(scans: list[Scan], settings: TrackerSettings, name: str) -> Result:
    tracker = MultiTargetTracker(settings)
    times, outputs = [], []
    for scan in scans:
        t0 = time.perf_counter()
        tracker.update(scan.dwell)
        est = tracker.estimates(scan.dwell.t_s)
        times.append((time.perf_counter() - t0) * 1e3)
        outputs.append((est.ids, est.positions_m))
    return _score(name, times, outputs, scans)


def run_stone_soup(scans: list[Scan], q_m2_s3: float) -> Result:
    from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
    from stonesoup.deleter.time import UpdateTimeDeleter, UpdateTimeStepsDeleter
    from stonesoup.hypothesiser.distance import DistanceHypothesiser
    from stonesoup.initiator.simple import MultiMeasurementInitiator
    from stonesoup.measures import Mahalanobis
    from stonesoup.models.measurement.linear import LinearGaussian
    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.kalman import KalmanPredictor
    from stonesoup.types.detection import Detection
    from stonesoup.types.state import GaussianState
    from stonesoup.updater.kalman import KalmanUpdater

    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(q_m2_s3), ConstantVelocity(q_m2_s3)])
    default_model = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.eye(2) * (RADAR.standoff_m * RADAR.sigma_azimuth_mrad * 1e-3) ** 2)
    predictor = KalmanPredictor(transition)
    updater = KalmanUpdater(default_model)
    gate = math.sqrt(13.815510557964274)  # chi-square 2 dof, 0.999
    hypothesiser = DistanceHypothesiser(predictor, updater, measure=Mahalanobis(), missed_distance=gate)
    associator = GNNWith2DAssignment(hypothesiser)  # its KD-tree GNN needs one measurement model for all detections
    deleter = UpdateTimeDeleter(datetime.timedelta(seconds=COAST_S))
    initiator = MultiMeasurementInitiator(
        prior_state=GaussianState(np.zeros((4, 1)), np.diag([0.0, 10.0**2, 0.0, 10.0**2])),
        measurement_model=default_model,
        deleter=UpdateTimeStepsDeleter(2),  # a tentative track missing 2 dwells in a row is dropped
        data_associator=GNNWith2DAssignment(hypothesiser),
        updater=updater,
        min_points=3,
    )
    epoch = datetime.datetime(2026, 1, 1)
    tracks: set = set()
    times, outputs = [], []
    numeric: dict[str, int] = {}
    for scan in scans:
        d = scan.dwell
        when = epoch + datetime.timedelta(seconds=float(d.t_s))
        detections = {
            Detection(
                z.reshape(2, 1), timestamp=when,
                measurement_model=LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=c),
            )
            for z, c in zip(d.positions_m, d.position_cov_m2, strict=True)
        }
        t0 = time.perf_counter()
        hypotheses = associator.associate(tracks, detections, when)
        used = set()
        for track in tracks:
            h = hypotheses[track]
            if h.measurement:
                track.append(updater.update(h))
                used.add(h.measurement)
            else:
                track.append(h.prediction)
        tracks -= deleter.delete_tracks(tracks)
        tracks |= initiator.initiate(detections - used, when)
        times.append((time.perf_counter() - t0) * 1e3)
        ids = np.array([numeric.setdefault(tr.id, len(numeric)) for tr in tracks], np.int64)
        pos = np.array([[float(tr.state_vector[0, 0]), float(tr.state_vector[2, 0])] for tr in tracks]).reshape(-1, 2)
        outputs.append((ids, pos))
    return _score("Stone Soup GNN (positions)", times, outputs, scans)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dwells", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--false-alarms", type=float, default=N_FALSE, help="mean false alarms per dwell over the area")
    ap.add_argument("--stone-soup-dwells", type=int, default=None,
                    help="run Stone Soup on the first this many dwells only (it takes seconds per update)")
    ap.add_argument("--no-stone-soup", action="store_true", help="run only this project's tracker")
    args = ap.parse_args()
    scans = simulate(args.dwells, np.random.default_rng(args.seed), args.false_alarms)
    st = tracker_settings(args.false_alarms)
    results = [
        run_ours(scans, replace(st, range_rate=mode), f"gcs_planner (range rate: {mode})")
        for mode in ("update", "gate", "ignore")
    ]
    tuned = replace(st, maneuver_noise_m2_s3=20.0, stop_probability=0.1)
    results.append(run_ours(scans, tuned, "gcs_planner (maneuver_noise_m2_s3 20, stop_probability 0.1)"))
    results += [run_reference(scans, "detections"), run_reference(scans, "none")]
    console = Console()
    if not args.no_stone_soup:
        ss = scans[: args.stone_soup_dwells] if args.stone_soup_dwells else scans
        try:
            if len(ss) < len(scans):  # the same dwells for a like-for-like row of ours
                results.append(run_ours(ss, st, f"gcs_planner (range rate: update), first {len(ss)} dwells"))
            results.append(run_stone_soup(ss, st.process_noise_m2_s3))
        except ImportError:
            console.print("stonesoup is not installed (pip install -e '.[bench]'): Stone Soup skipped")
    n_mean = np.mean([len(s.dwell.positions_m) for s in scans])
    table = Table(
        title=(
            f"Tracking {N_TARGETS} targets (SITL motion: 5-15 m/s, some hide 30 s), {args.false_alarms:g} false alarms "
            f"per dwell ({n_mean:.0f} detections per dwell), the SITL's radar (pd {RADAR.pd:g}, every "
            f"{RADAR.revisit_s:g} s), {args.dwells} dwells (seed {args.seed}); GOSPA c = {GOSPA_C_M:g} m, "
            f"p = {GOSPA_P:g}, alpha = {GOSPA_ALPHA:g}; {platform.processor() or platform.machine()}"
        )
    )
    for col in ("tracker", "mean ms / update", "worst ms", "GOSPA mean (m)", "tracks (true 200)", "id switches"):
        table.add_column(col, justify="right" if col != "tracker" else "left")
    for r in results:
        timed = not np.isnan(r.times_ms).all()
        table.add_row(
            r.name, f"{np.mean(r.times_ms):.1f}" if timed else "-", f"{np.max(r.times_ms):.1f}" if timed else "-",
            f"{np.mean(r.gospa_m):.1f}", f"{np.mean(r.counts):.0f}", "-" if r.switches is None else str(r.switches),
        )
    console = Console(width=max(console.width, 150))
    console.print(table)


if __name__ == "__main__":
    main()
