"""Running the maps: in this process, on local worker processes, or on a Dask cluster.

Every map is seeded on its own (:func:`.montecarlo.map_seed_sequence`), so the
results are the same, bit for bit, whatever runs them.  Results come back in
completion order through ``on_result`` (progress bars, files) and are returned
in map order.
"""

from __future__ import annotations

__all__ = ["MapJob", "run_jobs", "run_maps"]

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from gcs_planner.blas import single_blas_thread
from gcs_planner.errors import InputError
from gcs_planner.scenario import Scenario

from .montecarlo import MapResult, run_map
from .settings import MonteCarloSettings


def _run_one(base: Scenario, settings: MonteCarloSettings, index: int) -> MapResult:
    single_blas_thread()  # the workers share the cores; the map's products are small
    return run_map(base, settings, index, clock=time.perf_counter)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapJob:
    """One map to run: map ``index`` of the run ``settings`` over ``base`` (a sweep's cells are several runs)."""

    base: Scenario
    settings: MonteCarloSettings
    index: int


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
    indices = maps if maps is not None else range(settings.maps)
    jobs = [MapJob(base=base, settings=settings, index=i) for i in indices]
    return run_jobs(jobs, workers=workers, scheduler=scheduler,
                    on_result=None if on_result is None else (lambda _, r: on_result(r)))


def run_jobs(
    jobs: Sequence[MapJob],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_result: Callable[[int, MapResult], None] | None = None,
) -> list[MapResult]:
    """Run maps of several runs at once (all submitted together, so the workers stay busy).

    Parameters
    ----------
    jobs : sequence of MapJob
    workers, scheduler : as for :func:`run_maps`
    on_result : callable, optional
        Called with the job's position in ``jobs`` and its result as each completes.

    Returns
    -------
    list of MapResult
        In the order of ``jobs``.

    Raises
    ------
    InputError
        As :func:`run_maps`.
    """
    done: dict[int, MapResult] = {}

    def take(k: int, r: MapResult) -> None:
        done[k] = r
        if on_result is not None:
            on_result(k, r)

    if scheduler is not None:
        _run_dask(jobs, scheduler, take)
    else:
        n = (os.cpu_count() or 1) if workers is None else workers
        if n < 1:
            raise InputError(f"--workers must be at least 1, got {n}")
        n = min(n, max(1, len(jobs)))
        if n == 1:
            for k, job in enumerate(jobs):
                take(k, _run_one(job.base, job.settings, job.index))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
                futures = {pool.submit(_run_one, job.base, job.settings, job.index): k for k, job in enumerate(jobs)}
                for f in as_completed(futures):
                    take(futures[f], f.result())
    return [done[k] for k in range(len(jobs))]


def _run_dask(jobs: Sequence[MapJob], scheduler: str, take: Callable[[int, MapResult], None]) -> None:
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
        bases: dict[int, Any] = {}  # each scenario sent to the workers once
        for job in jobs:
            if id(job.base) not in bases:
                bases[id(job.base)] = client.scatter(job.base, broadcast=True)
        futures = {client.submit(_run_one, bases[id(job.base)], job.settings, job.index, pure=False): k
                   for k, job in enumerate(jobs)}
        for f in dask_completed(list(futures)):
            take(futures[f], f.result())
    finally:
        client.close()
