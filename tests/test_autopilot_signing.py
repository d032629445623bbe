"""MAVLink 2 signing against real ArduPlane SITL: the key installed with SETUP_SIGNING, then a signed
ground station flies the aircraft and an unsigned one is refused.

What ArduPilot does (libraries/GCS_MAVLink/GCS_Signing.cpp, and this test checks it): SETUP_SIGNING is
taken on any link while disarmed (refused while armed), stored in its parameter storage (the SITL's
eeprom.bin, wiped by --wipe) and put in use on every link at once: from then on it signs all it sends
and drops unsigned messages on every channel but channel 0 (SERIAL0, "assumed to be secure channel",
the USB port of a board), except RADIO_STATUS / RADIO. So the key goes in over SERIAL0 (as one would
over USB), the signed ground station flies over SERIAL1, and the unsigned one tries over SERIAL2.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilots import RunningAutopilot, free_udp_port, one_aircraft_config, start_arduplane

pytestmark = [pytest.mark.autopilot, pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("gcs-planner")
KEY_HEX = hashlib.sha256(b"gcs-planner autopilot signing test key").hexdigest()
ROGUE_SYSID = 250
PLANE_AUTO = 10  # ArduPlane's custom_mode for AUTO
FLY_TIMEOUT_S = 150.0  # wall; on a quiet machine it flies within ~10 s (57 s seen at a load of 12)


def _config(tmp_path: Path, ap: RunningAutopilot, name: str, link: str) -> Path:
    return one_aircraft_config(tmp_path / f"{name}.yaml", ap, name=f"signing-{name}", extra=f"link: {link}\n")

def _records(stderr: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in stderr.splitlines() if line.startswith("{")]


def _tlog(path: Path) -> list[Any]:
    log = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    while (msg := log.recv_msg()) is not None:
        if msg.get_type() != "BAD_DATA":
            out.append(msg)
    return out


class _Observer:
    """Reads SERIAL0 (channel 0: ArduPilot streams telemetry there, signed or not) without sending."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.codec = mav.MAVLink(None)
        self.codec.robust_parsing = True
        self.armed_auto = False
        self.max_alt_m = 0.0  # highest relative altitude seen while armed in AUTO

    def poll(self) -> None:
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return
        for m in self.codec.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.autopilot != mav.MAV_AUTOPILOT_INVALID:
                self.armed_auto = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) and m.custom_mode == PLANE_AUTO
            elif kind == "GLOBAL_POSITION_INT" and self.armed_auto:
                self.max_alt_m = max(self.max_alt_m, m.relative_alt / 1000.0)

    def close(self) -> None:
        self.sock.close()


def _stop(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)  # the ground station stops cleanly on SIGTERM
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


def test_arduplane_signing_key_installed_signed_gcs_flies_unsigned_refused(tmp_path: Path) -> None:
    t0 = time.monotonic()
    p1, p2 = free_udp_port(), free_udp_port()
    ap = start_arduplane(tmp_path / "arduplane", serials=[f"udpclient:127.0.0.1:{p1}", f"udpclient:127.0.0.1:{p2}"])
    procs: list[subprocess.Popen[str]] = []
    observer: _Observer | None = None
    try:
        signed_cfg = _config(tmp_path, ap, "signed", f"{{signing_key: {KEY_HEX}, require_signing: true}}")
        rogue_cfg = _config(tmp_path, ap, "rogue", "{signing_key: null}")

        # 1. install the key as a user does, over SERIAL0 (the USB port of a real board)
        setup = subprocess.run([str(EXE), "setup-signing", "--connect", ap.connect, "--config", str(signed_cfg),
                                "--timeout", "40"], cwd=ROOT, capture_output=True, text=True, timeout=90)
        context = f"setup-signing out:\n{setup.stdout}\nerr:\n{setup.stderr[-2000:]}\nSITL:\n{ap.tail()}"
        assert setup.returncode == 0, context
        assert f"sys {ap.sysid}: key installed" in setup.stdout, context
        assert KEY_HEX not in setup.stdout + setup.stderr, "the key itself is never printed"
        t_key = time.monotonic()

        # 2. the signed ground station on SERIAL1 and an unsigned one on SERIAL2, at once, both with --takeoff
        env = dict(os.environ)
        signed_tlog, rogue_tlog = tmp_path / "signed.tlog", tmp_path / "rogue.tlog"
        common = ["--json-log", "--takeoff", "--duration", f"{FLY_TIMEOUT_S:g}"]
        procs.append(subprocess.Popen([str(EXE), "--connect", f"udpin:127.0.0.1:{p1}", "--config", str(signed_cfg),
                                       "--tlog", str(signed_tlog), *common],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        procs.append(subprocess.Popen([str(EXE), "--connect", f"udpin:127.0.0.1:{p2}", "--config", str(rogue_cfg),
                                       "--sysid", str(ROGUE_SYSID), "--tlog", str(rogue_tlog), *common],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        observer = _Observer(ap.port)
        end = time.monotonic() + FLY_TIMEOUT_S
        while time.monotonic() < end and observer.max_alt_m < 20.0 and all(p.poll() is None for p in procs):
            observer.poll()
        t_flying = time.monotonic()
        signed_err, rogue_err = (_stop(p) for p in procs)
        signed, rogue = _records(signed_err), _records(rogue_err)
        context = (f"signed ground station:\n{signed_err[-3000:]}\nunsigned ground station:\n{rogue_err[-3000:]}\n"
                   f"SITL:\n{ap.tail()}")

        # the signed one flies it: its mission uploaded and verified, armed in AUTO and climbing
        assert observer.max_alt_m >= 20.0, (observer.max_alt_m, context)
        uploads = [r for r in signed if r.get("event") == "upload"]
        assert uploads and uploads[0]["ok"] and uploads[0]["verified"], context
        assert "Traceback" not in signed_err + rogue_err, context
        # nothing of the aircraft's was dropped as unsigned by the signed ground station (it signs everything)
        assert not [r for r in signed if "dropped" in r["message"] and f"from {ap.sysid}/" in r["message"]], context

        # the unsigned one hears the aircraft (its telemetry is signed, not encrypted) but gets no answer at all
        assert [r for r in rogue if r.get("event") == "discovered" and r["sysid"] == ap.sysid], context
        assert [r for r in rogue if r["level"] == "warning" and f"sys {ap.sysid} signs its messages" in r["message"]], context
        assert not [r for r in rogue if r.get("event") in ("upload", "mission_downloaded")], context
        sent = _tlog(rogue_tlog)
        asked = [m for m in sent if m.get_srcSystem() == ROGUE_SYSID
                 and m.get_type() in ("COMMAND_LONG", "MISSION_REQUEST_LIST", "MISSION_COUNT")]
        answers = [m for m in sent if m.get_srcSystem() == ap.sysid
                   and m.get_type() in ("COMMAND_ACK", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST",
                                        "MISSION_REQUEST_INT", "MISSION_ACK")]
        assert asked, ("the unsigned ground station asked nothing", context)
        assert not answers, ([m.get_type() for m in answers], context)
        print(f"ArduPlane signing: SITL up {ap.gps_fix_s:.1f} s, key installed in {t_key - t0 - ap.gps_fix_s:.1f} s, "
              f"signed GCS airborne in AUTO {t_flying - t_key:.1f} s later; unsigned GCS asked {len(asked)} time(s), "
              f"0 answers; total {time.monotonic() - t0:.1f} s")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        if observer is not None:
            observer.close()
        ap.stop()
    # where the key lives: ArduPilot's storage, the SITL's eeprom.bin in its working folder
    assert bytes.fromhex(KEY_HEX) in (ap.workdir / "eeprom.bin").read_bytes()
