"""The record of the missions this ground station uploaded, kept across restarts.

A daemon that finds an aircraft already flying a mission must tell its own
mission (adopt it: nothing to upload) from an operator's (replace it with the
plan, or with ``daemon.take_over: false`` leave the aircraft alone).  It
cannot tell by the mission's shape: an operator's takeoff and loiter looks
like ours.  So every mission the daemon uploads is written down, item by item
exactly as uploaded, in a small JSON file (``daemon.mission_record``; by
default ``$XDG_STATE_HOME/gcs-planner/missions.json``, that is
``~/.local/state/gcs-planner/missions.json``), and a mission found on an
aircraft is the daemon's when it matches what the record holds for that
aircraft's system id, item by item, on what survives the autopilot's round
trip (:func:`~gcs_planner.mavlink.mission_protocol.same_mission`: ArduPlane's
frames 3/0 for 6/5 and its home item 0, centimetre altitudes, float32
parameters).

Per aircraft the record keeps the last verified upload and, while a later one
is in progress or after it failed, that one too (an aircraft may hold either:
ArduPilot's uploads are not atomic).  Every write re-reads the file and
replaces only the entries of the aircraft written, through a temporary file
renamed over the old one (atomic: a crash of the process leaves the old
record or the new one, never half of either; the file is not fsynced, which
cost the daemon's single loop 6 ms a write, so a power cut just after an
upload may lose that upload's entry: the aircraft's mission is then taken for
the operator's and replaced by the plan, the safe side), so two ground stations on one computer flying
different aircraft keep each other's entries.  A file that cannot be read
(not JSON, not a record, a bad entry) gives one WARNING naming it and the
record starts empty; one that cannot be written gives one WARNING per
distinct error and the daemon goes on with the record in memory.

The format (version 1)::

    {"format": "gcs-planner mission record", "version": 1,
     "aircraft": {"1": [{"state": "verified", "uploaded_utc": "2026-03-21T10:00:00Z",
                         "flavour": "ardupilot", "items": [{"seq": 0, "frame": 0, ...}, ...]}]}}
"""

from __future__ import annotations

__all__ = ["MissionRecord", "RecordedMission", "default_record_path"]

import contextlib
import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

from ..mavlink.mission_protocol import MissionItemLike, same_mission
from ..model import MissionItem

_log = logging.getLogger("gcs_planner.app.daemon")

FORMAT = "gcs-planner mission record"
VERSION = 1
_ITEM_FIELDS = tuple(f.name for f in fields(MissionItem))
_INT_FIELDS = frozenset({"seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"})

State = Literal["sent", "verified"]


def default_record_path(environ: Mapping[str, str] | None = None) -> Path:
    """``$XDG_STATE_HOME/gcs-planner/missions.json`` (``~/.local/state/...`` when unset or relative)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_STATE_HOME", "")
    root = Path(base) if base and Path(base).is_absolute() else Path.home() / ".local" / "state"
    return root / "gcs-planner" / "missions.json"


@dataclass(frozen=True, slots=True, kw_only=True)
class RecordedMission:
    """One mission as this ground station uploaded it to one aircraft.

    Attributes
    ----------
    state : "sent" or "verified"
        ``sent``: the upload started (it may have failed or been cut);
        ``verified``: it completed (and was verified when verification is on).
    uploaded_utc : str
        When the upload started, ISO 8601 UTC.
    flavour : str
        ``ardupilot`` or ``px4``, as the aircraft reported itself.
    items : tuple of MissionItem
        Exactly as uploaded.
    """

    state: State
    uploaded_utc: str
    flavour: str
    items: tuple[MissionItem, ...]


class MissionRecord:
    """What this ground station uploaded to each aircraft (mutable; module docstring).

    Parameters
    ----------
    path : Path or None
        The JSON file; None keeps the record in memory only (this run's
        uploads: everything found at start counts as not ours).
    wallclock : callable returning seconds since the epoch
        Stamps the entries (``time.time``).
    """

    def __init__(self, path: Path | None, *, wallclock: Callable[[], float] = time.time) -> None:
        self.path = path
        self._wallclock = wallclock
        self._write_error: str | None = None
        self._deferred: set[int] | None = None  # inside batch(): the sysids to write at its end
        self.aircraft: dict[int, list[RecordedMission]] = self._read(warn=True) if path is not None else {}

    # ------------------------------------------------------------------ queries

    def missions(self, sysid: int) -> list[RecordedMission]:
        """The missions recorded for ``sysid``, the latest last."""
        return list(self.aircraft.get(sysid, ()))

    def match(self, sysid: int, downloaded: Sequence[MissionItemLike], *, skip_home: bool) -> RecordedMission | None:
        """The recorded mission of ``sysid`` that ``downloaded`` is (the latest first), or None."""
        for m in reversed(self.aircraft.get(sysid, ())):
            if same_mission(m.items, downloaded, skip_home=skip_home):
                return m
        return None

    # ------------------------------------------------------------------ updates

    def sent(self, sysid: int, items: Sequence[MissionItem], *, flavour: str) -> None:
        """An upload to ``sysid`` starts: kept beside the last verified mission (and written)."""
        entry = RecordedMission(state="sent", uploaded_utc=self._stamp(), flavour=flavour, items=tuple(items))
        verified = [m for m in self.aircraft.get(sysid, ()) if m.state == "verified"][-1:]
        self.aircraft[sysid] = [*verified, entry]
        self._write(sysid)

    def verified(self, sysid: int, items: Sequence[MissionItem], *, flavour: str) -> None:
        """The upload of ``items`` to ``sysid`` completed: now the only mission kept for it (and written)."""
        items = tuple(items)
        stamp = next((m.uploaded_utc for m in self.aircraft.get(sysid, ()) if m.items == items), None) or self._stamp()
        self.aircraft[sysid] = [RecordedMission(state="verified", uploaded_utc=stamp, flavour=flavour, items=items)]
        self._write(sysid)

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Updates inside are written once, at the end (a plan's ten uploads: one write, not ten)."""
        if self._deferred is not None:  # nested: the outer one writes
            yield
            return
        self._deferred = set()
        try:
            yield
        finally:
            touched, self._deferred = self._deferred, None
            if touched:
                self._write(*sorted(touched))

    # ------------------------------------------------------------------ file

    def _stamp(self) -> str:
        return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self._wallclock()))

    def _read(self, *, warn: bool) -> dict[int, list[RecordedMission]]:
        assert self.path is not None
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return {}
        except (OSError, UnicodeDecodeError) as exc:
            problem = f"cannot be read ({exc})"
        else:
            try:
                return _decode(json.loads(text))
            except json.JSONDecodeError as exc:
                problem = f"is not JSON ({exc})"
            except (TypeError, ValueError, KeyError) as exc:
                problem = f"is not a mission record: {exc}"
        if warn:
            _log.warning("mission record %s %s: starting with an empty record (missions found on aircraft count as not "
                         "uploaded by this ground station); the file is rewritten at the next upload", self.path, problem,
                         extra={"fields": {"event": "mission_record_unreadable", "path": str(self.path), "problem": problem}})
        return {}

    def _write(self, *sysids: int) -> None:
        """Merge these aircraft's entries into the file as it is now, atomically (inside :meth:`batch`: at its end)."""
        if self.path is None:
            return
        if self._deferred is not None:
            self._deferred.update(sysids)
            return
        merged = self._read(warn=False)
        for sysid in sysids:
            merged[sysid] = self.aircraft.get(sysid, [])
        text = json.dumps(_encode(merged)) + "\n"  # no indent: the C encoder, about 10 times faster
        tmp: str | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)  # no fsync: it stalled the daemon's loop 6 ms a write; the rename is atomic
            os.replace(tmp, self.path)
            tmp = None
        except OSError as exc:
            problem = f"{type(exc).__name__}: {exc.strerror or exc}"
            if problem != self._write_error:
                _log.warning("mission record %s cannot be written (%s): a restarted ground station will not recognise "
                             "the missions uploaded now as its own", self.path, problem,
                             extra={"fields": {"event": "mission_record_unwritable", "path": str(self.path), "problem": problem}})
            self._write_error = problem
            return
        finally:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
        if self._write_error is not None:
            _log.info("mission record %s written again", self.path)
            self._write_error = None


def _encode(aircraft: Mapping[int, Sequence[RecordedMission]]) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "version": VERSION,
        "aircraft": {
            str(sysid): [
                {"state": m.state, "uploaded_utc": m.uploaded_utc, "flavour": m.flavour,
                 "items": [{k: getattr(it, k) for k in _ITEM_FIELDS} for it in m.items]}
                for m in missions
            ]
            for sysid, missions in sorted(aircraft.items())
        },
    }


def _decode(doc: Any) -> dict[int, list[RecordedMission]]:
    """The record in ``doc``; raises ValueError (or TypeError, KeyError) naming the first problem."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f'no "format": "{FORMAT}"')
    if doc.get("version") != VERSION:
        raise ValueError(f"version {doc.get('version')!r}, this ground station reads version {VERSION}")
    aircraft = doc.get("aircraft")
    if not isinstance(aircraft, dict):
        raise ValueError('"aircraft" is not a mapping')
    out: dict[int, list[RecordedMission]] = {}
    for key, missions in aircraft.items():
        if not (key.isdigit() and 1 <= int(key) <= 255):
            raise ValueError(f"aircraft {key!r}: not a system id (1-255)")
        if not isinstance(missions, list):
            raise ValueError(f"aircraft {key}: not a list of missions")
        out[int(key)] = [_mission(m, f"aircraft {key} mission {i}") for i, m in enumerate(missions)]
    return out


def _mission(m: Any, where: str) -> RecordedMission:
    if not isinstance(m, dict):
        raise ValueError(f"{where}: not a mapping")
    state, stamp, flavour, items = m.get("state"), m.get("uploaded_utc"), m.get("flavour"), m.get("items")
    if state not in ("sent", "verified") or not isinstance(stamp, str) or not isinstance(flavour, str) or not isinstance(items, list):
        raise ValueError(f"{where}: needs state (sent or verified), uploaded_utc, flavour and items")
    return RecordedMission(state=state, uploaded_utc=stamp, flavour=flavour,
                           items=tuple(_item(it, f"{where} item {j}") for j, it in enumerate(items)))


def _item(it: Any, where: str) -> MissionItem:
    if not isinstance(it, dict) or set(it) != set(_ITEM_FIELDS):
        raise ValueError(f"{where}: needs exactly the fields {', '.join(_ITEM_FIELDS)}")
    values: dict[str, Any] = {}
    for k in _ITEM_FIELDS:
        v = it[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"{where}: {k} is not a number")
        if k in _INT_FIELDS:
            if not (isinstance(v, int) and abs(v) < 2**31):
                raise ValueError(f"{where}: {k} is not a 32-bit integer")
        elif not math.isfinite(v) and not math.isnan(v):
            raise ValueError(f"{where}: {k} is infinite")
        values[k] = int(v) if k in _INT_FIELDS else float(v)
    return MissionItem(**values)
