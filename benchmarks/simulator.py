"""Benchmark of the built-in SITL: simulated seconds per wall second in lock-step.

    python benchmarks/simulator.py [--vehicles 3 10] [--seconds 60] [--rate 10] [--world]

Each vehicle runs at 50 Hz with its telemetry streams raised to ``--rate`` Hz
(REQUEST_DATA_STREAM ALL, as a ground station asks) and sent over a real UDP
socket on loopback.  Targets: issue 5 asks for >= 100x real time for 3
vehicles and >= 20x for 10 (one core).  Prints one line per case; the best of
``--repeat`` runs is reported (the machine is shared).
"""

from __future__ import annotations

import argparse
import socket
import time

# this file is named like the package it measures: keep its folder off the path

from gcs_planner.config.loader import load_scenario
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from sitl.settings import SitlSettings
from sitl.sim import Simulation


def measure(vehicles: int, seconds: float, rate_hz: float, world: bool) -> tuple[float, int]:
    scenario = load_scenario("configs/paper.yaml")
    sim = Simulation(scenario, SitlSettings(), vehicles=vehicles, world=world)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    for i, sysid in enumerate(sim.sysids()):
        sim.attach(PymavlinkLink(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1), [i])
    sim.advance(1.0)  # the links have sent: their ephemeral ports exist
    codec = m.MAVLink(None, srcSystem=255, srcComponent=190)
    for (link, _), sysid in zip(sim._inputs, sim.sysids(), strict=True):
        req = m.MAVLink_request_data_stream_message(sysid, 1, m.MAV_DATA_STREAM_ALL, int(rate_hz), 1)
        sink.sendto(req.pack(codec), ("127.0.0.1", link.address[1]))
    sim.advance(1.0)
    sent0 = sum(link.stats.sent for link, _ in sim._inputs)
    t0 = time.perf_counter()
    sim.advance(seconds)
    wall = time.perf_counter() - t0
    sent = sum(link.stats.sent for link, _ in sim._inputs) - sent0
    sim.close()
    sink.close()
    return seconds / wall, sent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, nargs="+", default=[3, 10])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--rate", type=float, default=10.0, help="telemetry rate per stream, Hz")
    p.add_argument("--world", action="store_true", help="also simulate the targets and GMTI sensor")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    for n in args.vehicles:
        best = max(measure(n, args.seconds, args.rate, args.world) for _ in range(args.repeat))
        print(f"{n:3d} vehicles, 50 Hz, telemetry {args.rate:g} Hz{' + world' if args.world else ''}: "
              f"{best[0]:7.1f}x real time ({best[1]} frames sent in {args.seconds:g} simulated s)")


if __name__ == "__main__":
    main()
