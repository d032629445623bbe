"""The daemon's clock: wall time (times ``--speedup``) or the track feed's record times (``--clock feed``)."""

from __future__ import annotations

from dataclasses import replace
import socket
import threading
import time

import numpy as np
import pytest

from gcs_planner.config.loader import load_config
from gcs_planner.app.daemon import warning_key
from gcs_planner.errors import InputError
from gcs_planner.app.runtime import FeedClock, ScaledClock, build_daemon, make_clock
from gcs_planner.text import num, nums
from gcs_planner.tracks.feed import TrackIngest, open_track_source
from gcs_planner.tracks.tracker import MultiTargetTracker


class _Wall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_feed_clock_follows_the_feed_and_never_goes_back() -> None:
    wall = _Wall()
    c = FeedClock(rate=2.0, wall=wall)
    assert c() == 0.0
    wall.t += 1.0
    assert c() == pytest.approx(2.0)  # before any record: rate x wall
    assert c.observe(500.0) == pytest.approx(2.0)  # the first record anchors the feed's time at the reading
    for k in range(1, 11):  # the simulator runs 10x: a scan every 0.1 s of wall time
        wall.t += 0.1
        assert c() == pytest.approx(2.0 + k - 1 + 0.2)  # between records: rate x wall since the last one
        assert c.observe(500.0 + k) == pytest.approx(2.0 + k)
        assert c() == pytest.approx(2.0 + k)
    assert c.observe(509.5) == pytest.approx(11.5)  # a late record is stamped in the past ...
    assert c() == pytest.approx(12.0)  # ... and the clock does not go back
    wall.t += 5.0  # the feed falls silent: the clock goes on at its rate
    assert c() == pytest.approx(22.0)
    assert c.observe(511.0) == pytest.approx(13.0)  # the feed again, behind the extrapolation: the clock holds ...
    assert c() == pytest.approx(22.0)
    assert c.observe(522.0) == pytest.approx(24.0) and c() == pytest.approx(24.0)  # ... until the feed passes it
    # the simulator restarts (its time from zero): re-anchored, continuous
    assert c.observe(0.5) == pytest.approx(24.0) and c.reanchors == 1
    assert c.observe(1.5) == pytest.approx(25.0)
    before = c()
    assert c.observe(1.5 + 1e6) == pytest.approx(before) and c.reanchors == 2  # an absurd jump forwards too


def test_scaled_clock_and_bad_speedups() -> None:
    wall = _Wall()
    c = ScaledClock(10.0, wall=wall)
    wall.t += 1.5
    assert c() == pytest.approx(15.0)
    assert isinstance(make_clock("feed", speedup=3.0), FeedClock)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="--speedup"):
            ScaledClock(bad)
    with pytest.raises(InputError, match="--clock"):
        make_clock("sundial")


def test_warning_key_strips_measurements_and_keeps_identities() -> None:
    a = "vehicle 3: mission item 5 (command 16) item at (812, -40) m leaves the geofence by 123.0 m"
    b = "vehicle 3: mission item 6 (command 16) item at (790, -12) m leaves the geofence by 121.7 m"
    assert warning_key(a) == warning_key(b)
    assert warning_key(a) != warning_key(a.replace("vehicle 3", "vehicle 2"))
    assert warning_key("group 1: 4 target(s) inside buildings (ids 3, 8, 90, 91)") == warning_key(
        "group 1: 7 target(s) inside buildings (ids 5, 6, 7, 9, 10 ...)")
    assert warning_key("loiter circles of groups 0 and 2 overlap (centres 259 m apart)") != warning_key(
        "loiter circles of groups 0 and 1 overlap (centres 259 m apart)")


def test_numbers_never_show_a_negative_zero() -> None:
    assert [num(-0.3), num(-0.0), num(-0.04, ".1f"), num(-0.2, "+.0f"), num(-1.6), num(0.4, "+.0f")] == ["0", "0", "0.0", "+0", "-2", "+0"]
    assert nums((-0.2, 12.4, -7.0)) == "0, 12, -7"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
@pytest.mark.integration
def test_feed_clock_keeps_the_tracks_true_against_a_sitl_at_10x() -> None:
    """The SITL at 10x over real UDP: tracks age on the feed's time, not on the wall clock."""
    from sitl.endpoints import open_endpoints
    from sitl.gmti import open_feed
    from sitl.sim import Simulation, run

    speedup = 10.0
    config = load_config("configs/paper.yaml")
    scenario = config.scenario
    # the legacy sensor: a scan a second with ids, the feed of the track table this test replaced (issue 16)
    sitl = replace(config.runtime.sitl, gmti=replace(config.runtime.sitl.gmti, model="legacy"))
    sim = Simulation(scenario, sitl, world=True, speedup=speedup)
    mav, feed, control_feed = _free_port(), _free_port(), _free_port()
    open_endpoints(sim, listens=[f"udpin:127.0.0.1:{mav}"], layout="shared")
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed}"))
    sim.add_feed(open_feed(f"udp:127.0.0.1:{control_feed}"))
    clock = make_clock("feed")
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpout:127.0.0.1:{mav}"], tracks=f"udpin:127.0.0.1:{feed}", clock=clock)
    # the control: the same feed into a table aged on the wall clock (the daemon before --clock feed)
    t = config.runtime.tracks
    control_source = open_track_source(f"udpin:127.0.0.1:{control_feed}")
    control = TrackIngest(scenario.origin, MultiTargetTracker(t.tracker))
    stop = threading.Event()
    thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": speedup, "stop": stop}, daemon=True)
    thread.start()
    sizes: list[tuple[int, int]] = []
    try:
        wall_end = time.monotonic() + 25.0
        while sim.now_s < 60.0 and time.monotonic() < wall_end:
            daemon.step()
            now = time.monotonic()
            lines = control_source.poll(now)
            if lines:
                control.feed(lines, now)
            control.flush(now)
            if sim.now_s > 30.0:
                sizes.append((daemon.track_count(), control.tracker.count(now)))
            time.sleep(0.002)
    finally:
        stop.set()
        thread.join(10)
        daemon.close(grace_s=0.5)
        control_source.close()
        sim.close()
    assert sim.now_s >= 60.0, "the SITL kept its pace"
    n_targets = len(sim.truth().target_xy_m)  # inside and around the area
    ours, wall = np.array(sizes).T
    assert daemon.ingest.stats.detections > 5000
    # the wall clock would be about 54 s behind after 60 s at 10x; the feed clock lags by the feed's latency,
    # which a loaded machine stretches to most of a wall second (8.4 s simulated in one CI run)
    assert abs(clock() - sim.now_s) < 12.0, "the daemon's clock ran with the simulation, not the wall"
    print(f"targets {n_targets}; tracks with the feed clock {ours.min()}-{ours.max()}, with the wall clock {wall.min()}-{wall.max()}")
    assert ours.max() < 1.3 * n_targets, (ours.max(), n_targets)
    # the issue: the track table of the time held 350-530 on the wall clock; the tracker on the wall clock 298-392
    # (feed ids live tracks.timeout_s of wall time, ten times as long in simulated time)
    assert wall.max() > 1.3 * n_targets, "without the feed clock the tracker holds stale tracks"
