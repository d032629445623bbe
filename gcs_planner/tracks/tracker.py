"""Multi-target tracker: radar dwells in, track estimates out.

A constant-velocity Kalman filter per track in local ENU metres (state
``x, y, vx, vy``), all tracks predicted and updated at once as arrays:

- **measurements**: a detection's position with its own covariance
  (``Dwell.position_cov_m2``), and its range rate (``Dwell.range_rate_m_s``)
  as a scalar extended-Kalman measurement ``h(x) = u . v``, ``u`` the unit
  line of sight from the radar (``Dwell.sensor_m``) to the target on the
  ground (the range rate is taken as ground referenced, the radar's own motion
  compensated, as STANAG 4607's velocity line-of-sight component is);
- **gating**: Mahalanobis distance of the innovation below the chi-square
  quantile of ``gate_probability`` (2 degrees of freedom, 3 with the range
  rate); the candidate pairs come from a KD-tree of the detections queried
  with each track's gate radius, so memory stays linear in targets;
- **association**: global nearest neighbour.  The cost of a pair is minus
  twice the log-likelihood ratio of "this detection is the track's" against
  "the track was missed and the detection is clutter" (Blackman & Popoli,
  *Design and Analysis of Modern Tracking Systems*, 1999, sec. 6.2), so a pair
  is taken only when it is likelier than a miss, and a coasting track whose
  uncertainty has grown wide does not feed on clutter.  The gated pairs are
  split into independent clusters (connected components); a cluster of one
  pair is taken as it is, the others are solved with
  :func:`scipy.optimize.linear_sum_assignment` (a missed-detection column per
  track);
- **initiation**: every detection left unassigned starts a tentative track at
  its position with a wide velocity prior (``initial_speed_sigma_m_s``),
  narrowed along the line of sight by the range rate; confirmation M of N
  (``confirm_m`` detections within the first ``confirm_n`` dwells) *and* a
  track score of at least ``confirm_score``; deletion of a tentative track
  that has not made it by its ``confirm_n``-th dwell.  The score is the
  sequential log-likelihood ratio of "a target" against "clutter that lined
  up" (Blackman & Popoli 1999, sec. 6.2; Wald's test): ``ln(pd g / lambda)``
  per detection of likelihood ``g`` under the track's prediction (range rate
  included), ``ln(1 - pd)`` per miss.  M of N alone confirms clutter that lines
  up: a new track's wide gate nearly always holds a second false alarm and
  the spread of its prediction often a third; the score tells them apart,
  since clutter falls anywhere in a gate and a target's detections near its
  prediction (measured in ``benchmarks/tracker.py`` and the tests: 41 false
  confirmed tracks in 20 dwells of 120 false alarms per km^2 with 3 of 5
  alone, none with the score);
- **coasting**: a confirmed track that is not detected (a target that stops
  and hides from the radar) is predicted on with a growing covariance and
  still reported, flagged coasting, for ``coast_s`` of feed time; then deleted.
  A young track (fewer than ``confirm_n`` detections) does not coast: missed
  more than ``confirm_n - confirm_m`` dwells in a row it is deleted, as
  clutter that lined up by chance mostly is;
- **stitching**: a target that turns or dashes off leaves its
  constant-velocity gate; its track coasts on while a new one forms on the
  target.  A track confirmed in a dwell continues the coasting track whose
  gate, widened by ``stitch_noise_m2_s3`` over the time since its last
  detection, holds it (one to one): it takes that id and the coasting track
  is deleted (GOSPA of ``benchmarks/tracker.py`` 270 -> 238 m);
- **opt-in**: a second association pass with a widened prediction for
  confirmed tracks the first pass left without a detection
  (``maneuver_noise_m2_s3``), and a stop hypothesis on a miss
  (``stop_probability``); both off by default (they gain little on the
  benchmark and make a track that pd misses take clutter at crossings);
- **feed ids**: a report with a track id (the legacy JSON feed) skips
  association and updates (or starts, confirmed) the track of that id, with
  its velocity when it gives one; it is kept ``feed_timeout_s`` without a
  report (``tracks.timeout_s``: the feed decides when a track is lost).

Time comes only from :attr:`Dwell.t_s` and the ``now_s`` arguments (the
feed's clock), never from the wall clock: a feed simulated at 20x ages tracks
at the feed's speed.

Written by hand, beside Stone Soup (the field's framework, the reference of
``benchmarks/tracker.py``): Stone Soup's components hold one state and one
hypothesis per Python object, and its GNN tracker takes far more than the
20 ms budget for one update of 200 targets and 50 false alarms (the benchmark
prints both); this module is the same method on arrays.

Pure: arrays and dataclasses in and out, no clock, no I/O.
"""

from __future__ import annotations

__all__ = ["MultiTargetTracker", "TrackEstimates"]

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, min_weight_full_bipartite_matching
from scipy.spatial import cKDTree
from scipy.stats import chi2

from ..model import Tracks
from ..settings import TrackerSettings
from .dwell import Dwell

#: span of the range rates of false alarms (uniform), m/s: their density in range rate is 1 / span
_CLUTTER_RANGE_RATE_SPAN_M_S = 60.0
_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TrackEstimates:
    """The tracker's confirmed tracks (coasting ones included), predicted to ``t_s``.

    Attributes
    ----------
    t_s : float, s
        The instant of the estimates (the feed's clock).
    ids : (n,) int
        Track ids: the feed's id for tracks it named, else the tracker's own
        (from ``TrackerSettings.id_base`` up).
    positions_m : (n, 2) float, ENU m
    velocities_m_s : (n, 2) float, ENU m/s
    covariances : (n, 4, 4) float
        State covariances, state ``(x, y, vx, vy)``: m^2, m^2/s and m^2/s^2 blocks.
    coasting : (n,) bool
        Not updated by the latest dwell: predicted on without a detection.
    since_update_s : (n,) float, s
        Time from the track's last detection to ``t_s``.
    """

    t_s: float
    ids: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray
    covariances: np.ndarray
    coasting: np.ndarray
    since_update_s: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def tracks(self) -> Tracks:
        """The planner's :class:`~gcs_planner.model.Tracks` of these estimates."""
        return Tracks(ids=self.ids, positions_m=self.positions_m, velocities_m_s=self.velocities_m_s)


def _predict(x: np.ndarray, p: np.ndarray, dt_s: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity prediction of states ``x (n, 4)``, covariances ``p (n, 4, 4)`` over ``dt_s (n,)``.

    Process noise: white-noise acceleration of power spectral density ``q``
    (m^2/s^3), Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to
    Tracking and Navigation*, 2001, sec. 6.2.2.
    """
    n = len(x)
    f = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    f[:, 0, 2] = f[:, 1, 3] = dt_s
    xp = x.copy()
    xp[:, :2] += x[:, 2:] * dt_s[:, None]
    qm = np.zeros((n, 4, 4))
    d3, d2 = q * dt_s**3 / 3.0, q * dt_s**2 / 2.0
    qm[:, 0, 0] = qm[:, 1, 1] = d3
    qm[:, 0, 2] = qm[:, 2, 0] = qm[:, 1, 3] = qm[:, 3, 1] = d2
    qm[:, 2, 2] = qm[:, 3, 3] = q * dt_s
    pp = f @ p @ f.transpose(0, 2, 1) + qm
    return xp, 0.5 * (pp + pp.transpose(0, 2, 1))


def _update(
    x: np.ndarray, p: np.ndarray, nu: np.ndarray, h: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kalman update of ``x (k, 4)``, ``p (k, 4, 4)`` with innovations ``nu (k, m)``, Jacobians ``h (k, m, 4)``, noise ``r (k, m, m)``.

    A measurement row of ``h`` that is zero, with a unit, uncorrelated
    variance in ``r``, is no measurement (how pairs without a range rate are
    padded).  Joseph form, so the covariance stays symmetric positive definite.
    """
    s = h @ p @ h.transpose(0, 2, 1) + r
    k = np.linalg.solve(s, h @ p).transpose(0, 2, 1)  # P H^T S^-1 (P and S symmetric)
    xn = x + np.einsum("kij,kj->ki", k, nu)
    a = np.eye(4) - k @ h
    pn = a @ p @ a.transpose(0, 2, 1) + k @ r @ k.transpose(0, 2, 1)
    return xn, 0.5 * (pn + pn.transpose(0, 2, 1))


def _range_rate_row(x: np.ndarray, sensor_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predicted range rates ``(k,)`` of states ``x (k, 4)`` and their Jacobian rows ``(k, 4)``.

    ``h = d . v / r``, ``d`` the ground offset from the radar, ``r`` the slant
    range (the target on the ground, z = 0).
    """
    d = x[:, :2] - sensor_m[:2]
    rng = np.sqrt(np.einsum("ki,ki->k", d, d) + sensor_m[2] ** 2)
    v = x[:, 2:]
    hv = np.einsum("ki,ki->k", d, v) / rng
    jac = np.empty((len(x), 4))
    jac[:, :2] = (v - hv[:, None] * d / rng[:, None]) / rng[:, None]
    jac[:, 2:] = d / rng[:, None]
    return hv, jac


def _mahalanobis2(s: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distances ``(k,)`` of ``nu (k, 2)`` under symmetric ``s (k, 2, 2)`` (closed form)."""
    a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
    x, y = nu[:, 0], nu[:, 1]
    return (c * x * x - 2.0 * b * x * y + a * y * y) / (a * c - b * b)


def _mahalanobis3(s: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances and log-determinants ``(k,)`` of ``nu (k, 3)`` under symmetric positive definite ``s (k, 3, 3)``.

    Closed form (cofactors): several times faster than batched LAPACK calls on small matrices.
    """
    a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 0, 2]
    d, e, f = s[:, 1, 1], s[:, 1, 2], s[:, 2, 2]
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    x, y, z = nu[:, 0], nu[:, 1], nu[:, 2]
    q = c00 * x * x + c11 * y * y + c22 * z * z + 2.0 * (c01 * x * y + c02 * x * z + c12 * y * z)
    return q / det, np.log(det)


def _max_eig2(c: np.ndarray) -> np.ndarray:
    """Largest eigenvalues ``(k,)`` of symmetric 2 x 2 matrices ``c (k, 2, 2)``."""
    a, b, d = c[:, 0, 0], c[:, 0, 1], c[:, 1, 1]
    return 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b**2)


class MultiTargetTracker:
    """Tracks from dwells (mutable; one per feed).

    Parameters
    ----------
    settings : TrackerSettings

    Attributes
    ----------
    dwells : int
        Dwells taken.
    out_of_order_dwells : int
        Dwells refused because they were older than the latest one taken
        (counted, so the feed can log them).
    """

    def __init__(self, settings: TrackerSettings = TrackerSettings()) -> None:
        self.settings = settings
        self.dwells = 0
        self.out_of_order_dwells = 0
        self._t_last = -math.inf
        self._next_id = settings.id_base
        self._gate = {m: float(chi2.ppf(settings.gate_probability, m)) for m in (2, 3)}
        pd = settings.detection_probability
        lam = settings.clutter_per_km2 * 1e-6
        # 2 ln((1 - pd) lambda / pd): the cost of a miss plus a false alarm, per measured dimension count
        self._miss = {
            2: 2.0 * math.log(max((1.0 - pd) * lam / pd, 1e-300)),
            3: 2.0 * math.log(max((1.0 - pd) * lam / _CLUTTER_RANGE_RATE_SPAN_M_S / pd, 1e-300)),
        }
        self._ids = np.zeros(0, np.int64)
        self._x = np.zeros((0, 4))
        self._p = np.zeros((0, 4, 4))
        self._t_update = np.zeros(0)
        self._hits = np.zeros(0, np.int64)
        self._age = np.zeros(0, np.int64)
        self._misses = np.zeros(0, np.int64)  # dwells in a row without a detection
        self._confirmed = np.zeros(0, bool)
        self._feed = np.zeros(0, bool)
        self._score = np.zeros(0)  # the track's log-likelihood ratio, target against clutter (sequential test)

    def __len__(self) -> int:
        """Tracks held, tentative ones included."""
        return len(self._ids)

    @property
    def time_s(self) -> float:
        """Time of the latest dwell taken (-inf before the first)."""
        return self._t_last

    # ------------------------------------------------------------------ output

    def estimates(self, now_s: float) -> TrackEstimates:
        """Confirmed and coasting tracks predicted to ``now_s`` (feed clock, s; not before the latest dwell)."""
        t, keep = self._reported(now_s)
        x, p = self._x[keep], self._p[keep]
        if self.dwells:
            x, p = _predict(x, p, np.full(len(x), t - self._t_last), self.settings.process_noise_m2_s3)
        pos, vel = x[:, :2].copy(), x[:, 2:].copy()
        since = t - self._t_update[keep]
        horizon = self.settings.coast_predict_s
        if horizon is not None:
            # a coasting track is reported predicted on its last velocity for at most ``coast_predict_s`` after its
            # last detection, then where it had got to, still: the constant-velocity mean is linear in time
            held = since > horizon
            pos[held] -= vel[held] * (since[held] - horizon)[:, None]
            vel[held] = 0.0
        for a in (pos, vel, p):
            a.setflags(write=False)
        return TrackEstimates(
            t_s=t,
            ids=self._ids[keep].copy(),
            positions_m=pos,
            velocities_m_s=vel,
            covariances=p,
            coasting=self._t_update[keep] < self._t_last,
            since_update_s=since,
        )

    def tracks(self, now_s: float) -> Tracks:
        """The planner's tracks: :meth:`estimates` as :class:`~gcs_planner.model.Tracks`."""
        return self.estimates(now_s).tracks()

    def count(self, now_s: float) -> int:
        """How many tracks :meth:`estimates` reports at ``now_s`` (confirmed, not expired)."""
        return int(np.count_nonzero(self._reported(now_s)[1]))

    def _reported(self, now_s: float) -> tuple[float, np.ndarray]:
        """The time reported at (not before the latest dwell) and which tracks are reported then."""
        t = max(float(now_s), self._t_last) if self.dwells else float(now_s)
        return t, self._confirmed & (t - self._t_update <= self._lifetime_s())

    def _lifetime_s(self) -> np.ndarray:
        """(tracks,) s: how long each track is kept without a report (``coast_s``; a feed id's ``feed_timeout_s``)."""
        return np.where(self._feed, self.settings.feed_timeout_s, self.settings.coast_s)

    # ------------------------------------------------------------------ input

    def update(self, dwell: Dwell) -> None:
        """Take one dwell: predict every track to ``dwell.t_s``, associate, update, start, confirm and delete.

        A dwell older than the latest one taken is refused and counted in
        :attr:`out_of_order_dwells`.
        """
        t = float(dwell.t_s)
        if t < self._t_last:
            self.out_of_order_dwells += 1
            return
        st = self.settings
        dt_s = t - self._t_last if self.dwells else 0.0
        if self.dwells:
            self._x, self._p = _predict(self._x, self._p, np.full(len(self._x), dt_s), st.process_noise_m2_s3)
        self._t_last = t
        self.dwells += 1
        expired = self._confirmed & (t - self._t_update > self._lifetime_s())
        if expired.any():
            self._keep(~expired)
        n_old = len(self._ids)
        own_old = ~self._feed.copy()

        has_id = dwell.track_ids > 0
        updated = self._update_feed(dwell, np.flatnonzero(has_id), t)
        anon = np.flatnonzero(~has_id)
        hit = np.zeros(len(self._ids), bool)
        hit[updated] = True
        hit[n_old:] = True  # started by a feed id in this dwell
        if len(anon):
            hit_anon, starts, gain = self._associate(dwell, anon, eligible=~hit, t=t)
            hit[hit_anon] = True
            self._score[hit_anon] += gain
            if st.maneuver_noise_m2_s3 > 0 and len(starts) and dt_s > 0:
                hit_m, starts, gain = self._associate_maneuvering(dwell, starts, ~hit & self._confirmed[: len(hit)], t, dt_s)
                hit[hit_m] = True
                self._score[hit_m] += gain
            self._start(dwell, starts, t)
        hit = np.concatenate([hit, np.ones(len(self._ids) - len(hit), bool)])
        # M of N: tracks that were there before this dwell and are the tracker's own
        old = np.zeros(len(self._ids), bool)
        old[:n_old] = own_old
        self._age[old] += 1
        self._hits[old & hit] += 1
        self._misses[old & hit] = 0
        self._misses[old & ~hit] += 1
        self._score[old & ~hit] += math.log(1.0 - st.detection_probability)
        if st.stop_probability > 0.0:
            self._stop(old & ~hit & self._confirmed)
        was = self._confirmed.copy()
        self._confirmed |= (self._hits >= st.confirm_m) & (self._score >= st.confirm_score)
        slack = st.confirm_n - st.confirm_m
        dead = ~self._confirmed & ((self._age - self._hits > slack) | (self._age >= st.confirm_n))
        if st.stitch_noise_m2_s3 > 0.0:
            dead |= self._stitch(self._confirmed & ~was & ~self._feed, was & ~hit & ~self._feed, t)
        # a young track (fewer than confirm_n detections) missed more than the M-of-N slack in a row
        # is more likely clutter that happened to line up than a target: it does not coast
        dead |= self._confirmed & ~self._feed & (self._hits < st.confirm_n) & (self._misses > slack)
        if dead.any():
            self._keep(~dead)

    # ------------------------------------------------------------------ internals

    def _keep(self, mask: np.ndarray) -> None:
        for name in ("_ids", "_x", "_p", "_t_update", "_hits", "_age", "_misses", "_confirmed", "_feed", "_score"):
            setattr(self, name, getattr(self, name)[mask])

    def _append(self, ids: np.ndarray, x: np.ndarray, p: np.ndarray, t: float, *, confirmed: bool, feed: bool) -> None:
        k = len(ids)
        self._ids = np.concatenate([self._ids, ids])
        self._x = np.concatenate([self._x, x])
        self._p = np.concatenate([self._p, p])
        self._t_update = np.concatenate([self._t_update, np.full(k, t)])
        self._hits = np.concatenate([self._hits, np.ones(k, np.int64)])
        self._age = np.concatenate([self._age, np.ones(k, np.int64)])
        self._misses = np.concatenate([self._misses, np.zeros(k, np.int64)])
        self._confirmed = np.concatenate([self._confirmed, np.full(k, confirmed)])
        self._feed = np.concatenate([self._feed, np.full(k, feed)])
        self._score = np.concatenate([self._score, np.zeros(k)])

    def _new_ids(self, k: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        return ids

    def _position_cov(self, dwell: Dwell, rows: np.ndarray) -> np.ndarray:
        """Detections' position covariances ``(k, 2, 2)``; the configured default where the dwell gives none."""
        r = np.array(dwell.position_cov_m2[rows])
        bad = ~np.isfinite(r).all(axis=(1, 2))
        r[bad] = np.eye(2) * self.settings.feed_position_sigma_m**2
        return r

    def _update_feed(self, dwell: Dwell, rows: np.ndarray, t: float) -> np.ndarray:
        """Reports with a feed id: update the track of that id (or start it, confirmed). Returns the updated tracks' indices."""
        if not len(rows):
            return np.zeros(0, np.int64)
        st = self.settings
        ids_all = dwell.track_ids[rows]
        # the newest report of an id in this dwell wins (the last one)
        _, last = np.unique(ids_all[::-1], return_index=True)
        rows = rows[len(rows) - 1 - last]
        ids = dwell.track_ids[rows]
        z = np.concatenate([dwell.positions_m[rows], dwell.velocities_m_s[rows]], axis=1)
        has_v = np.isfinite(z[:, 2:]).all(axis=1)
        r = np.zeros((len(rows), 4, 4))
        r[:, :2, :2] = self._position_cov(dwell, rows)
        r[:, 2:, 2:] = np.eye(2) * np.where(has_v, st.feed_velocity_sigma_m_s**2, 1.0)[:, None, None]
        hm = np.broadcast_to(np.eye(4), (len(rows), 4, 4)).copy()
        hm[~has_v, 2:, :] = 0.0
        z[~has_v, 2:] = 0.0

        order = np.argsort(self._ids, kind="stable")
        pos = np.searchsorted(self._ids[order], ids)
        pos_c = np.minimum(pos, max(len(order) - 1, 0))
        found = (pos < len(order)) & (self._ids[order][pos_c] == ids) if len(order) else np.zeros(len(ids), bool)
        idx = order[pos_c[found]] if len(order) else np.zeros(0, np.int64)
        if len(idx):
            nu = z[found] - np.einsum("kij,kj->ki", hm[found], self._x[idx])
            self._x[idx], self._p[idx] = _update(self._x[idx], self._p[idx], nu, hm[found], r[found])
            self._t_update[idx] = t
            self._confirmed[idx] = True
            self._feed[idx] = True
        new = ~found
        if new.any():
            x0 = np.where(has_v[new, None], z[new], np.concatenate([z[new, :2], np.zeros((new.sum(), 2))], axis=1))
            p0 = r[new].copy()
            p0[~has_v[new], 2:, 2:] = np.eye(2) * st.initial_speed_sigma_m_s**2
            self._append(ids[new].astype(np.int64), x0, p0, t, confirmed=True, feed=True)
        return idx

    def _range_rates(self, dwell: Dwell, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Detections' range rates, their sigmas and whether each is usable (reported, with a known sensor)."""
        rr = dwell.range_rate_m_s[rows]
        sig = dwell.range_rate_sigma_m_s[rows]
        ok = np.isfinite(rr) & np.isfinite(sig) & (sig > 0) & bool(np.isfinite(dwell.sensor_m).all())
        ok &= self.settings.range_rate != "ignore"
        return np.where(ok, rr, 0.0), np.where(ok, sig, 1.0), ok

    def _measurement(
        self, dwell: Dwell, x: np.ndarray, rows: np.ndarray, rr: np.ndarray, rr_sig: np.ndarray, rr_ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Innovations ``(k, 3)``, Jacobians ``(k, 3, 4)`` and noises ``(k, 3, 3)`` of detections ``rows`` against states ``x (k, 4)``.

        The third row is the range rate where ``rr_ok``, else padding (no measurement).
        """
        k = len(rows)
        h = np.zeros((k, 3, 4))
        h[:, 0, 0] = h[:, 1, 1] = 1.0
        r = np.zeros((k, 3, 3))
        r[:, :2, :2] = self._position_cov(dwell, rows)
        r[:, 2, 2] = np.where(rr_ok, rr_sig**2, 1.0)
        nu = np.zeros((k, 3))
        nu[:, :2] = dwell.positions_m[rows] - x[:, :2]
        if rr_ok.any():
            hv, jac = _range_rate_row(x, np.asarray(dwell.sensor_m, float))
            h[rr_ok, 2, :] = jac[rr_ok]
            nu[rr_ok, 2] = rr[rr_ok] - hv[rr_ok]
        return nu, h, r

    def _associate(self, dwell: Dwell, anon: np.ndarray, *, eligible: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """GNN of the id-less detections ``anon`` to the ``eligible`` tracks; updates the assigned ones.

        Returns the indices of the tracks updated, the detections (rows of the
        dwell) left to start tracks, and the updated tracks' score increments
        ``ln(pd g / lambda)`` (``g`` the detection's likelihood under the track's
        prediction, ``lambda`` the clutter density).
        """
        st = self.settings
        tracks = np.flatnonzero(eligible)
        if not len(tracks):
            return np.zeros(0, np.int64), anon, np.zeros(0)
        rr_all, sig_all, ok_all = self._range_rates(dwell, anon)
        r_pos = self._position_cov(dwell, anon)
        det_p = dwell.positions_m[anon]
        # candidate pairs: detections within each track's gate radius (a bound of the Mahalanobis gate)
        radius = np.sqrt(self._gate[3] * (_max_eig2(self._p[tracks, :2, :2]) + _max_eig2(r_pos).max()))
        hits = cKDTree(det_p).query_ball_point(self._x[tracks, :2], radius, return_sorted=False)
        counts = np.fromiter(map(len, hits), np.int64, len(hits))
        if not counts.sum():
            return np.zeros(0, np.int64), anon, np.zeros(0)
        ti = np.repeat(np.arange(len(tracks)), counts)  # index into tracks
        dj = np.fromiter(itertools.chain.from_iterable(hits), np.int64, int(counts.sum()))  # index into anon
        # the position's and the range rate's Mahalanobis distances (marginals) bound the full one
        # from below: cheap first cuts
        xs, ps = self._x[tracks], self._p[tracks]
        a = ps[:, 0, 0][ti] + r_pos[:, 0, 0][dj]  # gathers of components: no (pairs, 2, 2) temporaries
        b = ps[:, 0, 1][ti] + r_pos[:, 0, 1][dj]
        c = ps[:, 1, 1][ti] + r_pos[:, 1, 1][dj]
        ex = det_p[:, 0][dj] - xs[:, 0][ti]
        ey = det_p[:, 1][dj] - xs[:, 1][ti]
        keep = c * ex * ex - 2.0 * b * ex * ey + a * ey * ey <= self._gate[3] * (a * c - b * b)
        ti, dj = ti[keep], dj[keep]
        ok = ok_all[dj]
        if ok.any():
            hv, jac = _range_rate_row(xs[ti], np.asarray(dwell.sensor_m, float))
            s_rr = np.einsum("ki,kij,kj->k", jac, ps[ti], jac) + sig_all[dj] ** 2
            keep = ~ok | ((rr_all[dj] - hv) ** 2 <= self._gate[3] * s_rr)
            ti, dj, ok = ti[keep], dj[keep], ok[keep]
        xt, pt = xs[ti], ps[ti]
        nu, h, r = self._measurement(dwell, xt, anon[dj], rr_all[dj], sig_all[dj], ok)
        # S = H P H^T + R with H = [I 0; j] (rows 0, 1 the position, row 2 the range rate or padding), in closed form
        j = h[:, 2, :]
        pj = np.einsum("kij,kj->ki", pt, j)
        s = np.empty((len(ti), 3, 3))
        s[:, :2, :2] = pt[:, :2, :2] + r[:, :2, :2]
        s[:, :2, 2] = s[:, 2, :2] = pj[:, :2]
        s[:, 2, 2] = np.einsum("ki,ki->k", j, pj) + r[:, 2, 2]
        d2, logdet = _mahalanobis3(s, nu)
        dims = np.where(ok, 3, 2)
        gate = np.where(ok, self._gate[3], self._gate[2])
        cost = d2 + logdet + dims * _LOG_2PI + np.where(ok, self._miss[3], self._miss[2])
        good = (d2 <= gate) & (cost < 0.0)
        ti, dj, cost = ti[good], dj[good], cost[good]
        if not len(ti):
            return np.zeros(0, np.int64), anon, np.zeros(0)
        sel = _gnn(ti, dj, cost, len(tracks), len(anon))
        at, ad = ti[sel], dj[sel]
        # update the assigned tracks
        tr = tracks[at]
        x, p = self._x[tr], self._p[tr]
        ok_a = ok_all[ad] & (st.range_rate == "update")
        nu, h, r = self._measurement(dwell, x, anon[ad], rr_all[ad], sig_all[ad], ok_a)
        self._x[tr], self._p[tr] = _update(x, p, nu, h, r)
        self._t_update[tr] = t
        free = np.ones(len(anon), bool)
        free[ad] = False
        return tr, anon[free], math.log(1.0 - st.detection_probability) - 0.5 * cost[sel]

    def _stitch(self, new: np.ndarray, coasting: np.ndarray, t: float) -> np.ndarray:
        """Tracks confirmed in this dwell that continue a coasting track: they take its id, and it is deleted.

        A target that turns or dashes off leaves its track coasting on
        straight while a new track forms on it; once the new one is confirmed
        (so it is no clutter), it is matched one to one
        (``linear_sum_assignment`` on Mahalanobis distance plus log-determinant)
        to the coasting tracks whose positions, each widened by a white-noise
        acceleration of ``stitch_noise_m2_s3`` over the time since its last
        detection, gate it.  Returns the mask of the coasting tracks taken over.
        """
        out = np.zeros(len(self._ids), bool)
        ni, ci = np.flatnonzero(new), np.flatnonzero(coasting)
        if not len(ni) or not len(ci):
            return out
        dt = t - self._t_update[ci]
        q = self.settings.stitch_noise_m2_s3
        pc = self._p[ci, :2, :2] + (q * dt**3 / 3.0)[:, None, None] * np.eye(2)
        s = self._p[ni, None, :2, :2] + pc[None]  # (new, coasting, 2, 2)
        dp = self._x[ni, None, :2] - self._x[None, ci, :2]
        flat_s, flat_d = s.reshape(-1, 2, 2), dp.reshape(-1, 2)
        d2 = _mahalanobis2(flat_s, flat_d).reshape(len(ni), len(ci))
        det = (flat_s[:, 0, 0] * flat_s[:, 1, 1] - flat_s[:, 0, 1] ** 2).reshape(len(ni), len(ci))
        cost = np.where(d2 <= self._gate[2], d2 + np.log(det), 1e12)
        a, b = linear_sum_assignment(cost)
        ok = cost[a, b] < 1e12
        a, b = ni[a[ok]], ci[b[ok]]
        self._ids[a] = self._ids[b]
        out[b] = True
        return out

    def _stop(self, missed: np.ndarray) -> None:
        """Missed tracks: the target was missed, or it has stopped (and the radar cannot see a stopped target).

        The two hypotheses' mixture, moment matched (negative information):
        moving with weight ``w = (1 - pd)(1 - s) / ((1 - pd)(1 - s) + s)``
        (``s`` = ``stop_probability``), stopped (velocity zero, position as
        predicted) with ``1 - w``.  A target that hides is then coasted near
        where it vanished rather than carried on at its last velocity.
        """
        if not missed.any():
            return
        st = self.settings
        a = (1.0 - st.detection_probability) * (1.0 - st.stop_probability)
        w = a / (a + st.stop_probability)
        x, p = self._x[missed], self._p[missed]
        v = x[:, 2:].copy()
        # the position is the prediction's either way; the velocity is v (weight w) or 0
        p[:, 2:, :2] *= w
        p[:, :2, 2:] *= w
        p[:, 2:, 2:] = w * p[:, 2:, 2:] + w * (1.0 - w) * np.einsum("ki,kj->kij", v, v)
        x[:, 2:] *= w
        self._x[missed], self._p[missed] = x, p

    def _associate_maneuvering(
        self, dwell: Dwell, rows: np.ndarray, eligible: np.ndarray, t: float, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Second pass: confirmed tracks left without a detection, as targets that may have turned, against the detections left.

        Their prediction's covariance is widened by the white-noise
        acceleration of ``maneuver_noise_m2_s3`` over the revisit (a turn at a
        street corner, a dash for cover, which the first pass's low process
        noise does not cover); a detection taken updates the track from the
        widened covariance, so its velocity follows the turn.  The pairs cost
        what their (lower) likelihood says, so a detection that a
        non-maneuvering track explains is already gone and clutter must still
        beat a miss.  Returns as :meth:`_associate`.
        """
        tracks = np.flatnonzero(eligible & ~self._feed[: len(eligible)])
        if not len(tracks):
            return np.zeros(0, np.int64), rows, np.zeros(0)
        saved = self._p[tracks].copy()
        zero = np.zeros((len(tracks), 4))
        _, widen = _predict(zero, np.zeros((len(tracks), 4, 4)), np.full(len(tracks), dt_s), self.settings.maneuver_noise_m2_s3)
        self._p[tracks] += widen
        mask = np.zeros(len(self._ids), bool)
        mask[tracks] = True
        hit, left, gain = self._associate(dwell, rows, eligible=mask, t=t)
        missed = np.setdiff1d(tracks, hit)
        self._p[missed] = saved[np.searchsorted(tracks, missed)]
        return hit, left, gain

    def _start(self, dwell: Dwell, rows: np.ndarray, t: float) -> None:
        """Tentative tracks at the detections ``rows``: a wide velocity prior, narrowed along the line of sight by the range rate."""
        k = len(rows)
        if not k:
            return
        st = self.settings
        x = np.zeros((k, 4))
        x[:, :2] = dwell.positions_m[rows]
        p = np.zeros((k, 4, 4))
        p[:, :2, :2] = self._position_cov(dwell, rows)
        p[:, 2, 2] = p[:, 3, 3] = st.initial_speed_sigma_m_s**2
        rr, sig, ok = self._range_rates(dwell, rows)
        ok &= st.range_rate == "update"
        if ok.any():
            hv, jac = _range_rate_row(x[ok], np.asarray(dwell.sensor_m, float))
            m = int(ok.sum())
            h = np.zeros((m, 1, 4))
            h[:, 0, :] = jac
            x[ok], p[ok] = _update(x[ok], p[ok], (rr[ok] - hv)[:, None], h, (sig[ok] ** 2)[:, None, None])
        self._append(self._new_ids(k), x, p, t, confirmed=st.confirm_m <= 1, feed=False)


def _gnn(ti: np.ndarray, dj: np.ndarray, cost: np.ndarray, n_t: int, n_d: int) -> np.ndarray:
    """Global nearest neighbour on gated pairs (track ``ti``, detection ``dj``, ``cost < 0``; a miss costs 0).

    The pairs fall into independent clusters (connected components of the
    bipartite gating graph): a cluster of one pair is that pair; each other is
    solved with ``linear_sum_assignment`` on its own small matrix.
    Returns the indices of the assigned pairs (into ``ti``, ``dj``, ``cost``).
    """
    g = coo_matrix((np.ones(len(ti)), (ti, n_t + dj)), shape=(n_t + n_d, n_t + n_d))
    _, label = connected_components(g, directed=False)
    comp = label[ti]
    size = np.bincount(comp, minlength=label.max() + 1)
    single = size[comp] == 1
    out = [np.flatnonzero(single)]
    multi = np.flatnonzero(~single)
    if len(multi):
        order = multi[np.argsort(comp[multi], kind="stable")]
        cuts = np.flatnonzero(np.diff(comp[order])) + 1
        for block in np.split(order, cuts):
            rows, ri = np.unique(ti[block], return_inverse=True)
            cols, ci = np.unique(dj[block], return_inverse=True)
            nr, nc = len(rows), len(cols)
            if nr * (nc + nr) > _DENSE_CLUSTER_MAX:
                out.append(block[_sparse_assignment(ri, ci, cost[block], nr, nc)])
                continue
            c = np.full((nr, nc + nr), 1e12)
            c[ri, ci] = cost[block]
            pair = np.full((nr, nc), -1, np.int64)
            pair[ri, ci] = block
            c[np.arange(nr), nc + np.arange(nr)] = 0.0  # the track's miss
            a, b = linear_sum_assignment(c)
            real = b < nc
            real[real] &= c[a[real], b[real]] < 0.0
            out.append(pair[a[real], b[real]])
    return np.concatenate(out)


_DENSE_CLUSTER_MAX = 250_000  # elements of a cluster's dense matrix; beyond, the sparse solver


def _sparse_assignment(ri: np.ndarray, ci: np.ndarray, cost: np.ndarray, nr: int, nc: int) -> np.ndarray:
    """The cluster's assignment on its sparse gating graph: the indices of the pairs taken.

    Dense, a cluster of thousands of tracks (dense traffic, where the gates
    chain into one component) is a matrix of millions of elements solved in
    cubic time (0.5 s and 400 MB at 5,000 targets over 2.25 km^2, 4.6 s and
    1.7 GB at 10,000).  The same problem on the gated pairs alone, with a miss
    column per track: :func:`scipy.sparse.csgraph.min_weight_full_bipartite_matching`
    matches every track (to a detection or its miss), so a constant added to
    every edge, which keeps the weights positive as the sparse matrix needs,
    adds the same to every matching and leaves the optimum where it was.
    """
    shift = 1.0 - min(float(cost.min()), 0.0)
    rows = np.concatenate([ri, np.arange(nr)])
    cols = np.concatenate([ci, nc + np.arange(nr)])
    weights = np.concatenate([cost + shift, np.full(nr, shift)])
    graph = csr_matrix((weights, (rows, cols)), shape=(nr, nc + nr))
    _, match = min_weight_full_bipartite_matching(graph)
    pair = np.full(nr, -1, np.int64)
    taken = match[ri] == ci
    pair[ri[taken]] = np.flatnonzero(taken)
    real = (pair >= 0) & (match < nc)
    return pair[real]
