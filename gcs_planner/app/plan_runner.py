"""Planning off the daemon's I/O loop: one plan at a time, the newest request wins.

The daemon hands a plan to a :class:`PlanRunner` as a :class:`PlanJob`: a
``prepare`` callable, run on the I/O loop when the plan starts, that takes the
inputs (tracks, aircraft, the previous plan) and returns the work to run off
the loop (or None: nothing to plan), and a ``finish`` callable, run on the I/O
loop with the :class:`PlanOutcome` when the work is done (uploads, warnings,
the plan's JSON).

One plan runs at a time.  A job submitted while one runs waits; a newer job
submitted while one waits replaces it (:attr:`PlanRunner.superseded` counts
them): as its inputs are only taken when it starts, the plan that follows a
long one is planned from the newest tracks, the aircraft as they are then and
the plan just finished.

:class:`ThreadPlanRunner` runs the work in a worker thread (the real one);
:class:`InlinePlanRunner` runs it inside :meth:`~PlanRunner.submit` (the test
double of the lock-step tests: deterministic under a simulated clock).  Both
deliver outcomes only from :meth:`~PlanRunner.poll`, on the I/O loop.
"""

from __future__ import annotations

__all__ = ["InlinePlanRunner", "PlanJob", "PlanOutcome", "PlanRunner", "ThreadPlanRunner"]

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True, slots=True, kw_only=True)
class PlanOutcome:
    """How one plan's work ended.

    Attributes
    ----------
    label : str
        The job's label (the daemon: why it planned).
    value : Any
        What the work returned (None after an error).
    error : BaseException or None
        What the work raised.
    duration_s : float, s
        Wall time of the work.
    """

    label: str
    value: Any = None
    error: BaseException | None = None
    duration_s: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class PlanJob:
    """One plan to run.

    Attributes
    ----------
    label : str
    prepare : callable() -> (callable() -> Any) or None
        On the I/O loop, when the plan starts: the work (off the loop), or None.
    finish : callable(PlanOutcome)
        On the I/O loop, from :meth:`PlanRunner.poll`, when the work is done.
    """

    label: str
    prepare: Callable[[], Callable[[], Any] | None]
    finish: Callable[[PlanOutcome], None]


class PlanRunner(Protocol):
    """One plan at a time, off or on the I/O loop (module docstring)."""

    superseded: int

    @property
    def running(self) -> str | None:
        """The label of the plan being computed, or None."""

    @property
    def queued(self) -> str | None:
        """The label of the job waiting for it, or None."""

    def submit(self, job: PlanJob) -> None:
        """Start ``job`` now when idle, else queue it (replacing a queued one)."""

    def poll(self) -> None:
        """On the I/O loop: finish a plan that is done, then start the queued job."""

    def sibling(self, name: str) -> PlanRunner:
        """A new, idle runner of the same kind (``name``: its threads' name), for other work off the loop."""

    def close(self, *, wait_s: float = 0.0) -> bool:
        """Drop the queued job; wait at most ``wait_s`` for the running plan and finish it, else abandon it.

        With ``wait_s`` 0 a plan not yet delivered is abandoned (its ``finish``
        is never called).  Returns False when a plan was abandoned.  Later
        submissions are ignored.
        """


def _timed(label: str, work: Callable[[], Any]) -> PlanOutcome:
    t0 = time.perf_counter()
    try:
        value = work()
    except Exception as exc:  # noqa: BLE001 - handed to the daemon, which logs it and keeps running
        return PlanOutcome(label=label, error=exc, duration_s=time.perf_counter() - t0)
    return PlanOutcome(label=label, value=value, duration_s=time.perf_counter() - t0)


class _Runner:
    """The state machine both runners share: idle, running (one job), one queued."""

    def __init__(self) -> None:
        self.superseded = 0
        self._running: PlanJob | None = None
        self._queued: PlanJob | None = None
        self._closed = False

    @property
    def running(self) -> str | None:
        return self._running.label if self._running is not None else None

    @property
    def queued(self) -> str | None:
        return self._queued.label if self._queued is not None else None

    def submit(self, job: PlanJob) -> None:
        if self._closed:
            return
        if self._running is not None:
            if self._queued is not None:
                self.superseded += 1
            self._queued = job
            return
        self._start(job)

    def poll(self) -> None:
        outcome = self._take_done()
        if outcome is not None:
            job, self._running = self._running, None
            assert job is not None
            job.finish(outcome)
        if self._running is None and self._queued is not None and not self._closed:
            job, self._queued = self._queued, None
            self._start(job)

    def _start(self, job: PlanJob) -> None:
        work = job.prepare()
        if work is None:
            return
        self._running = job
        self._launch(job.label, work)

    def _launch(self, label: str, work: Callable[[], Any]) -> None:
        raise NotImplementedError

    def _take_done(self) -> PlanOutcome | None:
        raise NotImplementedError


class InlinePlanRunner(_Runner):
    """The test double: the work runs inside :meth:`submit` (or the :meth:`poll` that starts a queued job).

    Its outcome is delivered by the next :meth:`poll`; the daemon polls right
    after submitting, so a plan is made and applied in the step it is due in,
    deterministically.
    """

    def __init__(self) -> None:
        super().__init__()
        self._done: PlanOutcome | None = None

    def _launch(self, label: str, work: Callable[[], Any]) -> None:
        self._done = _timed(label, work)

    def sibling(self, name: str) -> InlinePlanRunner:
        return InlinePlanRunner()

    def _take_done(self) -> PlanOutcome | None:
        done, self._done = self._done, None
        return done

    def close(self, *, wait_s: float = 0.0) -> bool:
        self._closed = True
        self._queued = None
        if self._running is None:
            return True
        if wait_s > 0:
            self.poll()  # computed already: finished
            return True
        self._running = self._done = None
        return False


class ThreadPlanRunner(_Runner):
    """The work runs in a worker thread (a daemon thread per plan, its result a :class:`~concurrent.futures.Future`).

    The planner's numpy, SciPy and Embree calls release the GIL, so the I/O
    loop keeps its pace while a plan is computed (README, "The ground
    station").  A plan still running at :meth:`close` after ``wait_s`` is
    abandoned: its thread is a daemon thread, which does not hold up the
    process's exit, and its result is dropped.
    """

    def __init__(self, *, name: str = "gcs-plan") -> None:
        super().__init__()
        self._name = name
        self._future: Future[PlanOutcome] | None = None
        self.threads = 0

    def sibling(self, name: str) -> ThreadPlanRunner:
        return ThreadPlanRunner(name=name)

    def _launch(self, label: str, work: Callable[[], Any]) -> None:
        future: Future[PlanOutcome] = Future()
        future.set_running_or_notify_cancel()

        def target() -> None:
            try:
                future.set_result(_timed(label, work))
            except BaseException as exc:  # noqa: BLE001 - SystemExit, KeyboardInterrupt in the worker: the plan failed
                future.set_result(PlanOutcome(label=label, error=exc))

        self._future = future
        self.threads += 1
        threading.Thread(target=target, name=f"{self._name}-{self.threads}", daemon=True).start()

    def _take_done(self) -> PlanOutcome | None:
        f = self._future
        if f is None or not f.done():
            return None
        self._future = None
        return f.result()

    def close(self, *, wait_s: float = 0.0) -> bool:
        self._closed = True
        self._queued = None
        f = self._future
        if f is None:
            return True
        if wait_s > 0:
            try:
                f.result(timeout=wait_s)
            except TimeoutError:
                pass
            else:
                self.poll()
                return True
        self._future = None
        self._running = None  # abandoned: its thread ends on its own, its result is dropped
        return False
