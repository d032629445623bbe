"""A GMTI radar like a real one: a stand-off platform that reports dwells of detections.

The legacy sensor (:class:`sitl.gmti.GmtiSensor`) hands out track ids and full
velocities and sees through buildings.  This one reports what an airborne
ground moving target indicator radar reports (STANAG 4607 target reports), no
more:

Platform
    Flies its own orbit at ``platform_alt_m`` above the origin and
    ``platform_speed_m_s``, whatever the aircraft do.  The orbit's centre lies
    ``standoff_m`` from the area's centre at compass bearing
    ``standoff_bearing_deg`` (180: south of the area).  ``orbit: racetrack``:
    two straight legs of ``orbit_leg_m`` at right angles to the line towards
    the area (the near leg ``orbit_radius_m`` nearer than the centre, the far
    leg as much further), joined by half circles of ``orbit_radius_m``, flown
    near leg first (towards the right-hand side seen from the area);
    ``orbit: circle``: the same without legs.  At t = 0 the platform is at the
    start of the near leg.  Ground is flat (the ENU plane z = 0).

Detection, per dwell (one every ``revisit_s``)
    A target is detectable when the segment from it to the platform passes no
    building (the project's batched line of sight: buildings shadow targets at
    low grazing angles) and its radial speed ``|v . u|`` exceeds the minimum
    detectable velocity ``mdv_m_s``, where ``v`` is its ground velocity and
    ``u`` the unit line of sight from the platform (the clutter-referenced
    Doppler that an MTI radar sees after compensating its own motion, as
    STANAG 4607's "target velocity line-of-sight component"): stopped targets
    and targets moving at right angles to the line of sight sit in the clutter
    notch.  A detectable target is detected with probability ``pd``.

Measurement
    Slant range, azimuth (compass, clockwise from north) and range rate with
    independent Gaussian errors ``sigma_range_m``, ``sigma_azimuth_mrad``,
    ``sigma_range_rate_m_s``; the position is the measured range and azimuth
    projected onto the ground (ground range ``sqrt(R^2 - h^2)``), its
    covariance the range/azimuth covariance through the Jacobian of that
    projection at the measurement (long across the line of sight: 1 mrad at
    20 km is 20 m, against 10 m of range).

False alarms
    Poisson, mean ``false_alarms_per_km2`` times the area's km^2 per dwell,
    uniform over the area, with range rates of a uniform magnitude between
    ``mdv_m_s`` and ``false_alarm_speed_max_m_s`` (anything slower is
    suppressed by the same MTI filter) and either sign.

The dwell (:class:`gcs_planner.tracks.dwell.Dwell`) carries no track ids and no
full velocities; its detections are shuffled (the order says nothing about
which target is which).  Pure arithmetic on arrays: no library models a GMTI
radar's geometry this simply (Stone Soup's radar models measure in the
sensor's own coordinates but know neither building shadows nor an MTI
notch), so the few lines are written here.  Randomness comes from a
``numpy.random.Generator`` argument, time from a ``t_s`` argument.
"""

from __future__ import annotations

__all__ = ["GmtiRadar", "orbit_position"]

import math
from dataclasses import dataclass

import numpy as np

from gcs_planner.model import Area
from gcs_planner.planning.camera import LosFn
from gcs_planner.tracks.dwell import Dwell
from sitl.settings import GmtiSettings


def orbit_position(settings: GmtiSettings, area: Area, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The platform's position and velocity on its orbit.

    Parameters
    ----------
    settings : GmtiSettings
    area : Area
        The orbit is placed about its centre.
    t_s : float or (n,) float, s
        Time since the simulator started.

    Returns
    -------
    position_m : (3,) or (n, 3) float, ENU m
    velocity_m_s : (3,) or (n, 3) float, ENU m/s
    """
    t = np.asarray(t_s, dtype=float)
    scalar = t.ndim == 0
    t = t.reshape(-1)
    b = math.radians(settings.standoff_bearing_deg)
    u = np.array([math.sin(b), math.cos(b)])  # from the area's centre outwards
    w = np.array([u[1], -u[0]])  # along the legs
    c = np.asarray(area.center_m, dtype=float) + settings.standoff_m * u
    r = settings.orbit_radius_m
    leg = settings.orbit_leg_m if settings.orbit == "racetrack" else 0.0
    v = settings.platform_speed_m_s
    s = np.mod(v * t, 2.0 * leg + 2.0 * math.pi * r)[:, None]
    # four pieces: near leg (+w), turn about c + leg/2 w, far leg (-w), turn about c - leg/2 w
    phi1 = (s - leg) / r
    phi2 = (s - 2.0 * leg - math.pi * r) / r
    p_near = c - r * u + (s - 0.5 * leg) * w
    p_turn1 = c + 0.5 * leg * w + r * (-np.cos(phi1) * u + np.sin(phi1) * w)
    p_far = c + r * u + (0.5 * leg - (s - leg - math.pi * r)) * w
    p_turn2 = c - 0.5 * leg * w + r * (np.cos(phi2) * u - np.sin(phi2) * w)
    d_near = np.broadcast_to(w, p_near.shape)
    d_turn1 = np.sin(phi1) * u + np.cos(phi1) * w
    d_far = np.broadcast_to(-w, p_near.shape)
    d_turn2 = -np.sin(phi2) * u - np.cos(phi2) * w
    conds = [s < leg, s < leg + math.pi * r, s < 2.0 * leg + math.pi * r]
    pos = np.select(conds, [p_near, p_turn1, p_far], p_turn2)
    vel = v * np.select(conds, [d_near, d_turn1, d_far], d_turn2)
    n = len(t)
    pos3 = np.column_stack([pos, np.full(n, settings.platform_alt_m)])
    vel3 = np.column_stack([vel, np.zeros(n)])
    return (pos3[0], vel3[0]) if scalar else (pos3, vel3)


@dataclass(frozen=True, slots=True, kw_only=True)
class GmtiRadar:
    """The radar: settings, the area it scans and the city's line of sight.

    Attributes
    ----------
    settings : GmtiSettings
        The ``model: radar`` keys (``pd`` and ``revisit_s`` onwards).
    area : Area
        Scanned every dwell; false alarms fall inside it.
    los : LosFn
        ``blocked(origins (M, 3), targets (M, 3)) -> (M,) bool``.
    """

    settings: GmtiSettings
    area: Area
    los: LosFn

    def platform(self, t_s: float) -> np.ndarray:
        """(3,) ENU m: where the platform is at ``t_s``."""
        return orbit_position(self.settings, self.area, t_s)[0]

    def range_rates(self, t_s: float, positions_m: np.ndarray, velocities_m_s: np.ndarray) -> np.ndarray:
        """(m,) m/s: the targets' true range rates (ground velocity along the line of sight, positive receding)."""
        p = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        v = np.asarray(velocities_m_s, dtype=float).reshape(-1, 2)
        d = np.column_stack([p, np.zeros(len(p))]) - self.platform(t_s)
        return np.einsum("mk,mk->m", d[:, :2], v) / np.linalg.norm(d, axis=1)

    def detectable(self, t_s: float, positions_m: np.ndarray, velocities_m_s: np.ndarray) -> np.ndarray:
        """Which targets the radar can detect at ``t_s`` (before ``pd``).

        Parameters
        ----------
        t_s : float, s
        positions_m : (m, 2) float, ENU m
            On the ground (z = 0).
        velocities_m_s : (m, 2) float, ENU m/s

        Returns
        -------
        (m,) bool
            In line of sight of the platform and faster along it than ``mdv_m_s``.
        """
        p = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        if len(p) == 0:
            return np.zeros(0, bool)
        sensor = self.platform(t_s)
        fast = np.abs(self.range_rates(t_s, p, velocities_m_s)) > self.settings.mdv_m_s
        tgt = np.column_stack([p, np.zeros(len(p))])
        seen = ~np.asarray(self.los(np.broadcast_to(sensor, tgt.shape).copy(), tgt), dtype=bool)
        return fast & seen

    def dwell(self, t_s: float, positions_m: np.ndarray, velocities_m_s: np.ndarray, rng: np.random.Generator) -> Dwell:
        """One dwell over the true targets.

        Parameters
        ----------
        t_s : float, s
            The dwell's time (simulated seconds).
        positions_m : (m, 2) float, ENU m
        velocities_m_s : (m, 2) float, ENU m/s
        rng : numpy.random.Generator

        Returns
        -------
        Dwell
            Detections of targets and false alarms, shuffled, no ids, no full
            velocities; ``sensor_m`` the platform.
        """
        s = self.settings
        p = np.asarray(positions_m, dtype=float).reshape(-1, 2)
        v = np.asarray(velocities_m_s, dtype=float).reshape(-1, 2)
        m = len(p)
        sensor = self.platform(t_s)
        hit = self.detectable(t_s, p, v) & (rng.random(m) < s.pd)
        rr_true = self.range_rates(t_s, p[hit], v[hit]) if m else np.zeros(0)
        a = self.area
        area_km2 = (a.x_max_m - a.x_min_m) * (a.y_max_m - a.y_min_m) * 1e-6
        n_fa = int(rng.poisson(s.false_alarms_per_km2 * area_km2)) if s.false_alarms_per_km2 > 0 else 0
        fa_pos = rng.uniform([a.x_min_m, a.y_min_m], [a.x_max_m, a.y_max_m], (n_fa, 2))
        fa_rr = rng.uniform(s.mdv_m_s, s.false_alarm_speed_max_m_s, n_fa) * rng.choice([-1.0, 1.0], n_fa)
        k = int(hit.sum())
        # targets: measured in range, azimuth and range rate; false alarms are reported where they fall
        d = np.column_stack([p[hit], np.zeros(k)]) - sensor
        rng_m = np.linalg.norm(d, axis=1) + rng.normal(0.0, s.sigma_range_m, k)
        az = np.arctan2(d[:, 0], d[:, 1]) + rng.normal(0.0, s.sigma_azimuth_mrad * 1e-3, k)
        rr = rr_true + rng.normal(0.0, s.sigma_range_rate_m_s, k)
        fd = np.column_stack([fa_pos, np.zeros(n_fa)]) - sensor
        rng_m = np.concatenate([rng_m, np.linalg.norm(fd, axis=1)])
        az = np.concatenate([az, np.arctan2(fd[:, 0], fd[:, 1])])
        rr = np.concatenate([rr, fa_rr])
        h = float(sensor[2])
        ground = np.sqrt(np.maximum(rng_m**2 - h**2, 0.0))
        sin_a, cos_a = np.sin(az), np.cos(az)
        pos = sensor[:2] + ground[:, None] * np.column_stack([sin_a, cos_a])
        with np.errstate(divide="ignore", invalid="ignore"):
            dg = np.where(ground > 0, rng_m / ground, 0.0)  # d(ground range) / d(slant range)
        jac = np.empty((len(pos), 2, 2))
        jac[:, 0, 0], jac[:, 0, 1] = dg * sin_a, ground * cos_a
        jac[:, 1, 0], jac[:, 1, 1] = dg * cos_a, -ground * sin_a
        meas = np.diag([s.sigma_range_m**2, (s.sigma_azimuth_mrad * 1e-3) ** 2])
        cov = jac @ meas @ jac.transpose(0, 2, 1)
        order = rng.permutation(len(pos))
        return Dwell(
            t_s=float(t_s),
            positions_m=pos[order],
            position_cov_m2=cov[order],
            sensor_m=sensor,
            range_rate_m_s=rr[order],
            range_rate_sigma_m_s=np.full(len(pos), s.sigma_range_rate_m_s),
        )
