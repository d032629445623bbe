"""Benchmark: mission upload through a lossy link (the fault proxy) against the SITL.

    python benchmarks/uploads.py [--trials 20] [--loss 0 0.1 0.3 0.5] [--speedup 5] [--seed 1]
                                 [--delay-ms 0] [--policy adaptive guide ...]

The paper's plan (configs/paper.yaml) is built once; vehicle 1's and vehicle
2's missions (their sizes are printed) are uploaded in turn to one simulated ArduPlane
through :class:`gcs_planner.faultproxy.FaultProxy` with the same loss each
way, using ``mission_protocol``'s UploadMachine and run(), then downloaded
(DownloadMachine) and compared with ``same_mission``; a failed or differing
round is uploaded again, up to ``--attempts`` rounds
(:func:`sitl.testing.upload_verified`).  A trial succeeds when the download
equals the plan.

Time: the SITL runs ``--speedup`` times faster than real time and the ground
station's timeouts run on the simulator's clock, so every timer on both sides
(the GCS's 1.5 s request timeout, the vehicle's 1.5 s re-request) behaves as
in real time; durations are reported in simulated seconds, i.e. what a real
link with negligible latency would take.  ``--delay-ms`` adds a latency each
way, in simulated milliseconds (the proxy waits ``delay / speedup`` of wall
time), for a slow link: 500 is a 1 s round trip.

Four retry policies are compared: the default, adaptive one (the timeout
from the link's measured round trip, 0.2 s to 1.5 s, patience 9 s as the
guide's; one round-trip estimate per link, kept across trials as the fleet
keeps one per aircraft), and three fixed ones: the MAVLink guide's (1.5 s,
5 retries), a patient one (1.5 s, 10 retries) and a quick one (0.5 s, 20
retries: more patience, resending sooner).
"""

from __future__ import annotations

import argparse
import logging
import time


import numpy as np

from gcs_planner.config.loader import load_scenario
from gcs_planner.tools.faultproxy import FaultProxy, Faults
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.mavlink.mission_protocol import RetryPolicy, RttEstimator
from gcs_planner.planning.pipeline import build_plan
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import SimThread, upload_verified

POLICIES = {
    "adaptive": ("adaptive (default: RTT, 0.2-1.5 s, 9 s patience)", RetryPolicy()),
    "guide": ("guide (fixed 1.5 s x 5)", RetryPolicy(timeout_s=1.5, retries=5, adaptive=False)),
    "patient": ("patient (fixed 1.5 s x 10)", RetryPolicy(timeout_s=1.5, retries=10, adaptive=False)),
    "quick": ("quick (fixed 0.5 s x 20)", RetryPolicy(timeout_s=0.5, retries=20, adaptive=False)),
}


def run_case(missions, loss: float, policy: RetryPolicy, *, trials: int, attempts: int, speedup: float, seed: int,
             delay_s: float = 0.0):
    scenario = load_scenario("configs/paper.yaml")
    sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
    server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
    sim.attach(server)
    faults = Faults(loss=loss, delay_s=delay_s / speedup)
    proxy = FaultProxy(target=server.address, to_target=faults, to_client=faults, rng=np.random.default_rng(seed))
    link = PymavlinkLink(f"udpout:127.0.0.1:{proxy.address[1]}")
    clock = lambda: sim.now_s  # noqa: E731 - the simulator's clock
    results = []
    rtt = RttEstimator()
    with SimThread(sim, speedup=speedup), proxy:
        time.sleep(0.3)
        for _ in range(20):  # make the proxy know us, even through heavy loss
            link.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        for k in range(trials):
            items = missions[k % len(missions)]
            r = upload_verified(link, items, target_system=1, clock=clock, policy=policy, attempts=attempts, rtt=rtt,
                                poll_s=0.2 / speedup / 10)  # a timer is late by at most 0.02 simulated s
            results.append(r)
    link.close()
    return results


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.1, 0.3, 0.5])
    p.add_argument("--attempts", type=int, default=3)
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--delay-ms", type=float, default=0.0, help="latency each way, simulated ms (500: a 1 s round trip)")
    p.add_argument("--policy", nargs="+", choices=sorted(POLICIES), default=list(POLICIES), help="policies to run")
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the SITL logs every upload it times out
    scenario = load_scenario("configs/paper.yaml")
    plan = build_plan(scenario.targets, scenario.vehicles, scenario, rng=np.random.default_rng(scenario.planner.seed), clock=time.perf_counter)
    missions = [plan.missions[1], plan.missions[2]]
    print(f"missions of {len(missions[0])} and {len(missions[1])} items, {args.trials} trials per row, "
          f"up to {args.attempts} upload+verify rounds, SITL at x{args.speedup:g}, {args.delay_ms:g} ms delay each way, "
          "times in simulated s")
    print("| loss each way | policy | success | median s | p95 s | mean rounds | resends/trial |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for loss in args.loss:
        for key in args.policy:
            name, policy = POLICIES[key]
            rs = run_case(missions, loss, policy, trials=args.trials, attempts=args.attempts, speedup=args.speedup, seed=args.seed,
                          delay_s=args.delay_ms / 1000.0)
            ok = [r for r in rs if r.ok]
            times = np.array([r.duration_s for r in ok]) if ok else np.array([np.nan])
            resends = np.mean([sum(u.resends for u in r.uploads) + sum(d.resends for d in r.downloads) for r in rs])
            print(
                f"| {loss:.0%} | {name} | {len(ok)}/{len(rs)} | {np.median(times):.1f} | {np.percentile(times, 95):.1f} | "
                f"{np.mean([r.attempts for r in rs]):.2f} | {resends:.1f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
