"""Shared fixtures: the real autopilot SITLs (see tests/autopilots.py)."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from autopilots import RunningAutopilot, running, start_arduplane, start_px4

# property tests draw the same examples every run (CI is reproducible: a red run is a real one, and reruns the
# same way); GCS_HYPOTHESIS_PROFILE=explore draws new ones each run, to look for more
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("GCS_HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session", autouse=True)
def _mission_record_in_tmp(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Every ground station of the run (and `gcs-planner` subprocesses) keeps its mission record
    (daemon.mission_record's default, $XDG_STATE_HOME/gcs-planner/missions.json) in a temporary folder,
    never in the user's state folder."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("XDG_STATE_HOME", str(tmp_path_factory.mktemp("xdg-state")))
        yield


@pytest.fixture(autouse=True)
def _logging_as_it_was() -> Iterator[None]:
    """Tests that run the CLI in-process (``main([...])``) route the logs to that test's captured stderr
    (``setup_logging``); the root logger's handlers and the project's levels are put back after each test,
    so that a module's background thread (the web map's demo) never logs into a closed stream."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    levels = {name: logging.getLogger(name).level for name in ("gcs_planner", "sitl")}
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    for name, lv in levels.items():
        logging.getLogger(name).setLevel(lv)


@pytest.fixture
def arduplane_sitl(tmp_path: Path) -> Iterator[RunningAutopilot]:
    """ArduPlane SITL from ``GCS_ARDUPLANE_SITL``, with a heartbeat and a 3-D fix (skips when unset)."""
    yield from running(start_arduplane, tmp_path / "arduplane")


@pytest.fixture
def px4_sitl(tmp_path: Path) -> Iterator[RunningAutopilot]:
    """PX4 SITL (SIH fixed-wing 10041) from ``GCS_PX4_SITL``, with a heartbeat and a 3-D fix (skips when unset)."""
    yield from running(start_px4, tmp_path / "px4")
