"""Closed-loop loiter radius: measure the radius an aircraft flies, command a corrected one.

An autopilot does not fly exactly the radius it is given: ArduPlane's L1 loiter flies a
commanded 200 m ``NAV_LOITER_UNLIM`` at about 219 m, PX4 at 198-202 m. The ground station
measures, per aircraft, the radius flown over each full lap on its circle and scales the
radius it commands so that the flown one comes out as planned:

* a lap (:func:`lap_radius`): walking back from the newest position, the angle swept about
  the planned centre is accumulated until it reaches 2 pi; the radius flown is the mean
  distance from the centre over those positions (positions come at a fixed rate and the
  speed on a circle is steady, so the mean over samples is the mean over the lap). A circle
  fitted to the same points (least squares, Kasa) is reported beside it: its centre shows
  whether the aircraft flies off-centre (wind) rather than wide.
* the correction (:func:`next_gain`): the gain ``g = commanded / planned`` of an aircraft
  is updated as ``g' = g * planned / flown``, i.e. the next command is
  ``planned * commanded / flown``. For an autopilot whose flown radius is a fixed multiple
  of the commanded one this lands in one step; otherwise it iterates, one lap per step.
  Within ``deadband`` (1%) of the planned radius the gain is kept. The gain is bounded to
  ``[gain_min, gain_max]`` (0.8 to 1.2): a controller's bias is a few per cent, and a larger
  error means wind, a mis-tune or an airframe that cannot turn that tight, which chasing
  would only hide (the caller reports it).
* the command (:func:`commanded_radius_m`): ``planned * g`` in whole metres, rounded up
  (ArduPilot stores the radius as a 16-bit integer). It may be below the airframe's
  ``turn_radius_min_m``: what matters is the radius flown, which is the planned one and
  never tighter than the minimum, because the planner never plans tighter.

Pure: arrays in, numbers out; no clock, no I/O.
"""

from __future__ import annotations

__all__ = ["Lap", "RadiusLoop", "commanded_radius_m", "lap_radius", "next_gain", "swept_rad"]

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True, kw_only=True)
class Lap:
    """One full lap measured about a circle's planned centre.

    Attributes
    ----------
    radius_m : float
        Mean distance of the lap's positions from the planned centre, m.
    fit_center_m : (float, float)
        Centre of the least-squares circle through the positions, ENU m.
    fit_radius_m : float
        Its radius, m.
    samples : int
        Positions in the lap.
    start : int
        Index of the lap's first position in the array given.
    """

    radius_m: float
    fit_center_m: tuple[float, float]
    fit_radius_m: float
    samples: int
    start: int


@dataclass(frozen=True, slots=True, kw_only=True)
class RadiusLoop:
    """Settings of the closed loop (``daemon.radius_correction`` and its bounds).

    Attributes
    ----------
    enabled : bool
    deadband : float
        Flown within this fraction of the planned radius: the gain is kept.
    gain_min, gain_max : float
        Bounds of commanded / planned.
    settle_rad : float
        Angle flown on the loiter before positions count (capture), rad.
    """

    enabled: bool = True
    deadband: float = 0.01
    gain_min: float = 0.8
    gain_max: float = 1.2
    settle_rad: float = math.pi / 2


def _swept(points_m: np.ndarray, center_m: tuple[float, float]) -> np.ndarray:
    """Absolute angle swept between consecutive points about the centre, rad, shape (n-1,)."""
    a = np.arctan2(points_m[:, 1] - center_m[1], points_m[:, 0] - center_m[0])
    d = np.diff(a)
    return np.abs(np.remainder(d + np.pi, 2.0 * np.pi) - np.pi)


def lap_radius(points_m: np.ndarray, center_m: tuple[float, float]) -> Lap | None:
    """The newest full lap of ``points_m`` about ``center_m``.

    Parameters
    ----------
    points_m : (n, 2) float
        Positions in time order, ENU m.
    center_m : (float, float)
        The planned centre, ENU m.

    Returns
    -------
    Lap or None
        None when the positions do not sweep a full turn (or are fewer than 8).
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    if len(pts) < 8 or not np.all(np.isfinite(pts)):
        return None
    swept = _swept(pts, center_m)
    total = np.cumsum(swept[::-1])  # swept back from the newest point
    k = int(np.searchsorted(total, 2.0 * math.pi))
    if k >= len(total):
        return None
    start = len(pts) - 2 - k
    lap = pts[start:]
    dist = np.hypot(lap[:, 0] - center_m[0], lap[:, 1] - center_m[1])
    # Kasa fit: x^2 + y^2 = 2 a x + 2 b y + c, radius sqrt(c + a^2 + b^2)
    m = np.column_stack([2.0 * lap[:, 0], 2.0 * lap[:, 1], np.ones(len(lap))])
    sol, *_ = np.linalg.lstsq(m, (lap**2).sum(axis=1), rcond=None)
    a, b, c = (float(v) for v in sol)
    fit_r = math.sqrt(max(c + a * a + b * b, 0.0))
    return Lap(radius_m=float(dist.mean()), fit_center_m=(a, b), fit_radius_m=fit_r, samples=len(lap), start=start)


def swept_rad(points_m: np.ndarray, center_m: tuple[float, float]) -> float:
    """Total angle swept about the centre by consecutive points, rad."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    return float(_swept(pts, center_m).sum()) if len(pts) >= 2 else 0.0


def next_gain(gain: float, planned_m: float, flown_m: float, loop: RadiusLoop = RadiusLoop()) -> float:
    """The aircraft's next gain (commanded / planned) after a lap flown at ``flown_m`` with ``gain``.

    ``gain * planned / flown``, bounded to ``[loop.gain_min, loop.gain_max]``; ``gain``
    itself when the lap is within ``loop.deadband`` of the plan.
    """
    if not (planned_m > 0.0 and flown_m > 0.0 and math.isfinite(flown_m)):
        return gain
    if abs(flown_m - planned_m) <= loop.deadband * planned_m:
        return gain
    return float(min(max(gain * planned_m / flown_m, loop.gain_min), loop.gain_max))


def commanded_radius_m(planned_m: float, gain: float) -> float:
    """The radius to command: ``planned * gain`` in whole metres, rounded up."""
    return float(math.ceil(planned_m * gain - 1e-9))
