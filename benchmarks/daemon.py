"""Daemon benchmark: planning cycles and mission uploads over loopback UDP.

    python benchmarks/daemon.py [--cycles 15] [--uploads 30] [--speedup 20]
    python benchmarks/daemon.py --stall [--targets 5000] [--seconds 60] [--loss 0.1]
    python benchmarks/daemon.py --forward-cost [--cycles 15]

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

``--forward-cost``: what a second ground station connected through
``--forward`` costs the planning cycle.  The daemon is built with
``--forward udp:127.0.0.1:PORT``; a second ground station listens there in its
own process (it reads every frame and sends a GCS HEARTBEAT once a second, as
QGroundControl does).  The same daemon then runs ``--cycles`` planning cycles
with the forwarder attached and as many with it detached (``Fleet.forwarder``
None: no frame forwarded, as without ``--forward``), alternated ABBA against
drift; the table gives both and the overhead in percent, and the CPU time the
loop's own thread spent in each cycle (``time.thread_time``: the direct cost of
forwarding, less disturbed by other work on the machine than the wall time).

``--stall``: does the ground station keep its timing while it plans?  Ten
aircraft of the built-in SITL (``tests/data/scale10.yaml`` with ``--targets``
targets, 5,000 by default) at real time in their own process, behind the
UDP fault proxy (``gcs_planner.tools.faultproxy``, ``--loss`` each way) so
that uploads retry; the daemon re-plans every ``--regroup`` seconds (plans
back to back) and every plan uploads to every aircraft.  Measured over
``--seconds`` after the first plan:

* the largest gap between the ground station's HEARTBEATs as received by
  another process (an observer on a link of its own, without loss: the proxy
  would drop heartbeats too), and as sent;
* the largest lateness of a mission-transfer retry: the wall time at which the
  loop runs the timeout of an upload, a verifying download or a back-off past
  its deadline, less that deadline;
* what runs on the I/O loop per pass, at this many tracks: the loop's pass,
  reading the links, the track feed (parsing, the tracker), heartbeats and
  retries, applying a plan (before issue 17: computing it as well), phase
  keeping, the separation watch and camera pointing.
"""

from __future__ import annotations

import argparse
import json
import os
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


def _cycle(daemon) -> tuple[float, float, int]:
    """One forced planning cycle: (ms to every mission acknowledged, ms to every one verified and in AUTO, tracks planned)."""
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
        time.sleep(0.001)  # as the daemon's run() idles between passes (the plan is computed in another thread)
    done = time.perf_counter()
    return 1e3 * ((acked or done) - t0), 1e3 * (done - t0), len(daemon.plan.tracks) if daemon.plan else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=15)
    parser.add_argument("--uploads", type=int, default=30)
    parser.add_argument("--speedup", type=float, default=20.0)
    parser.add_argument("--stall", action="store_true", help="heartbeat gaps and retry lateness while planning (10 aircraft)")
    parser.add_argument("--targets", type=int, default=5000)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--loss", type=float, default=0.1)
    parser.add_argument("--regroup", type=float, default=2.0)
    parser.add_argument("--no-cameras", action="store_true", help="daemon.point_cameras off")
    parser.add_argument("--switch-ms", type=float, default=None,
                        help="the interpreter's thread switch interval (sys.setswitchinterval; CPython's default 5 ms)")
    parser.add_argument("--forward-cost", action="store_true",
                        help="planning cycles with and without a second ground station on --forward, alternated")
    parser.add_argument("--observe", nargs=2, metavar=("PORT", "OUT"), help=argparse.SUPPRESS)  # the heartbeat observer
    parser.add_argument("--peer", nargs=2, metavar=("PORT", "OUT"), help=argparse.SUPPRESS)  # the second ground station
    args = parser.parse_args()
    if args.observe:
        _observe(int(args.observe[0]), Path(args.observe[1]))
        return
    if args.peer:
        _peer(int(args.peer[0]), Path(args.peer[1]))
        return
    if args.stall:
        _stall(args)
        return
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
    peer = None
    forward: list[str] = []
    if args.forward_cost:
        forward_port = _free_port()
        forward = [f"udp:127.0.0.1:{forward_port}"]
        peer = subprocess.Popen([sys.executable, __file__, "--peer", str(forward_port), str(scratch / "peer.json")])
    time.sleep(1.5)
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpout:127.0.0.1:{port}"], tracks=f"udpin:127.0.0.1:{feed_port}",
                          forward=forward)
    ack_ms: list[float] = []
    done_ms: list[float] = []
    tracks: list[int] = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and (daemon.plans < 1 or daemon.track_count() < 150 or any(
            r.job is None or not r.job.done for r in daemon.fleet.vehicles.values())):
            daemon.step()
            time.sleep(0.001)
        if peer is not None:
            _forward_cost(daemon, args, peer, scratch / "peer.json")
            return
        for _ in range(args.cycles):
            ack, done, n_tracks = _cycle(daemon)
            tracks.append(n_tracks)
            ack_ms.append(ack)
            done_ms.append(done)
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
        if peer is not None and peer.poll() is None:
            peer.terminate()
            peer.wait(10)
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


# ---------------------------------------------------------------------------------------------- --forward-cost


def _peer(port: int, out: Path) -> None:
    """A second ground station on a --forward port: read every frame, a GCS HEARTBEAT (sysid 254) a second; until SIGTERM."""
    from pymavlink.dialects.v20 import common as mav

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    codec = mav.MAVLink(None, srcSystem=254, srcComponent=190)
    frames = 0
    peer = None
    next_hb = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(0.05)
        while not stop:
            try:
                data, peer = sock.recvfrom(65535)
                frames += len(codec.parse_buffer(data) or [])
            except (TimeoutError, InterruptedError):
                pass
            if peer is not None and time.monotonic() >= next_hb:
                next_hb += 1.0
                sock.sendto(codec.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE).pack(codec),
                            peer)
    out.write_text(json.dumps({"frames": frames}))


def _forward_cost(daemon, args: argparse.Namespace, peer: subprocess.Popen, peer_file: Path) -> None:
    forwarder = daemon.fleet.forwarder
    costs = _Costs()  # the forwarding's own calls, timed: its direct cost
    for obj, attr, name in ((forwarder, "send", "send"), (forwarder, "poll", "poll"), (daemon.fleet, "_from_forward", "route")):
        costs.wrap(obj, attr, name)
    runs: dict[bool, list[tuple[float, float, float]]] = {False: [], True: []}
    t0, sent0 = time.monotonic(), forwarder.sent
    t_with = 0.0
    for k in range(2 * args.cycles):
        with_forward = k % 4 in (1, 2)  # ABBA
        daemon.fleet.forwarder = forwarder if with_forward else None
        start, cpu0 = time.monotonic(), time.thread_time()
        ack, done, _ = _cycle(daemon)
        loop_cpu_ms = 1e3 * (time.thread_time() - cpu0)  # the loop's own thread: what forwarding costs it directly
        if with_forward:
            t_with += time.monotonic() - start
        runs[with_forward].append((ack, done, loop_cpu_ms))
    daemon.fleet.forwarder = forwarder
    sent = forwarder.sent - sent0
    direct_ms = sum(sum(v) for v in costs.ms.values()) / max(1, len(runs[True]))
    peer.terminate()
    peer.wait(10)
    got = json.loads(peer_file.read_text())["frames"]
    console = Console(width=150)
    console.print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
                  f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; SITL at {args.speedup:g}x; {args.cycles} cycles each, "
                  f"alternated ABBA in {time.monotonic() - t0:.0f} s; forwarded {sent} frames ({sent / max(t_with, 1e-9):.0f} a second "
                  f"while attached), the second ground station read {got}, dropped {forwarder.dropped}")
    table = Table(title="planning cycle with a second ground station on --forward (3 aircraft)")
    for col in ("measure", "no forward median ms", "p95", "forward median ms", "p95", "overhead (medians)"):
        table.add_column(col, justify="right" if col != "measure" else "left")
    for i, name in enumerate(("plan + 3 uploads acknowledged", "... + verified by download, AUTO",
                              "the loop's CPU time in the cycle (its thread)")):
        a = [r[i] for r in runs[False]]
        b = [r[i] for r in runs[True]]
        ma, mb = statistics.median(a), statistics.median(b)
        table.add_row(name, f"{ma:.0f}", f"{np.percentile(a, 95):.0f}", f"{mb:.0f}", f"{np.percentile(b, 95):.0f}",
                      f"{100 * (mb - ma) / ma:+.1f} %")
    console.print(table)
    with_ms = statistics.median(r[1] for r in runs[True])
    console.print(f"time in the forwarding's own calls (Forwarder.send, .poll, Fleet._from_forward): {direct_ms:.1f} ms a cycle "
                  f"({100 * direct_ms / with_ms:.1f} % of the median verified cycle); "
                  + ", ".join(f"{name} {len(v)} calls" for name, v in costs.ms.items()))
    console.print("goal: a second ground station on --forward adds no more than 10 % to the planning cycle")


# ---------------------------------------------------------------------------------------------- --stall


def _observe(port: int, out: Path) -> None:
    """Record the arrival (monotonic s) of every ground-station HEARTBEAT on ``port`` until SIGTERM; write them to ``out``."""
    from pymavlink.dialects.v20 import common as mav

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    parser = mav.MAVLink(None)
    arrivals: list[float] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        sock.settimeout(0.1)
        while not stop:
            try:
                data = sock.recv(65535)
            except (TimeoutError, InterruptedError):
                continue
            t = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
                    arrivals.append(t)
    out.write_text(json.dumps(arrivals))


class _Costs:
    """Wall time of the calls of the loop's parts (ms), by name."""

    def __init__(self) -> None:
        self.ms: dict[str, list[float]] = {}

    def wrap(self, obj: object, attr: str, name: str) -> None:
        fn = getattr(obj, attr)

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.ms.setdefault(name, []).append(1e3 * (time.perf_counter() - t0))

        setattr(obj, attr, timed)

    def reset(self) -> None:
        self.ms.clear()


def _stall(args: argparse.Namespace) -> None:
    if args.switch_ms is not None:
        sys.setswitchinterval(args.switch_ms / 1e3)
    from gcs_planner.mavlink.mission_job import MissionJob
    from gcs_planner.mavlink.mission_protocol import DownloadMachine

    base = yaml.safe_load(Path("tests/data/scale10.yaml").read_text())
    base["targets_random"]["count"] = args.targets
    base["planner"]["regroup_period_s"] = args.regroup
    base.setdefault("sitl", {})["gmti"] = {"model": "legacy", "rate_hz": 1.0}
    scratch = Path(tempfile.mkdtemp())
    base["daemon"] = {"mission_record": str(scratch / "missions.json"), "point_cameras": not args.no_cameras}
    cfg = scratch / "stall.yaml"
    cfg.write_text(yaml.safe_dump(base))
    config = load_config(cfg)
    scenario = config.scenario
    sitl_port, proxy_port, feed_port, obs_port = _free_port(), _free_port(), _free_port(), _free_port()
    hb_file = scratch / "heartbeats.json"
    procs = [
        subprocess.Popen([sys.executable, "-m", "sitl.cli", str(cfg), "--listen", f"udpin:127.0.0.1:{sitl_port}",
                          "--tracks-out", f"udp:127.0.0.1:{feed_port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([sys.executable, "-m", "gcs_planner.tools.faultproxy", "--listen", f"127.0.0.1:{proxy_port}",
                          "--target", f"127.0.0.1:{sitl_port}", "--loss", str(args.loss), "--seed", "1"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
        subprocess.Popen([sys.executable, __file__, "--observe", str(obs_port), str(hb_file)]),
    ]
    time.sleep(3.0)
    daemon = build_daemon(scenario, config.runtime, connect=[f"udpout:127.0.0.1:{proxy_port}", f"udpout:127.0.0.1:{obs_port}"],
                          tracks=f"udpin:127.0.0.1:{feed_port}")
    costs = _Costs()
    # the loop's parts (the plan's application: before issue 17 its computation too, in Daemon._plan)
    apply_name = "_apply_plan" if hasattr(daemon, "_apply_plan") else "_plan"
    apply_fn = getattr(daemon, apply_name)

    def apply(*a, **k):
        for rec in daemon.fleet.vehicles.values():
            rec.uploaded_key = None  # every mission counts as changed: every plan uploads to every aircraft
        return apply_fn(*a, **k)

    daemon.__dict__[apply_name] = apply
    for obj, attr, name in ((daemon, "step", "loop pass (Daemon.step)"), (daemon.fleet, "poll", "links read (Fleet.poll)"),
                            (daemon.ingest, "feed", "track feed in (TrackIngest.feed)"),
                            (daemon.ingest, "flush", "tracker (TrackIngest.flush)"),
                            (daemon, apply_name, "plan applied" if apply_name == "_apply_plan" else "plan made and applied"),
                            (daemon, "_keep_phases", "phase keeping"), (daemon, "_watch_separation", "separation watch"),
                            (daemon, "_command_cameras", "camera pointing" if not hasattr(daemon, "_send_pointing")
                             else "camera pointing asked for"), (daemon, "_send_pointing", "camera pointing sent")):
        if hasattr(obj, attr):
            costs.wrap(obj, attr, name)
    late_s: list[float] = []
    sent_hb: list[float] = []
    measuring = [False]
    tick = daemon.fleet.tick

    def timed_tick(now_s: float):
        t = time.monotonic()
        if measuring[0]:
            for rec in daemon.fleet.vehicles.values():
                for m in [rec.job, *rec.machines]:
                    if isinstance(m, (MissionJob, DownloadMachine)) and not m.done and m.next_deadline_s <= now_s:
                        late_s.append(t - m.next_deadline_s)
        before = daemon.fleet._next_heartbeat  # noqa: SLF001 - the benchmark watches the heartbeat schedule
        t0 = time.perf_counter()
        out = tick(now_s)
        costs.ms.setdefault("heartbeats, retries (Fleet.tick)", []).append(1e3 * (time.perf_counter() - t0))
        if measuring[0] and daemon.fleet._next_heartbeat != before:  # noqa: SLF001
            sent_hb.append(t)
        return out

    daemon.fleet.tick = timed_tick
    plan_ms: list[float] = []
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end and daemon.plans < 1:
            daemon.step()
            time.sleep(0.005)
        if daemon.plans < 1:
            raise SystemExit("no plan within 120 s")
        costs.reset()
        measuring[0] = True
        t_start = time.monotonic()
        plans0, seen = daemon.plans, daemon.plans
        end = t_start + args.seconds
        while time.monotonic() < end:
            daemon.step()
            if daemon.plans != seen and daemon.plan is not None:
                seen = daemon.plans
                plan_ms.append(daemon.plan.timing_ms.get("total", 0.0))
            time.sleep(0.005)
        t_end = time.monotonic()
        tracks = len(daemon.plan.tracks) if daemon.plan is not None else 0
        uploads = len(daemon.upload_times_s)
        plans = daemon.plans - plans0
    finally:
        daemon.close(grace_s=0.0)
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM if p is procs[-1] else signal.SIGINT)
        for p in procs:
            p.wait(10)
    got = [t for t in json.loads(hb_file.read_text()) if t_start <= t <= t_end]
    gaps = np.diff(got) if len(got) > 1 else np.zeros(1)
    sent_gaps = np.diff(sent_hb) if len(sent_hb) > 1 else np.zeros(1)
    console = Console()
    console.print(f"machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
                  f"{os.cpu_count()} cores; 10 SITL aircraft at real time, {args.targets} targets ({tracks} tracks planned), "
                  f"loss {args.loss:g} each way; {plans} plans in {args.seconds:g} s (median {statistics.median(plan_ms or [0]):.0f} ms "
                  f"each), {uploads} uploads")
    table = Table(title="the ground station's timing while it plans")
    for col in ("measure", "n", "median ms", "p99 ms", "max ms"):
        table.add_column(col, justify="right" if col != "measure" else "left")

    def row(name: str, v_ms) -> None:
        v = np.asarray(v_ms, dtype=float)
        if len(v) == 0:
            table.add_row(name, "0", "-", "-", "-")
            return
        table.add_row(name, str(len(v)), f"{np.median(v):.0f}", f"{np.percentile(v, 99):.0f}", f"{v.max():.0f}")

    row("HEARTBEAT gap, received (observer)", 1e3 * gaps)
    row("HEARTBEAT gap, sent", 1e3 * sent_gaps)
    row("transfer retry lateness", 1e3 * np.array(late_s))
    for name, v in costs.ms.items():
        row(f"on the loop: {name}", v)
    console.print(table)
    console.print("goals: HEARTBEAT gap <= 1200 ms; no retry later than 200 ms")


if __name__ == "__main__":
    main()
