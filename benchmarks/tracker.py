"""Tracker benchmark: this project's vectorised tracker against a Stone Soup GNN tracker,
in one process, on the same simulated radar dwells.

    python benchmarks/tracker.py                 # 24 dwells (120 s), seed 0 (Stone Soup: minutes)
    python benchmarks/tracker.py --dwells 20     # shorter
    pip install -e '.[bench]'                    # Stone Soup (skipped with a note when missing)

The scene (seeded): 200 targets moving in a 500 x 700 m area at 3-12 m/s,
turning now and then (a right angle, as at a street corner) and bouncing off
the edges; some stop for 20-60 s.  A stand-off radar 20 km west of the area
at 8,000 m scans it every 5 s: a target is detected with probability 0.9 when
its radial speed is above 1.5 m/s (a stopped target is not), with a
radar-like elongated error (10 m along the line of sight, 20 m across it: 1
mrad of azimuth at 20 km) and a range rate with a 0.5 m/s error; 50 false
alarms per dwell fall uniformly over the area (range rates uniform in +-30 m/s).

Both trackers take every dwell: ours (gcs_planner.tracks.tracker, with the
range rate as a measurement, as a gate term only, and ignored) and Stone Soup
built from its components (constant-velocity transition model, Kalman
predictor and updater, Mahalanobis-gated GNN with 2-D assignment (its KD-tree
GNN refuses detections with measurement models of their own, as a radar's
are), a
multi-measurement initiator confirming on 3 detections, deletion 30 s after
the last update): Stone Soup uses positions only.

Printed, one row per tracker: the mean and worst wall time of one update;
GOSPA (c = 25 m, p = 2, alpha = 2) against every target, stopped ones
included, mean over the dwells after the first 5; the mean confirmed track
count against the true count; identity switches (a target's GOSPA-assigned
track changing from one id to another).
"""

from __future__ import annotations

import argparse
import datetime
import math
import platform
import time
from dataclasses import dataclass

import numpy as np
from rich.console import Console
from rich.table import Table

from gcs_planner.settings import TrackerSettings
from gcs_planner.tracks.dwell import Dwell
from gcs_planner.tracks.gospa import gospa
from gcs_planner.tracks.tracker import MultiTargetTracker

AREA_M = np.array([500.0, 700.0])
N_TARGETS = 200
N_FALSE = 50
PD = 0.9
REVISIT_S = 5.0
MDV_M_S = 1.5
SIGMA_ALONG_M, SIGMA_CROSS_M = 10.0, 20.0
SIGMA_RR_M_S = 0.5
SENSOR_M = np.array([-20_000.0, 350.0, 8_000.0])
GOSPA_C_M, GOSPA_P, GOSPA_ALPHA = 25.0, 2.0, 2.0
WARM_UP = 5
COAST_S = 30.0
Q_M2_S3 = 1.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Scan:
    dwell: Dwell
    truth_m: np.ndarray  # (200, 2)


def simulate(n_dwells: int, rng: np.random.Generator) -> list[Scan]:
    """The dwells and the true positions at each."""
    p = rng.uniform(0, AREA_M, (N_TARGETS, 2))
    heading = rng.uniform(0, 2 * math.pi, N_TARGETS)
    speed = rng.uniform(3.0, 12.0, N_TARGETS)
    stop_until = np.full(N_TARGETS, -1.0)
    scans = []
    step = 1.0
    t = 0.0
    for k in range(n_dwells):
        t_dwell = k * REVISIT_S
        while t < t_dwell - 1e-9:  # move in 1 s steps
            turn = rng.random(N_TARGETS) < 0.02
            heading[turn] += rng.choice([-math.pi / 2, math.pi / 2], turn.sum())
            heading += rng.normal(0, 0.02, N_TARGETS)
            stop = (stop_until < t) & (rng.random(N_TARGETS) < 1 / 300)
            stop_until[stop] = t + rng.uniform(20, 60, stop.sum())
            moving = stop_until < t
            v = np.c_[np.cos(heading), np.sin(heading)] * speed[:, None] * moving[:, None]
            p = p + v * step
            for ax in range(2):  # bounce off the edges
                lo, hi = p[:, ax] < 0, p[:, ax] > AREA_M[ax]
                p[lo, ax], p[hi, ax] = -p[lo, ax], 2 * AREA_M[ax] - p[hi, ax]
                if ax == 0:
                    heading[lo | hi] = math.pi - heading[lo | hi]
                else:
                    heading[lo | hi] = -heading[lo | hi]
            t += step
        moving = stop_until < t
        v = np.c_[np.cos(heading), np.sin(heading)] * speed[:, None] * moving[:, None]
        d = p - SENSOR_M[:2]
        rng_m = np.sqrt((d**2).sum(1) + SENSOR_M[2] ** 2)
        radial = (d * v).sum(1) / rng_m
        seen = (np.abs(radial) > MDV_M_S) & (rng.random(N_TARGETS) < PD)
        fa = rng.uniform(0, AREA_M, (N_FALSE, 2))
        z_true = np.vstack([p[seen], fa])
        k_det = len(z_true)
        los = z_true - SENSOR_M[:2]
        los /= np.linalg.norm(los, axis=1)[:, None]
        cross = np.c_[-los[:, 1], los[:, 0]]
        rot = np.stack([los, cross], axis=2)  # columns: along, across
        cov = rot @ np.diag([SIGMA_ALONG_M**2, SIGMA_CROSS_M**2]) @ rot.transpose(0, 2, 1)
        noise = (rot @ (rng.normal(size=(k_det, 2)) * [SIGMA_ALONG_M, SIGMA_CROSS_M])[:, :, None])[:, :, 0]
        rr = np.concatenate([radial[seen], rng.uniform(-30, 30, N_FALSE)]) + rng.normal(0, SIGMA_RR_M_S, k_det)
        order = rng.permutation(k_det)
        dwell = Dwell(
            t_s=t_dwell,
            positions_m=(z_true + noise)[order],
            position_cov_m2=cov[order],
            sensor_m=SENSOR_M,
            range_rate_m_s=rr[order],
            range_rate_sigma_m_s=np.full(k_det, SIGMA_RR_M_S),
        )
        scans.append(Scan(dwell=dwell, truth_m=p.copy()))
    return scans


@dataclass(frozen=True, slots=True, kw_only=True)
class Result:
    name: str
    times_ms: list[float]
    gospa_m: list[float]
    counts: list[int]
    switches: int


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


def run_ours(scans: list[Scan], range_rate: str) -> Result:
    tracker = MultiTargetTracker(
        TrackerSettings(range_rate=range_rate, coast_s=COAST_S, process_noise_m2_s3=Q_M2_S3,
                        clutter_per_km2=N_FALSE / (AREA_M.prod() * 1e-6), detection_probability=PD)
    )
    times, outputs = [], []
    for scan in scans:
        t0 = time.perf_counter()
        tracker.update(scan.dwell)
        est = tracker.estimates(scan.dwell.t_s)
        times.append((time.perf_counter() - t0) * 1e3)
        outputs.append((est.ids, est.positions_m))
    return _score(f"gcs_planner (range rate: {range_rate})", times, outputs, scans)


def run_stone_soup(scans: list[Scan]) -> Result:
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

    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(Q_M2_S3), ConstantVelocity(Q_M2_S3)])
    default_model = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.eye(2) * SIGMA_CROSS_M**2)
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
    ap.add_argument("--no-stone-soup", action="store_true", help="run only this project's tracker")
    args = ap.parse_args()
    scans = simulate(args.dwells, np.random.default_rng(args.seed))
    results = [run_ours(scans, mode) for mode in ("update", "gate", "ignore")]
    console = Console()
    if not args.no_stone_soup:
        try:
            results.append(run_stone_soup(scans))
        except ImportError:
            console.print("stonesoup is not installed (pip install -e '.[bench]'): Stone Soup skipped")
    table = Table(
        title=(
            f"Tracking {N_TARGETS} targets, {N_FALSE} false alarms per dwell, pd {PD}, {args.dwells} dwells every "
            f"{REVISIT_S:g} s (seed {args.seed}); GOSPA c = {GOSPA_C_M:g} m, p = {GOSPA_P:g}, alpha = {GOSPA_ALPHA:g}; "
            f"{platform.processor() or platform.machine()}"
        )
    )
    for col in ("tracker", "mean ms / update", "worst ms", "GOSPA mean (m)", "tracks (true 200)", "id switches"):
        table.add_column(col, justify="right" if col != "tracker" else "left")
    for r in results:
        table.add_row(
            r.name, f"{np.mean(r.times_ms):.1f}", f"{np.max(r.times_ms):.1f}", f"{np.mean(r.gospa_m):.1f}",
            f"{np.mean(r.counts):.0f}", str(r.switches),
        )
    console.print(table)


if __name__ == "__main__":
    main()
