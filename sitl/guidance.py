"""Guidance like ArduPlane's (pure, vectorised over aircraft).

Lateral guidance is the L1 controller (Park, Deyst & How 2004, as used by
ArduPilot's AP_L1_Control): with ground speed ``V``, period ``T`` and damping
``zeta``, the L1 distance is ``L1 = zeta T V / pi`` and the lateral
acceleration demand ``a = 4 zeta^2 V^2 / L1 * sin(Nu)``, ``Nu`` the angle from
the velocity to the L1 reference point.

* Waypoint: track the line from A to B; the cross-track angle is capped at
  45 degrees; behind A (farther than L1 and within 45 degrees of the track's
  reverse, as ArduPilot) or 3 s of flight past B, head straight for it.
* Loiter: outside the circle a capture law steers toward the centre; on the
  circle a PD law on the radial error and radial speed (gains ``omega^2`` and
  ``2 zeta omega``, ``omega = 2 pi / T``) plus the centripetal term
  ``V_t^2 / r`` holds it; the capture law is used while it asks for less turn
  in the loiter direction than the circle law, as in update_loiter.

Signs: lateral acceleration is positive to the left (counter-clockwise in
ENU); loiter ``direction`` is ArduPilot's: +1 clockwise, -1 counter-clockwise.
The bank demand is ``phi = -atan(a / g)`` (aviation sign, positive right).

Altitude and speed: a TECS-like hold demands a climb rate proportional to the
height error (limited) and the target airspeed.
"""

from __future__ import annotations

__all__ = ["bank_from_lateral_accel", "climb_demand", "l1_loiter", "l1_waypoint"]

import numpy as np

from .dynamics import G_M_S2

_MAX_XTRACK_SIN = 0.7071


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def _l1_dist(speed: np.ndarray, period_s: np.ndarray, damping: np.ndarray) -> np.ndarray:
    return np.maximum(damping * period_s * speed / np.pi, 0.1)


def _toward(vx: np.ndarray, vy: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Angle (rad, positive left) from velocity (vx, vy) to direction (dx, dy)."""
    return np.arctan2(_cross(vx, vy, dx, dy), vx * dx + vy * dy)


def l1_waypoint(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    a_m: np.ndarray,
    b_m: np.ndarray,
    period_s: np.ndarray,
    damping: np.ndarray,
) -> np.ndarray:
    """Lateral acceleration demand to track the segment A -> B.

    Parameters
    ----------
    pos_m, vel_m_s, a_m, b_m : (n, 2) float, ENU m and m/s (ground velocity)
    period_s, damping : (n,) float

    Returns
    -------
    (n,) float, m/s^2, positive left
    """
    vx, vy, speed, l1, k_l1 = _l1_terms(vel_m_s, period_s, damping)
    ab = b_m - a_m
    ab_len = np.hypot(ab[:, 0], ab[:, 1])
    to_b = b_m - pos_m
    degenerate = ab_len < 1e-3
    ux = np.where(degenerate, to_b[:, 0], ab[:, 0]) / np.maximum(np.where(degenerate, np.hypot(to_b[:, 0], to_b[:, 1]), ab_len), 1e-9)
    uy = np.where(degenerate, to_b[:, 1], ab[:, 1]) / np.maximum(np.where(degenerate, np.hypot(to_b[:, 0], to_b[:, 1]), ab_len), 1e-9)
    rel = pos_m - a_m
    along = rel[:, 0] * ux + rel[:, 1] * uy
    xtrack = _cross(ux, uy, rel[:, 0], rel[:, 1])  # > 0: left of the track
    nu1 = np.arcsin(np.clip(xtrack / l1, -_MAX_XTRACK_SIN, _MAX_XTRACK_SIN))
    nu2 = _toward(ux, uy, vx, vy)  # > 0: velocity points left of the track
    nu_track = -(nu1 + nu2)
    dist_a = np.hypot(rel[:, 0], rel[:, 1])
    # behind A: within 45 degrees of the track's reverse and farther than L1 (AP_L1_Control's +-135 degree arc)
    behind_a = (dist_a > l1) & (along < -_MAX_XTRACK_SIN * np.maximum(dist_a, 1.0))
    past_b = along > ab_len + 3.0 * speed
    nu_a = _toward(vx, vy, -rel[:, 0], -rel[:, 1])
    nu_b = _toward(vx, vy, to_b[:, 0], to_b[:, 1])
    nu = np.where(behind_a, nu_a, np.where(past_b | degenerate, nu_b, nu_track))
    nu = np.clip(nu, -np.pi / 2, np.pi / 2)
    return k_l1 * speed**2 / l1 * np.sin(nu)


def _l1_terms(vel_m_s: np.ndarray, period_s: np.ndarray, damping: np.ndarray) -> tuple[np.ndarray, ...]:
    """Ground velocity components, speed, L1 distance and the L1 gain ``4 zeta^2``."""
    vx, vy = vel_m_s[:, 0], vel_m_s[:, 1]
    speed = np.maximum(np.hypot(vx, vy), 0.1)
    return vx, vy, speed, _l1_dist(speed, period_s, damping), 4.0 * damping**2


def l1_loiter(
    pos_m: np.ndarray,
    vel_m_s: np.ndarray,
    center_m: np.ndarray,
    radius_m: np.ndarray,
    direction: np.ndarray,
    period_s: np.ndarray,
    damping: np.ndarray,
) -> np.ndarray:
    """Lateral acceleration demand to capture and hold a loiter circle.

    Parameters
    ----------
    pos_m, vel_m_s, center_m : (n, 2) float, ENU m and m/s (ground velocity)
    radius_m : (n,) float, m, positive
    direction : (n,) float, +1 clockwise, -1 counter-clockwise
    period_s, damping : (n,) float

    Returns
    -------
    (n,) float, m/s^2, positive left
    """
    vx, vy, speed, l1, k_l1 = _l1_terms(vel_m_s, period_s, damping)
    omega = 2.0 * np.pi / period_s
    kx = omega**2
    kv = 2.0 * damping * omega
    rel = pos_m - center_m
    dist = np.hypot(rel[:, 0], rel[:, 1])
    near = dist < 0.1
    rx = np.where(near, vx / speed, rel[:, 0] / np.maximum(dist, 1e-9))
    ry = np.where(near, vy / speed, rel[:, 1] / np.maximum(dist, 1e-9))
    # capture: steer toward the centre
    nu_cap = np.clip(_toward(vx, vy, -rx, -ry), -np.pi / 2, np.pi / 2)
    acc_cap = k_l1 * speed**2 / l1 * np.sin(nu_cap)
    # circle: PD on radial error plus centripetal term; toward the centre is
    # a right turn when flying clockwise
    radial_speed = vx * rx + vy * ry
    err = dist - radius_m
    tangential = direction * (vx * ry - vy * rx)
    pd = err * kx + radial_speed * kv
    pd = np.where(tangential < 0.0, np.maximum(pd, 0.0), pd)
    ctr = tangential**2 / np.maximum(0.5 * radius_m, radius_m + err)
    acc_circ = -direction * (pd + ctr)
    use_capture = (err > 0.0) & (direction * acc_cap > direction * acc_circ)
    return np.where(use_capture, acc_cap, acc_circ)


def bank_from_lateral_accel(accel_m_s2: np.ndarray, roll_max_rad: float) -> np.ndarray:
    """Bank demand (rad, positive right) for a lateral acceleration (positive left)."""
    return np.clip(-np.arctan(accel_m_s2 / G_M_S2), -roll_max_rad, roll_max_rad)


def climb_demand(alt_m: np.ndarray, alt_target_m: np.ndarray, *, gain_1_s: float = 0.3, climb_max_m_s: float = 5.0, sink_max_m_s: float = 5.0) -> np.ndarray:
    """Climb-rate demand (m/s) of the altitude hold."""
    return np.minimum(np.maximum(gain_1_s * (alt_target_m - alt_m), -sink_max_m_s), climb_max_m_s)
