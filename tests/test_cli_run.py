"""`gcs-planner --connect ...` and `demo` as a user runs them: real processes, real sockets."""

from __future__ import annotations

import json
import re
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
         "--plan-out", str(tmp_path / "plans"), "--json-log", "--tlog", str(tmp_path / "gcs.tlog"), "--clock", "feed"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(gcs.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        end = time.monotonic() + 90
        # the radar's first tracks confirm after three dwells (15 s of the SITL's time): the first plan has no targets
        while time.monotonic() < end and not (
            sum('"event": "upload", "sysid"' in ln and '"ok": true' in ln for ln in list(lines)) >= 3
            and any('"event": "plan"' in ln and '"groups": 3' in ln for ln in list(lines))
        ):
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
    assert any("clock: the track feed's times" in r["message"] for r in records)
    assert all(r["tracks"] < 1.3 * 200 for r in records if r.get("event") == "plan")  # about 200 targets: no stale tracks
    assert sum(1 for r in records if r.get("event") == "upload" and r["ok"]) >= 3
    # the last plan written covers the whole fleet (on a loaded machine the first may come before every
    # aircraft was discovered)
    plan = json.loads(sorted((tmp_path / "plans").glob("*.json"))[-1].read_text())
    assert sorted(a["vehicle"] for a in plan["assignments"]) == [1, 2, 3]
    assert (tmp_path / "gcs.tlog").stat().st_size > 10_000


@pytest.mark.slow
def test_demo_runs_and_reports(tmp_path: Path) -> None:
    proc = subprocess.run([str(EXE), "demo", "--minutes", "1.5", "--speedup", "30", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "visible fraction" in proc.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sim_s"] >= 85 and summary["plans"] >= 1 and summary["uploads"] >= 3
    assert 0.0 < summary["mean_visible"] <= 1.0
    assert (tmp_path / "demo.png").read_bytes()[:4] == b"\x89PNG"
    # not a terminal: a progress line every simulated minute; systems named one way; no negative zero
    # (the first sample past the minute: a plan under load can hold the loop for several simulated seconds)
    progress = [ln for ln in proc.stderr.splitlines() if re.search(r"simulated 1:\d\d / 1:30 ", ln)]
    assert len(progress) == 1 and "% so far" in progress[0] and "upload(s)" in progress[0], proc.stderr[-2000:]
    assert "sys 1" in proc.stderr and "sysid" not in proc.stderr and "g-2" not in proc.stderr
    assert re.search(r"(?<![\w.])-0(\.0+)?(?![\d.])", proc.stdout + proc.stderr) is None


@pytest.mark.slow
def test_demo_on_a_terminal_shows_the_live_table_and_progress(tmp_path: Path) -> None:
    """As a person runs it: on a pseudo-terminal, the daemon's live table with the simulated time under it."""
    import os
    import pty

    pid, fd = pty.fork()
    if pid == 0:  # the child: the demo on the terminal
        os.chdir(ROOT)
        os.environ.update({"COLUMNS": "160", "LINES": "50", "TERM": "xterm-256color"})
        os.execv(str(EXE), [str(EXE), "demo", "--minutes", "1", "--speedup", "30", "--out", str(tmp_path)])
    chunks: list[bytes] = []
    end = time.monotonic() + 150
    while time.monotonic() < end:
        try:
            data = os.read(fd, 65536)
        except OSError:  # the child exited
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    out = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", b"".join(chunks).decode("utf-8", "replace"))
    assert os.waitstatus_to_exitcode(status) == 0, out[-3000:]
    assert "gcs-planner demo: 3 vehicle(s)" in out  # the live table's title ...
    assert "to circle (m)" in out and "shared" in out  # ... its columns, the shared circle named
    assert re.search(r"simulated 0:[0-5]\d / 1:00 \(x30, wall \d:\d\d\); visible [\d.]+% so far", out)  # ... and the footer
    assert "visible fraction (ground truth, camera model)" in out  # the summary at the end
    assert "sysid" not in out and "Traceback" not in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--connect", "carrier-pigeon:1", "--config", "configs/paper.yaml"], "unknown connection string"),
        (["--connect", "udp:127.0.0.1:14550"], "--config CONFIG.yaml is required"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/nope.yaml"], "no such file"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/paper.yaml", "--tracks", "file:/nonexistent.jsonl"], "cannot read"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/paper.yaml", "--clock", "feed"], "--clock feed needs a track feed"),
        (["--connect", "udp:127.0.0.1:14550", "--config", "configs/paper.yaml", "--speedup", "0"], "--speedup"),
    ],
)
def test_bad_daemon_arguments_exit_2(args: list[str], message: str, capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """In-process (``main``, as the console script calls it): each a one-line message and status 2."""
    from gcs_planner.app.cli import main

    monkeypatch.chdir(ROOT)
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err and "Traceback" not in err


@pytest.mark.slow
def test_the_console_script_reports_a_bad_argument_without_a_traceback() -> None:
    proc = subprocess.run([str(EXE), "--connect", "carrier-pigeon:1", "--config", "configs/paper.yaml"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "unknown connection string" in proc.stderr and "Traceback" not in proc.stderr
