"""GOSPA: the generalised optimal sub-pattern assignment metric between two point sets.

Rahmathullah, Garcia-Fernandez & Svensson, "Generalized optimal sub-pattern
assignment metric", FUSION 2017: for estimates ``X`` and truths ``Y``
(``|X| <= |Y|``, else swap them),

    d(X, Y) = ( min_pi  sum_i min(|x_i - y_pi(i)|, c)^p  +  c^p / alpha * (|Y| - |X|) )^(1/p)

with cut-off ``c`` (m), order ``p`` and ``alpha`` in (0, 2].  With ``alpha = 2``
(the usual choice, and Stone Soup's) it splits into localisation errors of
the pairs assigned (closer than ``c``), missed truths and false estimates, each
costing ``c^p / 2``.

Vectorised: one distance matrix and :func:`scipy.optimize.linear_sum_assignment`
(Stone Soup's ``GOSPAMetric`` computes the same from lists of ``State`` objects;
``tests/test_gospa.py`` checks the two agree).  Pure.
"""

from __future__ import annotations

__all__ = ["Gospa", "gospa"]

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Gospa:
    """GOSPA of one instant.

    Attributes
    ----------
    distance : float, m
        The metric.
    localisation : float, m^p
        Sum of ``d^p`` over the pairs assigned (distance below ``c``).
    missed : int
        Truths without an estimate within ``c``.
    false : int
        Estimates without a truth within ``c``.
    truth_to_estimate : (m,) int
        For each truth, the index of its estimate (within ``c``), or -1.
    """

    distance: float
    localisation: float
    missed: int
    false: int
    truth_to_estimate: np.ndarray


def gospa(estimates_m: np.ndarray, truths_m: np.ndarray, *, c: float, p: float = 2.0, alpha: float = 2.0) -> Gospa:
    """GOSPA between estimated and true positions.

    Parameters
    ----------
    estimates_m : (n, d) float, m
    truths_m : (m, d) float, m
    c : float, m
        Cut-off distance (> 0).
    p : float
        Order (>= 1).
    alpha : float
        Cardinality mismatch weight, in (0, 2].

    Returns
    -------
    Gospa
    """
    if not c > 0:
        raise ValueError(f"GOSPA cut-off c {c!r} must be positive")
    if not p >= 1:
        raise ValueError(f"GOSPA order p {p!r} must be at least 1")
    if not 0 < alpha <= 2:
        raise ValueError(f"GOSPA alpha {alpha!r} must be in (0, 2]")
    x = np.asarray(estimates_m, float)
    y = np.asarray(truths_m, float)
    n, m = len(x), len(y)
    t2e = np.full(m, -1, np.int64)
    if n == 0 or m == 0:
        total = c**p / alpha * (n + m)
        return Gospa(distance=float(total ** (1 / p)), localisation=0.0, missed=m, false=n, truth_to_estimate=t2e)
    cost = np.minimum(cdist(y, x), c) ** p  # (m, n)
    ti, ei = linear_sum_assignment(cost)
    assigned = cost[ti, ei]
    total = float(assigned.sum() + c**p / alpha * abs(n - m))
    close = assigned < c**p
    t2e[ti[close]] = ei[close]
    n_close = int(close.sum())
    return Gospa(
        distance=total ** (1 / p),
        localisation=float(assigned[close].sum()),
        missed=m - n_close,
        false=n - n_close,
        truth_to_estimate=t2e,
    )
