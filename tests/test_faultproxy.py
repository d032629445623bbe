"""The fault-injection UDP proxy, alone and between the mission client and the SITL."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from gcs_planner.config.loader import load_scenario
from gcs_planner.errors import InputError, LinkError
from gcs_planner.tools.faultproxy import FaultProxy, Faults
from gcs_planner.mavlink.link import PymavlinkLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.mavlink.mission_protocol import RetryPolicy, UploadMachine, run, same_mission
from gcs_planner.planning.pipeline import build_plan
from sitl.settings import SitlSettings
from sitl.sim import Simulation
from sitl.testing import SimThread, upload_verified

pytestmark = pytest.mark.integration

#: What works at 30 % loss each way (see the benchmark): resend after 0.5 s, 20 times.
LOSSY_POLICY = RetryPolicy(timeout_s=0.5, retries=20)


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(1.0)
    return s


def _collect(sock: socket.socket, quiet_s: float = 0.3, limit: int = 100_000) -> list[bytes]:
    out = []
    sock.settimeout(quiet_s)
    for _ in range(limit):
        try:
            out.append(sock.recvfrom(65535)[0])
        except TimeoutError:
            break
    return out


def _send_numbered(client: socket.socket, dest, n: int, target: socket.socket, pace_s: float = 0.0) -> list[int]:
    """Send 0..n-1, draining the target every 50 so no socket buffer overflows; the ids received."""
    got: list[int] = []
    for start in range(0, n, 50):
        for i in range(start, min(n, start + 50)):
            client.sendto(i.to_bytes(4, "big"), dest)
            if pace_s:
                time.sleep(pace_s)
        got += [int.from_bytes(d, "big") for d in _collect(target, 0.05)]
    got += [int.from_bytes(d, "big") for d in _collect(target, 0.3)]
    return got


def test_relays_both_ways_in_order_without_faults():
    target, client = _udp(), _udp()
    with FaultProxy(target=target.getsockname(), rng=np.random.default_rng(0)) as proxy:
        assert _send_numbered(client, proxy.address, 200, target) == list(range(200))
        # the target answers whoever relayed to it: the proxy, which sends it on to the client
        client.sendto(b"hello", proxy.address)
        data, relay = target.recvfrom(100)
        assert data == b"hello" and relay != client.getsockname()
        for i in range(20):
            target.sendto(b"r%d" % i, relay)
        assert _collect(client) == [b"r%d" % i for i in range(20)]
        st = proxy.stats
        assert st["to_target"].forwarded == 201 and st["to_client"].forwarded == 20
        assert proxy.client == client.getsockname()
    target.close()
    client.close()


@pytest.mark.slow
def test_loss_rate_and_the_same_seed_drop_the_same_datagrams():
    runs = []
    for _ in range(2):
        target, client = _udp(), _udp()
        with FaultProxy(target=target.getsockname(), to_target=Faults(loss=0.3), rng=np.random.default_rng(42)) as proxy:
            got = _send_numbered(client, proxy.address, 1000, target)
            assert proxy.stats["to_target"].dropped == 1000 - len(got)
        runs.append(got)
        target.close()
        client.close()
    assert runs[0] == runs[1]  # deterministic
    assert 640 <= len(runs[0]) <= 760  # 700 expected, sd 14.5
    assert runs[0] == sorted(runs[0])


@pytest.mark.slow
def test_duplicate_delay_and_reorder():
    target, client = _udp(), _udp()
    with FaultProxy(target=target.getsockname(), to_target=Faults(duplicate=1.0), rng=np.random.default_rng(1)) as proxy:
        got = _send_numbered(client, proxy.address, 100, target)
        assert got == [i for i in range(100) for _ in range(2)]
        proxy.set_faults(to_target=Faults(delay_s=0.15, jitter_s=0.05))
        t0 = time.monotonic()
        client.sendto(b"late", proxy.address)
        target.settimeout(2.0)
        assert target.recvfrom(10)[0] == b"late"
        assert 0.15 <= time.monotonic() - t0 < 1.0
        proxy.set_faults(to_target=Faults(reorder=0.3, reorder_delay_s=0.02))
        got = _send_numbered(client, proxy.address, 300, target, pace_s=0.001)
        assert sorted(got) == list(range(300)) and got != sorted(got)
        assert proxy.stats["to_target"].reordered > 50
    target.close()
    client.close()


def test_full_loss_and_clean_stop_releases_the_port():
    target, client = _udp(), _udp()
    proxy = FaultProxy(target=target.getsockname(), to_target=Faults(loss=1.0), rng=np.random.default_rng(3)).start()
    port = proxy.address[1]
    assert _send_numbered(client, proxy.address, 100, target) == []
    t0 = time.monotonic()
    proxy.stop()
    assert time.monotonic() - t0 < 0.5
    again = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    again.bind(("127.0.0.1", port))  # the port was released
    again.close()
    target.close()
    client.close()


def test_bad_settings_raise():
    with pytest.raises(InputError, match="loss"):
        Faults(loss=1.5)
    with pytest.raises(InputError, match="delay_s"):
        Faults(delay_s=-1)
    with pytest.raises(InputError, match="duplicate"):
        Faults(duplicate=float("nan"))
    blocker = _udp()
    with pytest.raises(LinkError, match="cannot bind"):
        FaultProxy(target=("127.0.0.1", 9), listen=blocker.getsockname(), rng=np.random.default_rng(0))
    blocker.close()


def test_command_line_by_hand():
    target = _udp()
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs_planner.tools.faultproxy", "--listen", "127.0.0.1:0",
         "--target", f"127.0.0.1:{target.getsockname()[1]}", "--loss", "0,0.5", "--delay-ms", "5", "--seed", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        line = proc.stdout.readline()
        match = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
        assert match, line
        client = _udp()
        client.sendto(b"ping", ("127.0.0.1", int(match.group(1))))
        target.settimeout(5.0)
        assert target.recvfrom(10)[0] == b"ping"
        client.close()
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "to_target: 1 in, 1 out" in out and "Traceback" not in err
    bad = subprocess.run([sys.executable, "-m", "gcs_planner.tools.faultproxy", "--listen", "127.0.0.1:0",
                          "--target", "127.0.0.1:9", "--loss", "2"], capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "probability" in bad.stderr and "Traceback" not in bad.stderr
    target.close()


# --------------------------------------------------------------------------- through the SITL


@pytest.fixture(scope="module")
def missions():
    sc = load_scenario("configs/paper.yaml")
    plan = build_plan(sc.targets, sc.vehicles, sc, rng=np.random.default_rng(sc.planner.seed), clock=time.perf_counter)
    return sc, plan.missions[2], plan.missions[3]  # 8 and 5 items


class _Bench:
    """One SITL aircraft paced at x10 behind a proxy; the GCS runs on the simulator's clock."""

    def __init__(self, scenario, seed: int) -> None:
        self.sim = Simulation(scenario, SitlSettings(), vehicles=1, world=False)
        server = PymavlinkLink("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.sim.attach(server)
        self.proxy = FaultProxy(target=server.address, rng=np.random.default_rng(seed))
        self.link = PymavlinkLink(f"udpout:127.0.0.1:{self.proxy.address[1]}")
        self.thread = SimThread(self.sim, speedup=10.0)

    def clock(self) -> float:
        return self.sim.now_s

    def __enter__(self):
        self.thread.start()
        self.proxy.start()
        time.sleep(0.2)
        self.link.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        return self

    def loss(self, p: float) -> None:
        self.proxy.set_faults(to_target=Faults(loss=p), to_client=Faults(loss=p))

    def __exit__(self, *exc):
        self.proxy.stop()
        self.thread.stop()
        self.link.close()


@pytest.mark.slow
def test_upload_at_30_percent_loss_each_way_downloads_the_planned_mission(missions):
    sc, eight, five = missions
    with _Bench(sc, seed=30) as b:
        b.loss(0.3)
        for items in (eight, five):
            r = upload_verified(b.link, items, target_system=1, clock=b.clock, policy=LOSSY_POLICY, attempts=3)
            assert r.ok, r.reason
            assert same_mission(items, r.downloads[-1].items, skip_home=True)
        assert len(b.sim.autopilots[0].items) == len(five) - 1  # home is not stored as an item
        st = b.proxy.stats
        assert st["to_target"].dropped > 0 and st["to_client"].dropped > 0


@pytest.mark.slow
def test_full_loss_fails_cleanly_and_a_cut_mid_upload_leaves_a_partial_mission_a_verified_upload_repairs(missions):
    sc, eight, five = missions
    with _Bench(sc, seed=100) as b:
        assert upload_verified(b.link, five, target_system=1, clock=b.clock, policy=LOSSY_POLICY).ok
        before = b.sim.autopilots[0].items
        b.loss(1.0)
        short = RetryPolicy(timeout_s=0.5, retries=3)
        r = upload_verified(b.link, eight, target_system=1, clock=b.clock, policy=short, attempts=2)
        assert not r.ok and r.attempts == 2
        assert r.reason == "mission upload to sysid 1 failed after 2 attempt(s): upload timeout, download timeout"
        # adaptive (the default): each attempt resends on its RTO and gives up after the patience of silence, 2 s
        # of the simulator's clock; how many resends fit in it depends on the RTO and on how late a loaded machine
        # polls (at x10, 70 ms of wall is 0.7 s here), so between one and the patience over the RTO's floor
        assert all(1 <= u.resends <= short.patience_s / short.min_timeout_s for u in r.uploads), r.uploads
        assert all(u.duration_s >= short.patience_s - 1e-6 for u in r.uploads), r.uploads
        assert b.sim.autopilots[0].items == before  # nothing arrived: nothing changed
        # the link dies after the count and three items: the aircraft times the upload out
        b.loss(0.0)

        class CutAfter:
            def __init__(self, n):
                self.n = n

            def send(self, msg):
                b.link.send(msg)
                self.n -= 1
                if self.n == 0:
                    b.loss(1.0)

            def recv(self, timeout_s=0.0):
                return b.link.recv(timeout_s)

        up = run(UploadMachine(eight, target_system=1, policy=short), CutAfter(4), b.clock)
        assert not up.ok and up.reason == "timeout"
        end = time.monotonic() + 5.0
        while b.sim.servers[0].missions.uploading and time.monotonic() < end:
            time.sleep(0.05)
        assert not b.sim.servers[0].missions.uploading
        # not atomic, as ArduPlane: the first new item(s) stored over the previous mission, the rest of it after them
        after = b.sim.autopilots[0].items
        assert len(after) == min(len(before), len(eight) - 1)  # cut to the new count (home included)
        assert after[0] != before[0] and after[2:] == before[2:len(after)]
        assert any("timed out" in t for t in b.sim.servers[0].missions.rejected)
        b.loss(0.0)
        again = upload_verified(b.link, eight, target_system=1, clock=b.clock, policy=short)
        assert again.ok and len(b.sim.autopilots[0].items) == len(eight) - 1


# --------------------------------------------------------------------------- the default, adaptive policy (issue 12)


@pytest.mark.slow
def test_default_policy_uploads_at_30_percent_loss_each_way(missions):
    """The default policy (adaptive timeout) alone, no tuning: both missions verified through 30 % loss each way."""
    from gcs_planner.mavlink.mission_protocol import RttEstimator

    sc, eight, five = missions
    rtt = RttEstimator()  # one per link, as the fleet keeps one per aircraft
    with _Bench(sc, seed=31) as b:
        b.loss(0.3)
        for items in (eight, five):
            r = upload_verified(b.link, items, target_system=1, clock=b.clock, policy=RetryPolicy(), attempts=3, rtt=rtt,
                                poll_s=0.002)
            assert r.ok, r.reason
        assert rtt.samples > 5 and rtt.rto_s() < 1.0  # it learnt the loopback's round trip
        assert b.proxy.stats["to_target"].dropped > 0 and b.proxy.stats["to_client"].dropped > 0


@pytest.mark.slow
def test_default_policy_on_a_1_s_round_trip_makes_no_spurious_resends(missions):
    """500 ms each way (simulated: the proxy waits 50 ms of wall time with the SITL at x10): the adaptive
    timeout must not fall below the round trip, so no resend storm, and it is no slower than the guide's fixed one."""
    from gcs_planner.mavlink.mission_protocol import RttEstimator

    sc, eight, five = missions
    results = {}
    for name, policy in (("adaptive", RetryPolicy()), ("guide", RetryPolicy(timeout_s=1.5, retries=5, adaptive=False))):
        rtt = RttEstimator()
        with _Bench(sc, seed=7) as b:
            slow = Faults(delay_s=0.05)
            b.proxy.set_faults(to_target=slow, to_client=slow)
            rs = [upload_verified(b.link, items, target_system=1, clock=b.clock, policy=policy, rtt=rtt, poll_s=0.002)
                  for items in (five, eight)]
        assert all(r.ok for r in rs), [r.reason for r in rs]
        results[name] = rs
        if name == "adaptive":
            assert rtt.srtt_s == pytest.approx(1.0, abs=0.25)  # it measured the 1 s round trip
            assert 1.0 < rtt.rto_s() <= 1.5
    resends = {k: sum(u.resends for r in rs for u in (*r.uploads, *r.downloads)) for k, rs in results.items()}
    assert resends["adaptive"] <= 1, resends  # no spurious resends (the guide's 1.5 s makes none either)
    assert all(r.attempts == 1 for r in results["adaptive"])
    t_adaptive = sum(r.duration_s for r in results["adaptive"])
    t_guide = sum(r.duration_s for r in results["guide"])
    # no slower than the guide's fixed timeout: within 5% (a loaded machine stretches both by about that) and 1 s
    assert t_adaptive <= 1.05 * t_guide + 1.0, (t_adaptive, t_guide)
