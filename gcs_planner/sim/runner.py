"""Running the maps: in this process, on local worker processes, or on a Dask cluster.

Every map is seeded on its own (:func:`.montecarlo.map_seed_sequence`), so the
results are the same, bit for bit, whatever runs them.  Results come back in
completion order through ``on_result`` (progress bars, files) and are returned
in map order.
"""

from __future__ import annotations

__all__ = ["run_maps"]

import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed

from gcs_planner.errors import InputError
from gcs_planner.scenario import Scenario

from .montecarlo import MapResult, run_map
from .settings import MonteCarloSettings


def _run_one(base: Scenario, settings: MonteCarloSettings, index: int) -> MapResult:
    return run_map(base, settings, index, clock=time.perf_counter)


def run_maps(
    base: Scenario,
    settings: MonteCarloSettings,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_result: Callable[[MapResult], None] | None = None,
    maps: range | None = None,
) -> list[MapResult]:
    """Run the maps of a Monte Carlo.

    Parameters
    ----------
    base : Scenario
    settings : MonteCarloSettings
    workers : int, optional
        Local worker processes (default: the CPU count); 1 runs in this process.
        Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://HOST:8786``); needs
        the ``dask`` extra (``pip install 'gcs-planner[dask]'``).
    on_result : callable, optional
        Called with every map's result as it completes.
    maps : range, optional
        The map indices to run (default ``range(settings.maps)``).

    Returns
    -------
    list of MapResult
        In map order.

    Raises
    ------
    InputError
        ``workers`` below 1, Dask missing, or the scheduler unreachable.
    """
    indices = list(maps if maps is not None else range(settings.maps))
    done: dict[int, MapResult] = {}

    def take(r: MapResult) -> None:
        done[r.index] = r
        if on_result is not None:
            on_result(r)

    if scheduler is not None:
        _run_dask(base, settings, indices, scheduler, take)
    else:
        n = (os.cpu_count() or 1) if workers is None else workers
        if n < 1:
            raise InputError(f"--workers must be at least 1, got {n}")
        n = min(n, max(1, len(indices)))
        if n == 1:
            for i in indices:
                take(_run_one(base, settings, i))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
                futures = [pool.submit(_run_one, base, settings, i) for i in indices]
                for f in as_completed(futures):
                    take(f.result())
    return [done[i] for i in indices]


def _run_dask(
    base: Scenario, settings: MonteCarloSettings, indices: list[int], scheduler: str, take: Callable[[MapResult], None]
) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise InputError("--scheduler needs dask distributed: pip install 'gcs-planner[dask]'") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    try:
        base_f = client.scatter(base, broadcast=True)
        futures = client.map(_run_one, [base_f] * len(indices), [settings] * len(indices), indices, pure=False)
        for f in dask_completed(futures):
            take(f.result())
    finally:
        client.close()
