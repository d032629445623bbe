"""Telemetry logs (``.tlog``) as MAVProxy and Mission Planner write and replay them.

Each record is an 8-byte big-endian count of microseconds since the Unix epoch
followed by one raw MAVLink frame, in both directions.  pymavlink's
``mavutil.mavlink_connection("x.tlog")`` reads them back.
"""

from __future__ import annotations

__all__ = ["TlogWriter"]

import struct
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from ..errors import LinkError
from .link import MavMessage


class TlogWriter:
    """Append MAVLink frames to a ``.tlog`` file.

    Parameters
    ----------
    path : str or Path
    wallclock : callable returning seconds since the Unix epoch
        ``time.time`` at the edge; a fake in tests.
    """

    def __init__(self, path: str | Path, wallclock: Callable[[], float]) -> None:
        try:
            self._f: BinaryIO = open(path, "ab")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LinkError(f"--tlog {path}: cannot write: {exc.strerror or exc}") from exc
        self._wallclock = wallclock
        self.frames = 0

    def write(self, msg: MavMessage) -> None:
        """Record one message (sent or received) that has been packed."""
        buf = msg.get_msgbuf()
        if not buf:
            return
        self._f.write(struct.pack(">Q", int(self._wallclock() * 1e6)) + bytes(buf))
        self.frames += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()
