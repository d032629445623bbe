"""Daemon benchmark: planning cycles and mission uploads over loopback UDP.

    python benchmarks/daemon.py [--cycles 15] [--uploads 30] [--speedup 20]

The built-in SITL (3 aircraft, configs/paper.yaml, targets and GMTI on) runs
as its own process (``gcs-sitl``) at ``--speedup`` times real time: its main
loop, and so its answer to each mission request, steps every 20 ms / speedup
of wall time.  Its GMTI feed is slowed to one scan per wall second, as a real
feed.  Its sensor is the legacy one (track ids, every target, so that each
cycle plans about 200 tracks; the default radar reports fewer).  The ground
station talks to it over real UDP sockets.

* planning cycle: from the start of a plan (about 200 tracks from the tracker) to
  every aircraft's new mission acknowledged, then to every mission verified by
  download and the aircraft switched to AUTO;
* upload: a 30-item mission to one aircraft, MISSION_COUNT to MISSION_ACK.
"""

from __future__ import annotations

import argparse
import platform
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


import numpy as np
import yaml
from rich.console import Console
from rich.table import Table

from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.mission_protocol import RetryPolicy, UploadMachine, run
from gcs_planner.planning.missions import MissionItem
from gcs_planner.app.runtime import build_daemon


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=15)
    parser.add_argument("--uploads", type=int, default=30)
    parser.add_argument("--speedup", type=float, default=20.0)
    args = parser.parse_args()
    base = yaml.safe_load(Path("configs/paper.yaml").read_text())
    # the legacy sensor (ids, every target) so that each cycle plans about 200 tracks, as the figures always did;
    # the radar's picture is smaller (stopped and hidden targets are not detected)
    base["sitl"] = {"gmti": {"model": "legacy", "rate_hz": 1.0 / args.speedup}}
    scratch = Path(tempfile.mkdtemp())
    base["daemon"] = {**base.get("daemon", {}), "mission_record": str(scratch / "missions.json")}  # not the user's record
    cfg = scratch / "bench.yaml"
    cfg.write_text(yaml.safe_dump(base))
    config = load_config(cfg)
    scenario = config.scenario
    port, feed_port, bench_port = _free_port(), _free_port(), _free_port()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", str(cfg), "--listen", f"udpin:127.0.0.1:{port}", "--listen",
         f"udpin:127.0.0.1:{bench_port}", "--tracks-out", f"udp:127.0.0.1:{feed_port}", "--speedup", str(args.speedup)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    time.sleep(1.5)
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpout:127.0.0.1:{port}"], tracks=f"udpin:127.0.0.1:{feed_port}")
    ack_ms: list[float] = []
    done_ms: list[float] = []
    tracks: list[int] = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and (daemon.plans < 1 or daemon.track_count() < 150 or any(
            r.job is None or not r.job.done for r in daemon.fleet.vehicles.values())):
            daemon.step()
            time.sleep(0.001)
        for _ in range(args.cycles):
            for rec in daemon.fleet.vehicles.values():
                rec.uploaded_key = None  # every mission counts as changed
            daemon._pending_event = "benchmark"  # noqa: SLF001 - the benchmark forces a cycle
            daemon._last_plan_at = -1e9  # noqa: SLF001
            t0 = time.perf_counter()
            before = daemon.plans
            acked = None
            while True:
                daemon.step()
                if daemon.plans > before:
                    jobs = [r.job for r in daemon.fleet.vehicles.values()]
                    if acked is None and all(j is not None and j.phase not in ("upload", "backoff") for j in jobs):
                        acked = time.perf_counter()
                    if all(j is not None and j.done for j in jobs):
                        break
                if time.perf_counter() - t0 > 30:
                    raise SystemExit("a planning cycle took more than 30 s")
            done = time.perf_counter()
            tracks.append(len(daemon.plan.tracks) if daemon.plan else 0)
            ack_ms.append(1e3 * ((acked or done) - t0))
            done_ms.append(1e3 * (done - t0))
        # raw uploads of 30 items to aircraft 1 on its own endpoint
        client = PymavlinkLink(f"udpout:127.0.0.1:{bench_port}", source_system=254, source_component=190)
        o = scenario.origin
        items = [MissionItem(seq=i, frame=6, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0,
                             param4=0.0, x=int(o.lat_deg * 1e7) + 1000 * i, y=int(o.lon_deg * 1e7) + 500 * i, z=100.0)
                 for i in range(30)]
        up_ms = []
        for _ in range(args.uploads):
            res = run(UploadMachine(items, target_system=1, own_system=254, policy=RetryPolicy(timeout_s=1.5, retries=5)),
                      client, time.perf_counter, poll_s=0.001)
            if res.ok:
                up_ms.append(1e3 * res.duration_s)
        client.close()
    finally:
        daemon.fleet.close()
        sitl.send_signal(signal.SIGINT)
        sitl.wait(10)
    console = Console()
    console.print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}; "
                  f"SITL at {args.speedup:g}x real time (a step every {20 / args.speedup:.1f} ms of wall time)")
    table = Table(title="ground station over loopback UDP (3 aircraft)")
    for col in ("measure", "n", "median ms", "p95 ms", "max ms"):
        table.add_column(col, justify="right" if col != "measure" else "left")
    for name, v in (("planning cycle: plan + 3 uploads acknowledged", ack_ms),
                    ("... + verified by download, AUTO", done_ms),
                    ("30-item upload, COUNT to ACK", up_ms)):
        table.add_row(name, str(len(v)), f"{statistics.median(v):.0f}", f"{np.percentile(v, 95):.0f}", f"{max(v):.0f}")
    console.print(table)
    console.print(f"tracks per plan: median {statistics.median(tracks):.0f}; upload success {len(up_ms)}/{args.uploads}")
    console.print("targets: planning cycle median <= 300 ms; 30-item upload median <= 100 ms")


if __name__ == "__main__":
    main()
