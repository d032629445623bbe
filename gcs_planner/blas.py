"""One BLAS thread per process, for the processes that run threads and processes of their own.

The products here are small and thin (directions to points, ``(k, 3) @ (3, m)``),
where OpenBLAS's own threads only add hand-offs; beside the daemon's planning
thread, the plan's loiter threads and the Monte Carlo's worker processes, they
compete for the same two cores and spin.  Measured on the 2-core machine (issue 17):
one (201, 3) @ (3, 3499) product took 0.7 ms on one BLAS thread, 2.7-22 ms on two
while other work ran.  :mod:`threadpoolctl` sets the limit at run time, which an
environment variable cannot once numpy is loaded (Dask's workers load it first).
"""

from __future__ import annotations

__all__ = ["single_blas_thread"]

import os

import numpy  # noqa: F401 - loads numpy's BLAS, so that the limit reaches it
import scipy.linalg  # noqa: F401 - and scipy's own
from threadpoolctl import threadpool_limits

_limits: object | None = None


def single_blas_thread() -> None:
    """Limit the BLAS libraries of this process to one thread each, for the rest of its life.

    Those loaded already are limited now; ``OPENBLAS_NUM_THREADS`` (when not
    set by the user) covers any loaded later.
    """
    global _limits
    if _limits is None:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        _limits = threadpool_limits(limits=1, user_api="blas")
