"""MAVLink 2 message signing: keys, outgoing signatures, incoming verification.

A signing key is 32 secret bytes shared by the ground station and the
aircraft.  It is written as 64 hexadecimal characters, either inline (config
``link.signing_key``) or in a file holding them (``gcs-sitl --signing-key
FILE``; surrounding whitespace and ``#`` comment lines are ignored).  The key
never appears in a log line, an exception message or a ``repr``: only its
:attr:`SigningKey.fingerprint` (8 hex characters of a hash) does.

Outgoing: :meth:`LinkSigning.configure` turns a pymavlink codec into a signing
one (pymavlink computes the signature: SHA-256 over key + frame, first 6
bytes); :meth:`LinkSigning.before_send` keeps the signing timestamp at least
the wall clock (units of 10 us since 2015-01-01 UTC, as the MAVLink guide
specifies), so a receiver that restarts does not mistake us for a replay.

Incoming: :class:`SignatureVerifier` checks what pymavlink's own check gets
wrong for a hostile link: the signature is verified *before* the stream's
timestamp is updated (pymavlink records the timestamp of any signed-looking
frame first, so one forged frame with a huge timestamp would make every
later genuine frame look like a replay).  A frame is ``signed`` (valid
signature, timestamp newer than the last one of its stream ``(link id,
system, component)``, and a new stream at most 60 s behind our clock),
``unsigned``, ``bad_signature`` (wrong key or tampered) or ``replayed``.

The codec that parses incoming frames is left without a key, so pymavlink
never rejects or half-checks anything itself; the link asks the verifier and
either drops what is not ``signed`` (``require=True``) or passes everything
on with ``msg.get_signed()`` telling which was genuine (``require=False``, the
SITL's mode: it decides per message type).
"""

from __future__ import annotations

__all__ = [
    "SIGNING_EPOCH_UNIX_S",
    "LinkSigning",
    "SignatureVerifier",
    "SigningKey",
    "SigningPolicy",
    "Verdict",
    "load_key",
    "parse_key",
    "signing_timestamp",
]

import hashlib
import hmac
import logging
import os
import stat
import string
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ..errors import SigningKeyError

_log = logging.getLogger(__name__)

#: The signing timestamp's epoch: 2015-01-01 00:00:00 UTC, in Unix seconds.
SIGNING_EPOCH_UNIX_S = 1_420_070_400
#: A new stream may start at most this far behind our clock (10 us units: 60 s).
_NEW_STREAM_WINDOW = 60 * 100_000
_SIGNATURE_LEN = 13  # link id (1) + timestamp (6) + signature (6)
_IFLAG_SIGNED = 0x01
_HEX = frozenset(string.hexdigits)

Verdict = Literal["signed", "unsigned", "bad_signature", "replayed"]


@dataclass(frozen=True, slots=True, kw_only=True)
class SigningKey:
    """A 32-byte MAVLink 2 signing key.

    Attributes
    ----------
    secret : bytes
        The 32 key bytes (not shown by ``repr``).
    """

    secret: bytes = field(repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.secret, bytes) or len(self.secret) != 32:
            raise SigningKeyError("a signing key is exactly 32 bytes")

    @property
    def fingerprint(self) -> str:
        """8 hex characters identifying the key in logs (a hash, not the key)."""
        return hashlib.sha256(b"gcs-planner signing key id\x00" + self.secret).hexdigest()[:8]

    def __str__(self) -> str:
        return f"SigningKey({self.fingerprint})"

    __repr__ = __str__  # the fingerprint only, never the 32 bytes


def parse_key(text: str, *, source: str = "signing key") -> SigningKey:
    """A key from its 64 hexadecimal characters.

    Parameters
    ----------
    text : str
        The hex text; surrounding whitespace and ``#`` comment lines are ignored.
    source : str
        How to name the key in an error (a file name, a config key).

    Raises
    ------
    SigningKeyError
        Not exactly 64 hex characters (the message gives the count, never the text).
    """
    lines = [ln.strip() for ln in text.splitlines()]
    body = "".join(ln for ln in lines if ln and not ln.startswith("#"))
    if len(body) != 64 or not set(body) <= _HEX:
        bad = sum(1 for c in body if c not in _HEX)
        detail = f"{len(body)} characters" + (f", {bad} of them not hexadecimal" if bad else "")
        raise SigningKeyError(f"{source}: expected 64 hexadecimal characters (a 32-byte key), found {detail}")
    return SigningKey(secret=bytes.fromhex(body))


def _looks_inline(text: str) -> bool:
    """Whether text that is not a key still looks like one typed inline: long, no path separator, mostly hex."""
    return len(text) >= 32 and not any(c in text for c in "/\\.~") and sum(1 for c in text if c in _HEX) >= 0.75 * len(text)


def load_key(spec: str | os.PathLike[str]) -> SigningKey:
    """A key given inline (64 hex characters) or as the path of a file holding them.

    A file readable by other users is accepted with a warning.

    Raises
    ------
    SigningKeyError
        A missing or unreadable file, or text that is not 64 hex characters.
    """
    text = os.fspath(spec)
    stripped = text.strip()
    if len(stripped) == 64 and set(stripped) <= _HEX:
        return SigningKey(secret=bytes.fromhex(stripped))
    if len(stripped) >= 32 and set(stripped) <= _HEX:
        # looks like a mistyped inline key: do not echo it as a "file name"
        raise SigningKeyError(f"inline signing key: expected 64 hexadecimal characters, found {len(stripped)}")
    path = Path(text).expanduser()
    if _looks_inline(stripped) and not path.exists():
        # a mistyped inline key (a few wrong characters): do not echo it as a "file name" either
        bad = sum(1 for c in stripped if c not in _HEX)
        raise SigningKeyError(f"inline signing key: expected 64 hexadecimal characters, found {len(stripped)} characters, "
                              f"{bad} of them not hexadecimal (and no file of that name)")
    try:
        mode = path.stat().st_mode
        if stat.S_ISDIR(mode):
            raise SigningKeyError(f"signing key file {path}: is a directory")
        if mode & (stat.S_IRGRP | stat.S_IROTH):
            _log.warning("signing key file %s is readable by other users (chmod 600 it)", path)
        raw = path.read_text(encoding="ascii")
    except SigningKeyError:
        raise
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key file {path}: not ASCII text (expected 64 hexadecimal characters)") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot read: {exc.strerror or exc}") from None
    return parse_key(raw, source=f"signing key file {path}")


def signing_timestamp(unix_s: float) -> int:
    """A signing timestamp (10 us units since 2015-01-01 UTC) for Unix time ``unix_s``."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def _frame_fields(buf: bytes | bytearray) -> tuple[bool, int, int]:
    """(signed flag set, source system, source component) of a raw frame."""
    if len(buf) >= 10 and buf[0] == 0xFD:
        return bool(buf[2] & _IFLAG_SIGNED), buf[5], buf[6]
    if len(buf) >= 6:
        return False, buf[3], buf[4]
    return False, 0, 0


class SignatureVerifier:
    """Verifies signed frames and rejects replays (mutable: stream timestamps).

    Parameters
    ----------
    key : SigningKey
    wall_clock : callable() -> float
        Unix time in seconds (``time.time``), for the new-stream window.
    """

    def __init__(self, key: SigningKey, *, wall_clock: Callable[[], float] = time.time) -> None:
        self._key = key
        self._wall_clock = wall_clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._newest = 0

    def check_frame(self, buf: bytes | bytearray) -> Verdict:
        """The verdict on one whole raw frame."""
        flagged, sysid, compid = _frame_fields(buf)
        if not flagged:
            return "unsigned"
        if len(buf) < 12 + _SIGNATURE_LEN:
            return "bad_signature"
        expected = hashlib.sha256(self._key.secret + bytes(buf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(buf[-6:])):
            return "bad_signature"
        link_id = buf[-13]
        stamp = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if stamp <= last:
                return "replayed"
        else:
            now = max(self._newest, signing_timestamp(self._wall_clock()))
            if stamp + _NEW_STREAM_WINDOW < now:
                return "replayed"
        self._streams[stream] = stamp
        self._newest = max(self._newest, stamp)
        return "signed"

    def check(self, msg: Any) -> Verdict:
        """The verdict on a parsed pymavlink message (its raw frame)."""
        return self.check_frame(msg.get_msgbuf())


@dataclass(frozen=True, slots=True, kw_only=True)
class SigningPolicy:
    """How one link signs and screens.

    Attributes
    ----------
    key : SigningKey
    require : bool
        Drop every incoming frame that is not validly signed (the daemon with
        ``link.require_signing: true``); False passes them on, marked by
        ``msg.get_signed()`` (the SITL decides per message type).
    link_id : int
        The link id stamped on outgoing signatures (0-255).
    """

    key: SigningKey
    require: bool = True
    link_id: int = 0


def _accept_all(mav: Any, msg_id: int) -> bool:
    return True


class _Throttle:
    """Log the first few events of each kind, then every 100th."""

    def __init__(self) -> None:
        self.counts: dict[tuple[Any, ...], int] = {}

    def __call__(self, key: tuple[Any, ...]) -> int | None:
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        return n if n <= 3 or n % 100 == 0 else None


class LinkSigning:
    """Signing state of one link end (mutable): outgoing setup and incoming screening.

    Parameters
    ----------
    policy : SigningPolicy
    name : str
        The link's name for log lines.
    wall_clock : callable() -> float
        Unix time in seconds.
    verifier : SignatureVerifier, optional
        Share one verifier (its replay memory) between the links of one system,
        so a frame captured on one link cannot be replayed on another.
    """

    def __init__(
        self,
        policy: SigningPolicy,
        *,
        name: str = "link",
        wall_clock: Callable[[], float] = time.time,
        verifier: SignatureVerifier | None = None,
    ) -> None:
        self.policy = policy
        self.name = name
        self._wall_clock = wall_clock
        self.verifier = verifier if verifier is not None else SignatureVerifier(policy.key, wall_clock=wall_clock)
        self.counts: dict[Verdict, int] = {"signed": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0}
        self._throttle = _Throttle()

    def configure(self, mav: Any) -> None:
        """Make the codec ``mav`` sign what it packs.

        pymavlink checks signatures while parsing as soon as a codec has a key;
        an accept-all callback keeps it from rejecting anything, so every frame
        reaches :meth:`admit` (one codec may both send and parse).
        """
        sig = mav.signing
        sig.secret_key = self.policy.key.secret
        sig.sign_outgoing = True
        sig.link_id = self.policy.link_id & 0xFF
        sig.timestamp = max(sig.timestamp, signing_timestamp(self._wall_clock()))
        sig.allow_unsigned_callback = _accept_all

    def before_send(self, mav: Any) -> None:
        """Keep the outgoing timestamp at least the wall clock."""
        now = signing_timestamp(self._wall_clock())
        if mav.signing.timestamp < now:
            mav.signing.timestamp = now

    def admit(self, msg: Any) -> bool:
        """Screen one parsed message; False: drop it.

        Sets ``msg.get_signed()`` to whether the signature was genuine.
        """
        verdict = self.verifier.check(msg)
        self.counts[verdict] += 1
        genuine = verdict == "signed"
        msg._signed = genuine  # pymavlink's own flag, read through msg.get_signed()
        if genuine or not self.policy.require:
            return True
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        n = self._throttle((verdict, src, msg.get_type()))
        if n is not None:
            _log.warning(
                "%s: dropped %s %s from %d/%d (signing required; %d so far)",
                self.name,
                verdict.replace("_", " "),
                msg.get_type(),
                src[0],
                src[1],
                n,
            )
        return False
