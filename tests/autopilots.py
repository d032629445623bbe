"""Real autopilot SITLs (ArduPlane, PX4) for the ``autopilot`` tests.

The binaries are found through the environment, never searched for:

- ``GCS_ARDUPLANE_SITL``: the ``arduplane`` SITL binary; its defaults file ``plane.parm``
  beside it.
- ``GCS_PX4_SITL``: the PX4 ``px4_sitl`` build folder holding ``bin/px4`` and ``etc/``.

Unset, the tests that use them skip with a reason that says how to set them. Each start
is in a fresh working directory, in its own process group, on loopback ports that were
free; the autopilot's GCS link sends to a UDP port that nobody else uses (not 14550, so a
developer's QGroundControl and other tests do not collide), and a start returns only
after a HEARTBEAT and a 3-D GPS fix. :meth:`RunningAutopilot.stop` ends exactly the process
group it started (SIGTERM, then SIGKILL) and checks that nothing of it is left.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

__all__ = [
    "ARDUPLANE_ENV",
    "ARDUPLANE_HOME",
    "PX4_ENV",
    "PX4_HOME",
    "RunningAutopilot",
    "arduplane_binary",
    "one_aircraft_config",
    "free_udp_port",
    "px4_build",
    "running",
    "start_arduplane",
    "start_px4",
]

ARDUPLANE_ENV = "GCS_ARDUPLANE_SITL"
PX4_ENV = "GCS_PX4_SITL"
ARDUPLANE_HOME = (-35.363261, 149.165230, 584.0)  # lat_deg, lon_deg, alt_m (AMSL): ArduPilot's CMAC
PX4_HOME = (47.397742, 8.545595, 489.0)  # PX4's SIH default (Zurich)
READY_TIMEOUT_S = 60.0
_STOP_GRACE_S = 5.0


# --------------------------------------------------------------------- locating


def arduplane_binary() -> Path:
    """The ArduPlane SITL binary named by ``GCS_ARDUPLANE_SITL``; skips the test when unset."""
    value = os.environ.get(ARDUPLANE_ENV, "").strip()
    if not value:
        pytest.skip(f"set {ARDUPLANE_ENV} to an arduplane SITL binary (./waf configure --board sitl && ./waf plane; "
                    f"then build/sitl/bin/arduplane), e.g. ../shared/autopilots/ardupilot/arduplane")
    path = Path(value).expanduser().resolve()
    if not path.is_file() or not os.access(path, os.X_OK):
        pytest.fail(f"{ARDUPLANE_ENV}={value}: not an executable file (the arduplane SITL binary)")
    if not (path.parent / "plane.parm").is_file():
        pytest.fail(f"{ARDUPLANE_ENV}={value}: no plane.parm beside it (copy ArduPilot's "
                    f"Tools/autotest/models/plane.parm there)")
    return path


def px4_build() -> Path:
    """The PX4 build folder named by ``GCS_PX4_SITL``; skips the test when unset."""
    value = os.environ.get(PX4_ENV, "").strip()
    if not value:
        pytest.skip(f"set {PX4_ENV} to a PX4 px4_sitl build folder holding bin/px4 and etc/ (make px4_sitl; "
                    f"then build/px4_sitl_default), e.g. ../shared/autopilots/px4")
    path = Path(value).expanduser().resolve()
    if not (path / "bin" / "px4").is_file() or not (path / "etc" / "init.d-posix" / "rcS").is_file():
        pytest.fail(f"{PX4_ENV}={value}: no bin/px4 and etc/init.d-posix/rcS in it (a px4_sitl build folder)")
    return path


# --------------------------------------------------------------------- ports


def _free(port: int, kind: int = socket.SOCK_DGRAM) -> bool:
    """Whether ``port`` can be bound (UDP by default, ``socket.SOCK_STREAM`` for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for a SITL serial's ``udpclient:``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listener() -> socket.socket:
    """A UDP socket on a free loopback port: where the autopilot's GCS link will send."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _arduplane_instance() -> int:
    """The first ``-I N`` whose ports are free: TCP 5760/5762/5763 + 10 N, UDP 5501 + 10 N (RC in)."""
    for n in range(0, 40):
        if all(_free(p + 10 * n, socket.SOCK_STREAM) for p in (5760, 5762, 5763)) and _free(5501 + 10 * n):
            return n
    raise RuntimeError("no free ArduPilot SITL instance in -I0..39 (TCP 5760 + 10 N, UDP 5501 + 10 N all taken)")


def _px4_server_running(n: int) -> bool:
    path = f"/tmp/px4-sock-{n}"
    if not os.path.exists(path):
        return False
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(path)
        except OSError:
            return False  # a stale file of a PX4 that was killed: PX4 replaces it
    return True


def _px4_instance() -> int:
    """The first ``-i N`` (0-9) with no PX4 server and its UDP ports free (px4-rc.mavlink, px4-rc.sihsim)."""
    for n in range(0, 10):
        ports = (18570 + n, 14580 + n, 14280 + n, 13030 + n, 19450 + n)
        if not _px4_server_running(n) and all(_free(p) for p in ports):
            return n
    raise RuntimeError("no free PX4 SITL instance in -i 0..9 (a PX4 server or its UDP ports in use)")


# --------------------------------------------------------------------- processes


def _group_members(pgid: int) -> list[int]:
    """Live processes (not zombies) whose process group is ``pgid``."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # state ppid pgrp ...
        if fields[0] != "Z" and int(fields[2]) == pgid:
            pids.append(int(entry))
    return pids


@dataclass(slots=True, kw_only=True)
class RunningAutopilot:
    """One started SITL.

    Attributes
    ----------
    flavour : ``ardupilot`` or ``px4`` (as the ground station names them)
    sysid : MAVLink system id it reports
    port : UDP port on 127.0.0.1 its GCS link sends to (free when this is returned)
    home : (lat_deg, lon_deg, alt_m) it was started at, altitude above mean sea level
    workdir : its scratch working directory
    heartbeat_s, gps_fix_s : wall seconds from the start to its first HEARTBEAT and to a 3-D fix
    """

    flavour: str
    sysid: int
    port: int
    home: tuple[float, float, float]
    workdir: Path
    heartbeat_s: float
    gps_fix_s: float
    proc: subprocess.Popen[bytes]
    output: Path
    cleanup: list[Path] = field(default_factory=list)
    instance: int = 0  # ArduPilot's -I N / PX4's -i N (its other ports derive from it)

    @property
    def connect(self) -> str:
        """The ``--connect`` string for the ground station."""
        return f"udpin:127.0.0.1:{self.port}"

    def tail(self, lines: int = 30) -> str:
        """The end of the autopilot's own output (stdout and stderr)."""
        try:
            text = self.output.read_text(errors="replace")
        except OSError:
            return "(no output)"
        return "\n".join(text.splitlines()[-lines:])

    def stop(self) -> None:
        """SIGTERM its process group, SIGKILL after 5 s, and check that nothing of it is left."""
        pgid = self.proc.pid  # start_new_session: the leader's pid is the group id
        for sig, wait_s in ((signal.SIGTERM, _STOP_GRACE_S), (signal.SIGKILL, _STOP_GRACE_S)):
            try:
                os.killpg(pgid, sig)
            except ProcessLookupError:
                pass
            end = time.monotonic() + wait_s
            while time.monotonic() < end:
                if self.proc.poll() is not None and not _group_members(pgid):
                    break
                time.sleep(0.05)
            else:
                continue
            break
        if self.proc.poll() is None:
            self.proc.wait(timeout=2.0)
        left = _group_members(pgid)
        for path in self.cleanup:
            if path.exists() and not path.is_dir():
                path.unlink()
        assert not left, f"{self.flavour} SITL: processes {left} of group {pgid} still alive after SIGKILL"


def _wait_ready(sock: socket.socket, proc: subprocess.Popen[bytes], output: Path, what: str,
                t0: float, timeout_s: float) -> tuple[int, float, float]:
    """Read the GCS link until a HEARTBEAT and a GPS_RAW_INT with fix_type >= 3.

    GPS_RAW_INT is polled with MAV_CMD_REQUEST_MESSAGE (one message each, no stream is
    set up, so the ground station under test still has to ask for its telemetry).
    Returns (sysid, seconds to heartbeat, seconds to fix).
    """
    link = mav.MAVLink(None, srcSystem=254, srcComponent=190)
    link.robust_parsing = True
    sock.settimeout(0.2)
    sysid = compid = None
    peer = None
    hb_s = fix_s = None
    next_poll = 0.0
    while True:
        now = time.monotonic()
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode} before it was ready; its output ends:\n"
                               f"{_tail(output)}")
        if now - t0 > timeout_s:
            got = ("no HEARTBEAT" if hb_s is None else f"a HEARTBEAT after {hb_s:.1f} s but no 3-D GPS fix")
            raise RuntimeError(f"{what}: {got} within {timeout_s:.0f} s on UDP {sock.getsockname()[1]}; "
                               f"its output ends:\n{_tail(output)}")
        if peer is not None and sysid is not None and now >= next_poll:
            next_poll = now + 0.5
            cmd = mav.MAVLink_command_long_message(sysid, compid, mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                                   float(mav.MAVLINK_MSG_ID_GPS_RAW_INT), 0, 0, 0, 0, 0, 0)
            sock.sendto(cmd.pack(link), peer)
        try:
            data, addr = sock.recvfrom(65535)
        except TimeoutError:
            continue
        for msg in link.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "HEARTBEAT" and hb_s is None and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                hb_s = time.monotonic() - t0
                sysid, compid, peer = msg.get_srcSystem(), msg.get_srcComponent(), addr
            elif kind == "GPS_RAW_INT" and msg.fix_type >= 3 and fix_s is None:
                fix_s = time.monotonic() - t0
        if hb_s is not None and fix_s is not None:
            assert sysid is not None
            return sysid, hb_s, fix_s


def _tail(path: Path, lines: int = 30) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no output)"


def _started(argv: list[str], *, cwd: Path, env: dict[str, str] | None, output: Path) -> subprocess.Popen[bytes]:
    with output.open("wb") as out:
        return subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)


def start_arduplane(workdir: Path, *, home: tuple[float, float, float] = ARDUPLANE_HOME, heading_deg: float = 0.0,
                    speedup: float = 10.0, timeout_s: float = READY_TIMEOUT_S, sysid: int | None = None,
                    serials: Sequence[str] = (), params: dict[str, float] | None = None) -> RunningAutopilot:
    """Start ArduPlane SITL in ``workdir``; return once it has a heartbeat and a 3-D fix.

    ``params``: parameters set at boot (a defaults file after ``plane.parm``), for those that
    take effect only at boot (``MNT1_TYPE``).

    ``sysid``: its MAVLink system id (``--sysid``; default the parameter's, 1), distinct per
    aircraft of a fleet. ``serials``: where SERIAL1, SERIAL2, ... go instead of their TCP
    ports (``udpclient:127.0.0.1:PORT``, see :func:`free_udp_port`); SERIAL0, the link the
    start waits on, always goes to :attr:`RunningAutopilot.port`.
    """
    binary = arduplane_binary()
    workdir.mkdir(parents=True, exist_ok=True)
    output = workdir / "arduplane.out"
    sock = _listener()
    port = int(sock.getsockname()[1])
    try:
        instance = _arduplane_instance()
        defaults = str(binary.parent / "plane.parm")
        if params:
            extra = workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
            defaults += f",{extra}"
        argv = [str(binary), "--model", "plane", "--speedup", f"{speedup:g}",
                "--defaults", defaults, f"-I{instance}",
                "--home", f"{home[0]},{home[1]},{home[2]:g},{heading_deg:g}", "--wipe",
                "--serial0", f"udpclient:127.0.0.1:{port}"]
        for i, spec in enumerate(serials, start=1):
            argv += [f"--serial{i}", spec]
        if sysid is not None:
            argv += ["--sysid", str(sysid)]
        t0 = time.monotonic()
        proc = _started(argv, cwd=workdir, env=None, output=output)
        try:
            sysid, hb_s, fix_s = _wait_ready(sock, proc, output, f"ArduPlane SITL (-I{instance})", t0, timeout_s)
        except BaseException:
            RunningAutopilot(flavour="ardupilot", sysid=0, port=port, home=home, workdir=workdir, heartbeat_s=0.0,
                             gps_fix_s=0.0, proc=proc, output=output).stop()
            raise
    finally:
        sock.close()
    return RunningAutopilot(flavour="ardupilot", sysid=sysid, port=port, home=home, workdir=workdir,
                            heartbeat_s=hb_s, gps_fix_s=fix_s, proc=proc, output=output, instance=instance)


_PX4_GCS_LINE = re.compile(r"^(mavlink start -x -u \$udp_gcs_port_local)(.*)$", re.MULTILINE)


def _px4_path_dir(build: Path, into: Path, gcs_port: int) -> Path:
    """A folder for the front of PX4's PATH: its ``px4-*`` command links and a px4-rc.mavlink whose GCS link sends to ``gcs_port``.

    rcS sources ``px4-rc.mavlink`` through PATH (its own etc/init.d-posix is appended last),
    so the copy here wins; the only change is ``-o PORT -t 127.0.0.1`` on the GCS link,
    which otherwise sends to 14550. A build copied without its symlinks (``bin/px4-*`` as
    plain files) gets them again from ``MODULES.txt``.
    """
    into.mkdir(parents=True, exist_ok=True)
    shipped = (build / "etc" / "init.d-posix" / "px4-rc.mavlink").read_text()
    text, n = _PX4_GCS_LINE.subn(rf"\1 -o {gcs_port} -t 127.0.0.1\2", shipped, count=1)
    if n != 1:
        raise RuntimeError(f"{build}/etc/init.d-posix/px4-rc.mavlink: no 'mavlink start -x -u $udp_gcs_port_local' "
                           f"line to move the GCS link off UDP 14550")
    (into / "px4-rc.mavlink").write_text(text)
    bin_dir = build / "bin"
    if not (bin_dir / "px4-commander").is_symlink():
        modules = build / "MODULES.txt"
        if not modules.is_file():
            raise RuntimeError(f"{bin_dir}: px4-* are not links to px4 and there is no {modules} to make them from")
        (into / "px4").symlink_to(bin_dir / "px4")
        for name in modules.read_text().split():
            target = bin_dir / "px4-alias.sh" if name == "alias.sh" else Path("px4")
            (into / f"px4-{name}").symlink_to(target)
    return into


def start_px4(workdir: Path, *, home: tuple[float, float, float] = PX4_HOME, speed_factor: float = 5.0,
              timeout_s: float = READY_TIMEOUT_S, params: dict[str, float] | None = None) -> RunningAutopilot:
    """Start PX4 SITL (SIH fixed-wing, airframe 10041) in ``workdir``; return once it has a heartbeat and a 3-D fix."""
    build = px4_build()
    workdir.mkdir(parents=True, exist_ok=True)
    output = workdir / "px4.out"
    sock = _listener()
    port = int(sock.getsockname()[1])
    try:
        instance = _px4_instance()
        path_dir = _px4_path_dir(build, workdir / "path", port)
        rundir = workdir / "run"
        rundir.mkdir()
        exe = path_dir / "px4" if (path_dir / "px4").exists() else build / "bin" / "px4"
        env = dict(os.environ)
        env.update(PATH=f"{path_dir}{os.pathsep}{build / 'bin'}{os.pathsep}{env.get('PATH', '')}",
                   PX4_SYS_AUTOSTART="10041", PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="sihsim_airplane",
                   PX4_SIM_SPEED_FACTOR=f"{speed_factor:g}", PX4_HOME_LAT=f"{home[0]}", PX4_HOME_LON=f"{home[1]}",
                   PX4_HOME_ALT=f"{home[2]:g}")
        # parameters set at boot by rcS (its PX4_PARAM_<name> environment variables), e.g. MNT_MODE_IN
        env.update({f"PX4_PARAM_{k}": f"{v:g}" for k, v in (params or {}).items()})
        argv = [str(exe), "-d", "-i", str(instance), "-w", str(rundir), str(build / "etc")]
        t0 = time.monotonic()
        proc = _started(argv, cwd=rundir, env=env, output=output)
        cleanup = [Path(f"/tmp/px4-sock-{instance}")]
        try:
            sysid, hb_s, fix_s = _wait_ready(sock, proc, output, f"PX4 SITL (-i {instance})", t0, timeout_s)
        except BaseException:
            RunningAutopilot(flavour="px4", sysid=0, port=port, home=home, workdir=workdir, heartbeat_s=0.0,
                             gps_fix_s=0.0, proc=proc, output=output, cleanup=cleanup).stop()
            raise
    finally:
        sock.close()
    return RunningAutopilot(flavour="px4", sysid=sysid, port=port, home=home, workdir=workdir, heartbeat_s=hb_s,
                            gps_fix_s=fix_s, proc=proc, output=output, cleanup=cleanup, instance=instance)


def running(start: object, workdir: Path) -> Iterator[RunningAutopilot]:
    """Fixture body: start, hand over, stop (a start that fails fails the test with the autopilot's output)."""
    assert callable(start)
    try:
        ap = start(workdir)
    except RuntimeError as exc:
        pytest.fail(str(exc), pytrace=False)
    try:
        yield ap
    finally:
        ap.stop()


def one_aircraft_config(path: Path, ap: RunningAutopilot, *, name: str, extra: str = "") -> Path:
    """Write a small config whose origin is ``ap``'s home (the aircraft starts inside the area), one aircraft, no city.

    ``extra`` is appended as YAML (e.g. a ``link:`` section).
    """
    lat, lon, alt = ap.home
    path.write_text(f"""\
name: {name}
origin: {{lat_deg: {lat}, lon_deg: {lon}, alt_m: {alt}}}
area: {{x_m: [-600, 600], y_m: [-600, 600]}}
city: {{buildings: []}}
airframe: {{speed_min_m_s: 15, speed_max_m_s: 28, turn_radius_min_m: 150, altitude_m: 100}}
camera: {{fov_deg: 120, range_max_m: 800}}
vehicles:
  - {{id: 1, sysid: {ap.sysid}, position_m: [0, 0], heading_deg: 0, speed_m_s: 22}}
targets: []
planner: {{groups: 1, regroup_period_s: 60}}
{extra}""")
    return path
