"""The plan runner's state machine: one plan at a time, the newest waiting request wins, errors handed back.

The worker-thread runner is driven with work that waits on an event the test
sets, so that what runs when is the test's choice; the inline runner (the
lock-step tests' double) is checked to keep the same contract.
"""

from __future__ import annotations

import threading
import time

from gcs_planner.app.plan_runner import InlinePlanRunner, PlanJob, PlanOutcome, ThreadPlanRunner


class _Log:
    """What the runner did, in order: ("prepare", label) and ("finish", label, value or error)."""

    def __init__(self) -> None:
        self.events: list[tuple] = []
        self.gates: dict[str, threading.Event] = {}

    def job(self, label: str, *, gated: bool = False, fail: bool = False, nothing: bool = False) -> PlanJob:
        gate = self.gates.setdefault(label, threading.Event())
        if not gated:
            gate.set()

        def work() -> str:
            assert gate.wait(10.0)
            if fail:
                raise RuntimeError(f"{label} failed")
            return f"plan {label}"

        def prepare():
            self.events.append(("prepare", label))
            return None if nothing else work

        def finish(o: PlanOutcome) -> None:
            self.events.append(("finish", o.label, o.value if o.error is None else repr(o.error)))

        return PlanJob(label=label, prepare=prepare, finish=finish)


def _poll_until(runner, cond, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "the runner did not get there"
        runner.poll()
        time.sleep(0.001)


def test_one_plan_at_a_time_and_the_newest_waiting_request_wins() -> None:
    log = _Log()
    runner = ThreadPlanRunner()
    runner.submit(log.job("a", gated=True))
    assert runner.running == "a" and runner.queued is None
    runner.submit(log.job("b"))
    runner.submit(log.job("c"))
    assert (runner.running, runner.queued, runner.superseded) == ("a", "c", 1)
    for _ in range(20):
        runner.poll()  # "a" still runs: nothing finishes, nothing else starts
    assert log.events == [("prepare", "a")]
    log.gates["a"].set()
    _poll_until(runner, lambda: ("finish", "c", "plan c") in log.events)
    # "c" took its inputs only when it started, after "a" was applied; "b" was never planned
    assert log.events == [("prepare", "a"), ("finish", "a", "plan a"), ("prepare", "c"), ("finish", "c", "plan c")]
    assert runner.running is None and runner.queued is None
    assert runner.close() is True


def test_an_error_is_handed_back_and_the_next_plan_runs() -> None:
    log = _Log()
    runner = ThreadPlanRunner()
    runner.submit(log.job("bad", gated=True, fail=True))
    runner.submit(log.job("good"))
    log.gates["bad"].set()
    _poll_until(runner, lambda: len(log.events) == 4)
    assert log.events[1] == ("finish", "bad", "RuntimeError('bad failed')")
    assert log.events[3] == ("finish", "good", "plan good")


def test_nothing_to_plan_leaves_the_runner_idle() -> None:
    log = _Log()
    for runner in (ThreadPlanRunner(), InlinePlanRunner()):
        log.events.clear()
        runner.submit(log.job("empty", nothing=True))
        assert runner.running is None
        runner.submit(log.job("next"))
        _poll_until(runner, lambda: ("finish", "next", "plan next") in log.events)
        assert log.events == [("prepare", "empty"), ("prepare", "next"), ("finish", "next", "plan next")]


def test_close_abandons_a_running_plan_or_waits_for_it() -> None:
    log = _Log()
    runner = ThreadPlanRunner()
    runner.submit(log.job("slow", gated=True))
    runner.submit(log.job("queued"))
    assert runner.close(wait_s=0.0) is False  # abandoned: never applied
    log.gates["slow"].set()
    time.sleep(0.05)
    runner.poll()
    runner.submit(log.job("late"))  # after close: ignored
    runner.poll()
    assert log.events == [("prepare", "slow")]
    assert runner.running is None and runner.queued is None

    waited = ThreadPlanRunner()
    waited.submit(log.job("short", gated=True))
    threading.Timer(0.05, log.gates["short"].set).start()
    assert waited.close(wait_s=5.0) is True
    assert log.events[-1] == ("finish", "short", "plan short")


def test_close_gives_up_waiting_after_wait_s() -> None:
    log = _Log()
    runner = ThreadPlanRunner()
    runner.submit(log.job("stuck", gated=True))
    t0 = time.monotonic()
    assert runner.close(wait_s=0.1) is False
    assert 0.1 <= time.monotonic() - t0 < 2.0
    log.gates["stuck"].set()  # its daemon thread ends on its own


def test_inline_runner_plans_in_submit_and_applies_in_poll() -> None:
    log = _Log()
    runner = InlinePlanRunner()
    runner.submit(log.job("a"))
    assert log.events == [("prepare", "a")] and runner.running == "a"  # computed, not yet applied
    runner.submit(log.job("b"))  # due while "a" awaits its poll: waits, as behind a running plan
    assert runner.queued == "b"
    runner.poll()  # applies "a", then plans "b"
    assert log.events == [("prepare", "a"), ("finish", "a", "plan a"), ("prepare", "b")]
    runner.poll()
    assert log.events[-1] == ("finish", "b", "plan b")
    runner.submit(log.job("bad", fail=True))
    runner.poll()
    assert log.events[-1] == ("finish", "bad", "RuntimeError('bad failed')")
    assert runner.close() is True
