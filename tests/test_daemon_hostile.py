"""Hostile input at a running ground station: 10,000 random datagrams while it plans.

The datagrams go, over real loopback UDP, to both the daemon's MAVLink port and
its track-feed port: random bytes, truncated and bit-flipped MAVLink frames,
and JSON that is almost a track record.  Planning must go on and the valid
tracks must be kept.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as M
from gcs_planner.app.runtime import build_daemon

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _garbage(rng: np.random.Generator, k: int) -> bytes:
    kind = k % 4
    if kind == 0:
        return rng.bytes(int(rng.integers(1, 300)))
    if kind == 1:  # a valid frame, then damaged
        mav = M.MAVLink(None, srcSystem=int(rng.integers(1, 255)), srcComponent=1)
        frame = bytearray(M.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav))
        frame[int(rng.integers(0, len(frame)))] ^= 0xFF
        return bytes(frame[: int(rng.integers(1, len(frame) + 1))])
    if kind == 2:
        return json.dumps({"v": 1, "kind": "detection", "t_s": float(rng.normal()), "lat_deg": rng.choice(["x", 1e9, None])}).encode()
    return b"\xfd" + rng.bytes(int(rng.integers(5, 40)))  # a MAVLink 2 start byte and noise


def test_ten_thousand_random_datagrams_while_planning() -> None:
    from sitl.gmti import open_feed
    from sitl.sim import Simulation, run

    config = load_config("configs/paper.yaml")
    scenario = config.scenario
    sim = Simulation(scenario, config.runtime.sitl, world=True, speedup=20.0)
    mav_port, feed_port = _free_port(), _free_port()
    sim.attach(PymavlinkLink(f"udpout:127.0.0.1:{mav_port}", source_system=1, source_component=1))
    sim.add_feed(open_feed(f"udp:127.0.0.1:{feed_port}"))
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpin:127.0.0.1:{mav_port}"], tracks=f"udpin:127.0.0.1:{feed_port}",
                          clock=lambda: sim.now_s)
    stop = threading.Event()
    sim_thread = threading.Thread(target=run, args=(sim,), kwargs={"speedup": 20.0, "stop": stop}, daemon=True)
    sim_thread.start()
    sent = [0]

    def flood() -> None:
        rng = np.random.default_rng(7)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for k in range(10_000):
                s.sendto(_garbage(rng, k), ("127.0.0.1", mav_port if k % 2 else feed_port))
                sent[0] += 1
                if k % 200 == 0:
                    time.sleep(0.005)

    try:
        end = time.monotonic() + 30
        while time.monotonic() < end and daemon.plans < 1:
            daemon.step()
            time.sleep(0.002)
        plans_before = daemon.plans
        tracks_before = daemon.track_count()
        attacker = threading.Thread(target=flood, daemon=True)
        attacker.start()
        t_flood = sim.now_s
        end = time.monotonic() + 60
        while time.monotonic() < end and (attacker.is_alive() or sim.now_s < t_flood + 70):
            daemon.step()
            time.sleep(0.001)
        attacker.join(5)
    finally:
        stop.set()
        sim_thread.join(10)
        daemon.fleet.close()
        daemon.source.close()
        sim.close()
    assert sent[0] == 10_000
    assert daemon.plans > plans_before, "planning went on during and after the flood"
    assert daemon.plan_errors == 0
    assert daemon.ingest.stats.malformed > 1000
    assert daemon.track_count() >= 0.8 * tracks_before, "the valid tracks were kept"
    assert daemon.fleet.links[0].stats.bad_frames > 100
    assert set(daemon.fleet.vehicles) >= {1, 2, 3}
    assert all(not r.lost for s, r in daemon.fleet.vehicles.items() if s in (1, 2, 3))
