"""Simulated time and how it is paced against the wall clock.

The simulator owns its time (:class:`SimClock`, advanced one fixed step at a
time); every protocol timeout in the SITL runs on it, as ArduPilot SITL's
timers run on simulated time.  A pacer decides how simulated time relates to
wall time:

* :class:`RealTimePacer` - ``speedup`` simulated seconds per wall second (1 is
  real time); when the simulator falls behind it runs flat out and reports it.
* lock-step - no pacer at all: the caller (a test) advances the simulation
  explicitly with ``Simulation.advance(seconds)``.
"""

from __future__ import annotations

__all__ = ["Clock", "RealTimePacer", "SimClock"]

import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    """Anything that tells the simulated time."""

    def now_s(self) -> float: ...


class SimClock:
    """Simulated time, advanced by whole steps (mutable)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = start_s

    def now_s(self) -> float:
        return self._t

    def advance(self, dt_s: float) -> float:
        """Advance by ``dt_s`` and return the new time."""
        self._t += dt_s
        return self._t


class RealTimePacer:
    """Keeps simulated time at ``speedup`` times wall time.

    Parameters
    ----------
    speedup : float
        Simulated seconds per wall second.
    wall : callable() -> float
        Monotonic wall clock (injectable for tests).
    sleep : callable(float)
    """

    def __init__(
        self,
        speedup: float = 1.0,
        *,
        wall: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = speedup
        self._wall = wall
        self._sleep = sleep
        self._anchor: tuple[float, float] | None = None
        self.lag_s = 0.0

    def wait(self, sim_time_s: float) -> None:
        """Sleep until the wall clock catches up with ``sim_time_s``."""
        now = self._wall()
        if self._anchor is None:
            self._anchor = (now, sim_time_s)
            return
        wall0, sim0 = self._anchor
        target = wall0 + (sim_time_s - sim0) / self.speedup
        ahead = target - now
        if ahead > 0:
            self._sleep(ahead)
            self.lag_s = 0.0
        else:
            self.lag_s = -ahead * self.speedup
            if -ahead > 1.0:  # hopelessly behind: re-anchor rather than sprint for ever
                self._anchor = (now, sim_time_s)
