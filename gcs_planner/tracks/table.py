"""The track table: the planner's picture of the targets, from GMTI reports.

Pure: reports and the current time in, :class:`~gcs_planner.model.Tracks` out.

* Reports with a track id update that track (the newest report wins when a
  batch repeats an id: de-duplication).
* Reports without an id are gated to the nearest existing track whose
  predicted position (constant velocity since its last update) lies within
  ``gate_m``; each track takes at most one report per batch; the rest start
  new tracks with ids from ``anonymous_id_base`` upwards.
* Tracks not updated for ``timeout_s`` are dropped (ageing).
"""

from __future__ import annotations

__all__ = ["TrackReport", "TrackTable", "TrackTableSettings"]

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..model import Tracks


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackTableSettings:
    """Ageing and gating.

    Attributes
    ----------
    timeout_s : float
        A track not updated for this long is dropped (config ``tracks.timeout_s``).
    gate_m : float
        Largest distance between a report without id and a track's prediction.
    anonymous_id_base : int
        First id given to tracks started from reports without id.
    """

    timeout_s: float = 10.0
    gate_m: float = 30.0
    anonymous_id_base: int = 1_000_000_000


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackReport:
    """One detection in local ENU metres.

    Attributes
    ----------
    t_s : float
        Detection time (the feed's clock, seconds).
    track_id : int or None
        The sensor's id, or None when it gives none.
    position_m : (float, float), ENU m
    velocity_m_s : (float, float), ENU m/s
    """

    t_s: float
    track_id: int | None
    position_m: tuple[float, float]
    velocity_m_s: tuple[float, float] = (0.0, 0.0)


class TrackTable:
    """Current tracks, updated batch by batch (mutable; owned by the daemon)."""

    def __init__(self, settings: TrackTableSettings = TrackTableSettings()) -> None:
        self.settings = settings
        self._t: dict[int, float] = {}
        self._p: dict[int, tuple[float, float]] = {}
        self._v: dict[int, tuple[float, float]] = {}
        self._next_anon = settings.anonymous_id_base
        self.duplicates = 0
        self.gated = 0

    def __len__(self) -> int:
        return len(self._t)

    def update(self, reports: list[TrackReport]) -> None:
        """Fold a batch of reports into the table."""
        named: dict[int, TrackReport] = {}
        anonymous: list[TrackReport] = []
        for r in reports:
            if r.track_id is None:
                anonymous.append(r)
                continue
            old = named.get(r.track_id)
            if old is not None:
                self.duplicates += 1
                if old.t_s > r.t_s:
                    continue
            named[r.track_id] = r
        for tid, r in named.items():
            if tid in self._t and self._t[tid] > r.t_s:
                self.duplicates += 1  # an older report arriving late
                continue
            self._store(tid, r)
        if anonymous:
            self._gate(anonymous)

    def _store(self, tid: int, r: TrackReport) -> None:
        self._t[tid] = r.t_s
        self._p[tid] = (float(r.position_m[0]), float(r.position_m[1]))
        self._v[tid] = (float(r.velocity_m_s[0]), float(r.velocity_m_s[1]))

    def _gate(self, reports: list[TrackReport]) -> None:
        ids = np.array(list(self._t), dtype=np.int64)
        rp = np.array([r.position_m for r in reports], dtype=float)
        matched: set[int] = set()
        if len(ids):
            t = np.array([self._t[i] for i in ids])
            p = np.array([self._p[i] for i in ids])
            v = np.array([self._v[i] for i in ids])
            rt = np.array([r.t_s for r in reports])
            pred = p[None, :, :] + v[None, :, :] * np.maximum(0.0, rt[:, None, None] - t[None, :, None])
            dist = np.linalg.norm(pred - rp[:, None, :], axis=2)  # (reports, tracks)
            cost = np.where(dist <= self.settings.gate_m, dist, 1e12)
            rows, cols = linear_sum_assignment(cost)
            for r_i, c_i in zip(rows.tolist(), cols.tolist(), strict=True):
                if dist[r_i, c_i] <= self.settings.gate_m:
                    self._store(int(ids[c_i]), reports[r_i])
                    matched.add(r_i)
                    self.gated += 1
        for i, r in enumerate(reports):
            if i not in matched:
                self._store(self._next_anon, r)
                self._next_anon += 1

    def prune(self, now_s: float) -> int:
        """Drop tracks older than ``timeout_s``; returns how many were dropped."""
        old = [tid for tid, t in self._t.items() if now_s - t > self.settings.timeout_s]
        for tid in old:
            del self._t[tid], self._p[tid], self._v[tid]
        return len(old)

    def tracks(self, now_s: float | None = None) -> Tracks:
        """The table as :class:`Tracks`, ids ascending; positions predicted to
        ``now_s`` when given (constant velocity), else as last reported."""
        ids = np.array(sorted(self._t), dtype=np.int64)
        if len(ids) == 0:
            return Tracks.empty()
        p = np.array([self._p[i] for i in ids.tolist()])
        v = np.array([self._v[i] for i in ids.tolist()])
        if now_s is not None:
            age = np.array([max(0.0, now_s - self._t[i]) for i in ids.tolist()])
            p = p + v * age[:, None]
        return Tracks(ids=ids, positions_m=p, velocities_m_s=v)
