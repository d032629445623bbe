"""Installing a signing key with SETUP_SIGNING (``gcs-planner setup-signing``): the install's decisions
against a scripted aircraft that behaves as ArduPilot's GCS_Signing.cpp does, and the CLI's errors.

The real thing, against ArduPlane SITL, is tests/test_autopilot_signing.py.
"""

from __future__ import annotations

import logging

import pytest

from gcs_planner.app.cli import main
from gcs_planner.mavlink.fleet import Fleet
from gcs_planner.mavlink.link import MemoryLink
from gcs_planner.mavlink.link import mavlink2 as m
from gcs_planner.mavlink.signing import SigningKey, SigningPolicy
from gcs_planner.mavlink.signing_setup import install_key

KEY = SigningKey(secret=bytes.fromhex("00112233445566778899aabbccddeeff" * 2))
OTHER = SigningKey(secret=bytes(range(32)))


class _ArduPilotLike:
    """The aircraft end: a HEARTBEAT per poll; SETUP_SIGNING refused while armed, else the key taken and
    used to sign from then on; with a key, unsigned messages dropped unless ``channel0``."""

    def __init__(self, link: MemoryLink, *, armed: bool = False, key: SigningKey | None = None,
                 channel0: bool = False, deaf: bool = False) -> None:
        self.link, self.armed, self.channel0, self.deaf = link, armed, channel0, deaf
        self.setups = 0
        if key is not None:
            self._use(key)

    def _use(self, key: SigningKey) -> None:
        self.link.enable_signing(SigningPolicy(key=key, require=not self.channel0))

    def poll(self) -> None:
        while (msg := self.link.recv(0.0)) is not None:
            if msg.get_type() == "SETUP_SIGNING" and not self.deaf:
                self.setups += 1
                if self.armed:
                    self.link.send(m.MAVLink_statustext_message(m.MAV_SEVERITY_WARNING,
                                                                b"ERROR: Won't setup signing when armed"))
                else:
                    self._use(SigningKey(secret=bytes(msg.secret_key)))
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (m.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.link.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA, base, 0,
                                                   m.MAV_STATE_STANDBY, 3))


class _Driven:
    """The ground station's end; every recv lets the aircraft run first (no threads, no real waiting)."""

    def __init__(self, link: MemoryLink, aircraft: _ArduPilotLike | None) -> None:
        self.link, self.aircraft = link, aircraft
        self.connection = "memory"
        self.signing = None

    def send(self, msg):  # noqa: ANN001, ANN201
        self.link.send(msg)

    def write(self, data: bytes) -> None:
        self.link.write(data)

    def recv(self, timeout_s: float = 0.0):  # noqa: ANN201
        if self.aircraft is not None:
            self.aircraft.poll()
        return self.link.recv(0.0)

    def close(self) -> None:
        pass


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 0.05
        return self.t


def _install(aircraft_kw: dict | None, *, timeout_s: float = 5.0):  # noqa: ANN202
    gcs, plane = MemoryLink.pair()
    aircraft = _ArduPilotLike(plane, **aircraft_kw) if aircraft_kw is not None else None
    results = install_key([_Driven(gcs, aircraft)], KEY, timeout_s=timeout_s, clock=_Clock())
    return results, aircraft


def test_a_fresh_aircraft_takes_the_key_and_is_counted_only_once_it_signs_with_it():
    results, plane = _install({})
    assert [(r.sysid, r.installed) for r in results] == [(1, True)]
    assert results[0].detail.startswith("key installed") and plane.setups >= 1


def test_an_aircraft_already_signing_with_the_key_is_sent_nothing():
    results, plane = _install({"key": KEY})
    assert results[0].installed and results[0].detail.startswith("key already installed")
    assert plane.setups == 0


def test_an_armed_aircraft_is_left_alone():
    results, plane = _install({"armed": True})
    assert not results[0].installed and "armed" in results[0].detail
    assert plane.setups == 0


def test_an_aircraft_with_another_key_refuses_an_unsigned_setup_off_channel_0_and_the_reason_is_given():
    results, plane = _install({"key": OTHER}, timeout_s=3.0)
    assert not results[0].installed and "another key" in results[0].detail and "SERIAL0" in results[0].detail
    # on its channel 0 (USB) the same unsigned SETUP_SIGNING replaces the key
    results, plane = _install({"key": OTHER, "channel0": True})
    assert results[0].installed and plane.setups >= 1


def test_an_aircraft_that_ignores_it_is_not_counted_and_the_setup_is_sent_again():
    results, plane = _install({"deaf": True}, timeout_s=3.0)
    assert not results[0].installed and "still unsigned" in results[0].detail
    assert "sent SETUP_SIGNING 3 time(s)" in results[0].detail  # once a second for 3 s


def test_a_link_with_no_aircraft_is_reported():
    results, _ = _install(None, timeout_s=1.0)
    assert [(r.sysid, r.installed) for r in results] == [(0, False)]
    assert "no aircraft heard within 1 s" in results[0].detail


def test_an_unsigned_fleet_warns_once_when_the_aircraft_signs(caplog):
    gcs, plane_end = MemoryLink.pair()
    plane = _ArduPilotLike(plane_end, key=KEY)
    fleet = Fleet([gcs], own_sysid=255)
    plane.poll()
    with caplog.at_level(logging.WARNING, logger="gcs_planner.mavlink.fleet"):
        fleet.poll(0.0)
        plane.poll()
        fleet.poll(1.0)
    warned = [r.getMessage() for r in caplog.records if "signs its messages" in r.getMessage()]
    assert warned == ["sys 1 signs its messages (MAVLink 2 signing) and this ground station has no key "
                      "(link.signing_key): it will ignore our commands and mission uploads"]


def test_a_signed_fleet_does_not_warn(caplog):
    gcs, plane_end = MemoryLink.pair()
    plane = _ArduPilotLike(plane_end, key=KEY)
    gcs.enable_signing(SigningPolicy(key=KEY, require=True))
    fleet = Fleet([gcs], own_sysid=255)
    plane.poll()
    with caplog.at_level(logging.WARNING, logger="gcs_planner.mavlink.fleet"):
        fleet.poll(0.0)
    assert 1 in fleet.vehicles
    assert not [r for r in caplog.records if "signs its messages" in r.getMessage()]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "exactly one of --config CONFIG.yaml (its link.signing_key) or --key KEY"),
        (["--config", "configs/paper.yaml", "--key", "x"], "exactly one of --config"),
        (["--config", "configs/paper.yaml"], "configs/paper.yaml has no link.signing_key"),
        (["--key", "ab" * 31], "expected 64 hexadecimal characters, found 62"),
        (["--key", "ab" * 32, "--connect", "udp:127.0.0.1:99999"], "--connect udp:127.0.0.1:99999"),
    ],
)
def test_setup_signing_user_mistakes_exit_2_with_a_message(capsys, extra, message):
    assert main(["setup-signing", "--connect", "udpin:127.0.0.1:0", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert "ab" * 31 not in err  # a key, even a wrong one, is never echoed


def test_an_aircraft_signing_with_the_key_but_an_old_clock_is_not_counted_and_told_so():
    gcs, plane_end = MemoryLink.pair()
    plane = _ArduPilotLike(plane_end, key=KEY)
    plane_end.mav.signing.timestamp = 1  # 2015: far more than a minute behind, as after a reboot without GPS
    plane_end.signing.before_send = lambda mav: None  # keep its clock where it is
    results = install_key([_Driven(gcs, plane)], KEY, timeout_s=2.0, clock=_Clock())
    assert not results[0].installed and "timestamps more than a minute behind" in results[0].detail
