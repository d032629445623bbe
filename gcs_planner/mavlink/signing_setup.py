"""Installing a MAVLink 2 signing key on aircraft with SETUP_SIGNING (``gcs-planner setup-signing``).

SETUP_SIGNING (id 256) carries the 32-byte key and an initial timestamp in
clear; the autopilot stores both (ArduPilot: in its parameter storage, the
SITL's ``eeprom.bin``) and from then on signs everything it sends on every
link and drops unsigned messages on every link but its channel 0 (SERIAL0, a
USB port on a board).  ArduPilot refuses the message while armed (STATUSTEXT
"ERROR: Won't setup signing when armed"); it accepts it unsigned on any link
while it holds no key, and once it holds one, unsigned only on channel 0 (on
the others it must be signed with the key held).

:func:`install_key` finds the aircraft on the links (their HEARTBEAT), leaves
an armed one alone, sends SETUP_SIGNING to each of the others and counts the
key installed only once a message from that aircraft carries a valid
signature made with the key.  An aircraft whose messages already verify with
the key is reported as such and not sent anything.
"""

from __future__ import annotations

__all__ = ["KeyInstall", "install_key"]

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .link import Link, MavMessage, mavlink2
from .signing import SignatureVerifier, SigningKey, signing_timestamp

_log = logging.getLogger(__name__)

_RESEND_S = 1.0  # a SETUP_SIGNING lost on the way is sent again after this long
_MORE_AIRCRAFT_S = 1.0  # after a link's first aircraft, listen this long for others on it
_POLL_S = 0.02


@dataclass(frozen=True, slots=True, kw_only=True)
class KeyInstall:
    """What became of one aircraft.

    Attributes
    ----------
    sysid : int
        The aircraft's MAVLink system id (0: no aircraft heard on the link).
    link : str
        The link's name (its connection string).
    installed : bool
        Its messages verify with the key (installed now or before).
    detail : str
        One line for the operator: what was done or why not.
    """

    sysid: int
    link: str
    installed: bool
    detail: str


@dataclass(slots=True)
class _Aircraft:
    sysid: int
    compid: int
    link_index: int
    armed: bool
    state: str = "found"  # found, sent, done
    sent_at: float = -1e9
    sends: int = 0
    statustext: str = ""
    verdicts: dict[str, int] | None = None


def _name(link: Link, index: int) -> str:
    return str(getattr(link, "connection", f"link {index}"))


def install_key(
    links: Sequence[Link],
    key: SigningKey,
    *,
    timeout_s: float = 10.0,
    clock: Callable[[], float] = time.monotonic,
    wall_clock: Callable[[], float] = time.time,
) -> list[KeyInstall]:
    """Install ``key`` on every aircraft heard on ``links``.

    Parameters
    ----------
    links : sequence of Link
        Links without signing of their own (the frames are verified here).
    key : SigningKey
    timeout_s : float, s
        How long to wait, from the start, for the aircraft and for their
        signed messages (wall time of ``clock``).
    clock : callable returning seconds
        Monotonic time of the waits.
    wall_clock : callable returning Unix seconds
        The initial signing timestamp sent with the key.

    Returns
    -------
    list of KeyInstall
        One per aircraft heard, in the order heard, and one with ``sysid`` 0
        per link on which none was heard.
    """
    t0 = clock()
    verifier = SignatureVerifier(key, wall_clock=wall_clock)
    found: dict[tuple[int, int], _Aircraft] = {}
    first_heard: dict[int, float] = {}

    def discovering(now: float) -> bool:
        return len(first_heard) < len(links) or any(now - t < _MORE_AIRCRAFT_S for t in first_heard.values())

    while True:
        now = clock()
        if now - t0 >= timeout_s:
            break
        got_any = False
        for i, link in enumerate(links):
            msg = link.recv(0.0)
            if msg is None:
                continue
            got_any = True
            _observe(msg, i, found, first_heard, verifier, now)
        for ac in found.values():
            _advance(ac, links[ac.link_index], key, now, wall_clock)
        if not discovering(now) and all(ac.state == "done" or ac.armed for ac in found.values()):
            break
        if not got_any:
            time.sleep(_POLL_S)
    results = [_result(ac, _name(links[ac.link_index], ac.link_index), timeout_s) for ac in found.values()]
    for i, link in enumerate(links):
        if i not in first_heard:
            results.append(KeyInstall(sysid=0, link=_name(link, i), installed=False,
                                      detail=f"no aircraft heard within {timeout_s:g} s"))
    return results


def _observe(msg: MavMessage, index: int, found: dict[tuple[int, int], _Aircraft], first_heard: dict[int, float],
             verifier: SignatureVerifier, now: float) -> None:
    """Note one message: a new aircraft, its armed state, its signature, its STATUSTEXT about signing."""
    src = (msg.get_srcSystem(), index)
    kind = msg.get_type()
    ac = found.get(src)
    if kind == "HEARTBEAT" and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID and msg.type != mavlink2.MAV_TYPE_GCS:
        armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        if ac is None:
            ac = found[src] = _Aircraft(sysid=src[0], compid=msg.get_srcComponent(), link_index=index, armed=armed,
                                        verdicts={})
            first_heard.setdefault(index, now)
        ac.armed = armed
    if ac is None:
        return
    verdict = verifier.check(msg)
    assert ac.verdicts is not None
    ac.verdicts[verdict] = ac.verdicts.get(verdict, 0) + 1
    if verdict == "signed" and ac.state != "done":
        ac.state = "done"
    if kind == "STATUSTEXT" and "sign" in str(msg.text).lower():
        ac.statustext = str(msg.text).strip()


def _advance(ac: _Aircraft, link: Link, key: SigningKey, now: float, wall_clock: Callable[[], float]) -> None:
    """Send (again) the SETUP_SIGNING of an aircraft that does not sign with the key yet."""
    if ac.state == "done" or ac.armed or now - ac.sent_at < _RESEND_S:
        return
    if ac.state == "found":
        _log.info("sys %d: sending SETUP_SIGNING (key %s)", ac.sysid, key.fingerprint)
    msg = mavlink2.MAVLink_setup_signing_message(ac.sysid, ac.compid, list(key.secret),
                                                 signing_timestamp(wall_clock()))
    link.send(msg)
    ac.state = "sent"
    ac.sent_at = now
    ac.sends += 1


def _result(ac: _Aircraft, link: str, timeout_s: float) -> KeyInstall:
    said = f" (it said: {ac.statustext!r})" if ac.statustext else ""
    if ac.state == "done":
        what = "installed" if ac.sends else "already installed"
        return KeyInstall(sysid=ac.sysid, link=link, installed=True,
                          detail=f"key {what}: its messages are signed with it{said}")
    if ac.armed:
        return KeyInstall(sysid=ac.sysid, link=link, installed=False,
                          detail=f"armed: not sent (ArduPilot refuses SETUP_SIGNING while armed); disarm first{said}")
    verdicts = ac.verdicts or {}
    if verdicts.get("replayed"):
        why = ("its messages carry the key's signature but timestamps more than a minute behind this computer's "
               "clock (or repeated ones): check both clocks")
    elif verdicts.get("bad_signature"):
        why = ("its messages are signed with another key: it only takes a new one unsigned on its channel 0 "
               "(ArduPilot's SERIAL0, the USB port), send it there")
    else:
        why = "its messages are still unsigned"
    return KeyInstall(sysid=ac.sysid, link=link, installed=False,
                      detail=f"not installed: sent SETUP_SIGNING {ac.sends} time(s), {why} after {timeout_s:g} s{said}")
