"""MAVProxy on a ``--forward`` port, against three aircraft of the built-in SITL (issue 18).

``gcs-sitl`` runs as its own process (three aircraft of configs/paper.yaml at
5x real time, one UDP port for the planner and a second one, ``--out``, for an
observer that only reads their heartbeats); the ground station runs here
(``build_daemon`` with ``forward=["udp:127.0.0.1:PORT"]``), plans, uploads and
verifies; then MAVProxy connects to the forward port (``--master
udpin:127.0.0.1:PORT --source-system 254``), sees the three aircraft, lists
each one's waypoints (``vehicle N``, ``wp list``), which are what the planner
uploaded, and switches aircraft 2 to LOITER, which the observer sees in its
heartbeats; the planner sets it aside (an operator's override) and takes it
back when MAVProxy puts it in AUTO again, on the planner's mission.
"""

from __future__ import annotations

import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from gcs_planner.app.runtime import build_daemon, make_clock
from gcs_planner.config.loader import load_config
from gcs_planner.mavlink.link import PymavlinkLink

pytestmark = [pytest.mark.integration, pytest.mark.slow]

SPEEDUP = 5.0
LOITER = 12  # ArduPlane's custom mode
# searched, not matched: MAVProxy's prompt ("AUTO> ") may come first on a line
_ITEM = re.compile(r"\b(\d+) (\d+) (-?\d+\.\d+) (-?\d+\.\d+) (-?\d+\.\d+) p1=")
_REQUESTING = re.compile(r"\bRequesting (\d+) waypoints")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _MavProxy:
    """MAVProxy as a user runs it, its console read line by line, commands typed on its stdin."""

    def __init__(self, master: str, workdir: Path) -> None:
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", "--master", master, "--source-system", "254", "--no-state",
               "--state-basedir", str(workdir), "--cmd", "set param_ftp 0"]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     cwd=workdir, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.text: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in iter(self.proc.stdout.readline, ""):
            self.lines.put(line.rstrip("\n"))

    def type(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def until(self, pred, timeout_s: float, step) -> str | None:
        """Read lines (calling ``step`` between them) until one satisfies ``pred``; that line, or None."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            step()
            try:
                line = self.lines.get(timeout=0.005)
            except queue.Empty:
                continue
            self.text.append(line)
            if pred(line):
                return line
        return None

    def close(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5.0)


def test_mavproxy_on_a_forward_port_sees_the_fleet_lists_its_missions_and_changes_a_mode(tmp_path):
    base = yaml.safe_load(Path("configs/paper.yaml").read_text())
    # plans on start and on events only, so that the missions hold still while MAVProxy reads them
    base["planner"] = {**base["planner"], "regroup_period_s": 1000.0}
    base["daemon"] = {"mission_record": str(tmp_path / "missions.json"), "replan_track_change": 100.0,
                      "point_cameras": False, "radius_correction": False}
    base["sitl"] = {**base.get("sitl", {}), "gmti": {"model": "legacy", "rate_hz": 1.0}}
    cfg = tmp_path / "fwd.yaml"
    cfg.write_text(yaml.safe_dump(base))
    config = load_config(cfg)
    sitl_port, obs_port, feed_port, fwd_port = _free_port(), _free_port(), _free_port(), _free_port()
    observer = PymavlinkLink(f"udpin:127.0.0.1:{obs_port}", source_system=250, source_component=190)
    sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", str(cfg), "--listen", f"udpin:127.0.0.1:{sitl_port}",
                             "--out", f"udp:127.0.0.1:{obs_port}", "--tracks-out", f"udp:127.0.0.1:{feed_port}",
                             "--speedup", str(SPEEDUP)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    daemon = build_daemon(config.scenario, config.runtime, connect=[f"udpout:127.0.0.1:{sitl_port}"],
                          tracks=f"udpin:127.0.0.1:{feed_port}", clock=make_clock("wall", speedup=SPEEDUP),
                          forward=[f"udp:127.0.0.1:{fwd_port}"])
    events = []
    poll = daemon.fleet.poll

    def recording_poll(now_s, **kw):
        out = poll(now_s, **kw)
        events.extend(out)
        return out

    daemon.fleet.poll = recording_poll
    modes: dict[int, int] = {}

    def step() -> None:
        daemon.step()
        while (msg := observer.recv(0.0)) is not None:
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() in (1, 2, 3):
                modes[msg.get_srcSystem()] = msg.custom_mode

    mavproxy = None
    try:
        end = time.monotonic() + 25.0
        jobs_done = lambda: len(daemon.fleet.vehicles) == 3 and all(  # noqa: E731
            r.job is not None and r.job.done and r.last_upload.startswith("ok") for r in daemon.fleet.vehicles.values())
        while time.monotonic() < end and not (daemon.plans >= 1 and jobs_done()):
            step()
            time.sleep(0.002)
        assert jobs_done(), {s: r.last_upload for s, r in daemon.fleet.vehicles.items()}
        uploaded = {s: r.job.items for s, r in daemon.fleet.vehicles.items()}
        mavproxy = _MavProxy(f"udpin:127.0.0.1:{fwd_port}", tmp_path)
        detected: set[int] = set()

        def seen(line: str) -> bool:
            if (m := re.search(r"Detected vehicle (\d+):1\b", line)) is not None:
                detected.add(int(m.group(1)))
            return detected == {1, 2, 3}

        # MAVProxy sees each aircraft (their heartbeats came through us), in whatever order
        assert mavproxy.until(seen, 15.0, step), "\n".join(mavproxy.text)
        for sysid in (1, 2, 3):
            mavproxy.type(f"vehicle {sysid}")
            mavproxy.type("wp list")
            head = mavproxy.until(lambda ln: bool(_REQUESTING.search(ln)), 10.0, step)
            assert head is not None, "\n".join(mavproxy.text)
            count = int(_REQUESTING.search(head).group(1))
            listed = []
            while len(listed) < count:
                line = mavproxy.until(lambda ln: bool(_ITEM.search(ln)), 10.0, step)
                assert line is not None, "\n".join(mavproxy.text)
                m = _ITEM.search(line)
                listed.append((int(m.group(1)), float(m.group(3)), float(m.group(4)), float(m.group(5))))
            want = uploaded[sysid]
            assert len(listed) == len(want), (sysid, listed, want)
            for got, item in zip(listed[1:], want[1:], strict=True):  # item 0 is home, rewritten by the aircraft
                assert got[0] == item.command
                assert got[1] == pytest.approx(item.x / 1e7, abs=1e-7) and got[2] == pytest.approx(item.y / 1e7, abs=1e-7)
                assert got[3] == pytest.approx(item.z, abs=0.01)
        assert modes.get(2) != LOITER
        mavproxy.type("vehicle 2")
        mavproxy.type("mode LOITER")
        end = time.monotonic() + 10.0
        while time.monotonic() < end and modes.get(2) != LOITER:
            step()
            time.sleep(0.002)
        assert modes.get(2) == LOITER, modes  # the aircraft itself, seen by the observer on its own port
        assert modes.get(1) != LOITER and modes.get(3) != LOITER
        told = [e for e in events if e.kind == "operator_command"]
        assert told and {e.sysid for e in told} == {2}, told
        assert all(e.detail.endswith(f"from udp:127.0.0.1:{fwd_port}") for e in told)
        # an operator's override: the planner sets aircraft 2 aside within 2 s, and takes it back on AUTO
        end = time.monotonic() + 2.0
        while time.monotonic() < end and 2 not in daemon.set_aside:
            step()
            time.sleep(0.002)
        assert daemon.set_aside.get(2, "").startswith("mode changed to LOITER"), daemon.set_aside
        assert next(r for r in daemon.status() if r.sysid == 2).control == "operator"
        mavproxy.type("mode AUTO")
        end = time.monotonic() + 10.0
        while time.monotonic() < end and 2 in daemon.set_aside:
            step()
            time.sleep(0.002)
        assert 2 not in daemon.set_aside and modes.get(2) != LOITER, (daemon.set_aside, modes)
    finally:
        if mavproxy is not None:
            mavproxy.close()
        daemon.close(grace_s=0.0)
        observer.close()
        sitl.send_signal(signal.SIGINT)
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()
