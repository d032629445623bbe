"""`gcs-planner --connect ...` and `demo` as a user runs them: real processes, real sockets."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("gcs-planner")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_short_form_against_gcs_sitl_then_sigterm(tmp_path: Path) -> None:
    mav, feed = _free_port(), _free_port()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "configs/paper.yaml", "--out", f"udp:127.0.0.1:{mav}",
         "--tracks-out", f"udp:127.0.0.1:{feed}", "--speedup", "10"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    gcs = subprocess.Popen(
        [str(EXE), "--connect", f"udp:127.0.0.1:{mav}", "--tracks", f"udpin:127.0.0.1:{feed}", "--config", "configs/paper.yaml",
         "--plan-out", str(tmp_path / "plans"), "--json-log", "--tlog", str(tmp_path / "gcs.tlog")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(gcs.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and sum('"event": "upload", "sysid"' in ln and '"ok": true' in ln for ln in list(lines)) < 3:
            time.sleep(0.2)
        gcs.send_signal(signal.SIGTERM)
        gcs.wait(timeout=20)
        reader.join(5)
        err = "".join(lines)
    finally:
        if gcs.poll() is None:
            gcs.kill()
        sitl.send_signal(signal.SIGINT)
        sitl.communicate(timeout=20)
    assert gcs.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    records = [json.loads(line) for line in err.splitlines() if line.startswith("{")]
    assert any(r.get("event") == "plan" and r["groups"] == 3 for r in records)
    assert sum(1 for r in records if r.get("event") == "upload" and r["ok"]) >= 3
    plan = json.loads(sorted((tmp_path / "plans").glob("*.json"))[0].read_text())
    assert sorted(a["vehicle"] for a in plan["assignments"]) == [1, 2, 3]
    assert (tmp_path / "gcs.tlog").stat().st_size > 10_000


def test_demo_runs_and_reports(tmp_path: Path) -> None:
    proc = subprocess.run([str(EXE), "demo", "--minutes", "1.5", "--speedup", "30", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "visible fraction" in proc.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sim_s"] >= 85 and summary["plans"] >= 1 and summary["uploads"] >= 3
    assert 0.0 < summary["mean_visible"] <= 1.0
    assert (tmp_path / "demo.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--connect", "carrier-pigeon:1", "--config", "configs/paper.yaml"], "unknown connection string"),
        (["--connect", "udp:127.0.0.1:14550"], "--config CONFIG.yaml is required"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/nope.yaml"], "no such file"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/paper.yaml", "--tracks", "file:/nonexistent.jsonl"], "cannot read"),
    ],
)
def test_bad_daemon_arguments_exit_2(args: list[str], message: str) -> None:
    proc = subprocess.run([str(EXE), *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
