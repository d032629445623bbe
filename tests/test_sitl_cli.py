"""gcs-sitl as a process: per-vehicle ports, the track feed, Ctrl-C, bad input."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from gcs_planner.mavlink.link import PymavlinkLink

pytestmark = pytest.mark.integration


def _base_port() -> int:
    """A UDP base port whose +0, +10, +20 are free now."""
    for _ in range(50):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        base = s.getsockname()[1]
        s.close()
        if base + 20 > 65535:
            continue
        try:
            socks = []
            for k in (10, 20):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                t.bind(("127.0.0.1", base + k))
                socks.append(t)
            for t in socks:
                t.close()
            return base
        except OSError:
            continue
    raise RuntimeError("no free port triple")


@pytest.mark.slow
def test_cli_per_vehicle_ports_feed_and_clean_ctrl_c(tmp_path):
    base = _base_port()
    gcs = [PymavlinkLink(f"udpin:127.0.0.1:{base + 10 * i}") for i in range(3)]
    feed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    feed.bind(("127.0.0.1", 0))
    feed.settimeout(10.0)
    cmd = [sys.executable, "-m", "sitl.cli", "configs/paper.yaml", "--out", f"udp:127.0.0.1:{base}",
           "--tracks-out", f"udp:127.0.0.1:{feed.getsockname()[1]}", "--speedup", "5", "--layout", "per-vehicle"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for i, link in enumerate(gcs):
            deadline = time.monotonic() + 15.0
            hb = None
            while time.monotonic() < deadline and hb is None:
                msg = link.recv(0.5)
                if msg is not None and msg.get_type() == "HEARTBEAT":
                    hb = msg
            assert hb is not None and hb.get_srcSystem() == i + 1  # vehicle i on base + 10 i
        record = json.loads(feed.recv(65536).decode().splitlines()[0])
        assert record["v"] == 1 and record["kind"] in ("detection", "scan")
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10.0)
        for link in gcs:
            link.close()
        feed.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert "sys   1 " in out  # status lines when not on a terminal (systems named "sys N", as the ground station does)


@pytest.mark.parametrize(
    ("args", "message"),
    [(["configs/nope.yaml"], "no such file"), (["configs/paper.yaml", "--out", "carrier-pigeon:1"], "unsupported scheme"),
     (["configs/paper.yaml", "--speedup", "0"], "speedup")],
)
@pytest.mark.slow
def test_cli_bad_input_exits_2(args, message):
    proc = subprocess.run([sys.executable, "-m", "sitl.cli", *args], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
