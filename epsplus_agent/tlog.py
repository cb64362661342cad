"""Telemetry logs in pymavlink's ``.tlog`` format: an 8-byte big-endian microsecond timestamp
followed by the raw MAVLink frame, for every frame in and out.

Why this format: ``mavlogdump.py``, MAVExplorer, Mission Planner and QGroundControl all read it,
so a run can be inspected with the usual tools. The file is opened in append mode and flushed at
least twice a second, so a crash of the agent loses well under a second, and a file cut anywhere
still reads back up to the cut.
"""

from __future__ import annotations

import os
import struct
import time

from .clock import wall as wall_clock
from pathlib import Path
from typing import Callable, Iterator

from epsplus_agent.errors import UserError

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends timestamped frames; ``clock`` returns seconds (wall time by default, or sim time)."""

    def __init__(self, path: str | os.PathLike, *, clock: Callable[[], float] = wall_clock,
                 flush_interval: float = 0.5, append: bool = True):
        self.path = Path(path)
        try:
            self._file = open(self.path, "ab" if append else "wb", buffering=1 << 16)
        except OSError as exc:
            raise UserError(f"cannot write tlog {self.path}: {exc.strerror}") from None
        self._clock = clock
        self._flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self.frames = 0

    def write(self, frame: bytes, timestamp: float | None = None) -> None:
        """Log one raw MAVLink frame. Low two bits of the stamp are the link number (0), as MAVProxy."""
        if self._file.closed:
            return
        stamp = int((self._clock() if timestamp is None else timestamp) * 1e6) & ~3
        self._file.write(_STAMP.pack(stamp) + frame)
        self.frames += 1
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Flush if the flush interval has passed (a crash then loses at most that much)."""
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_tlog(path: str | os.PathLike, types: set[str] | None = None) -> Iterator[tuple[float, object]]:
    """Yield (timestamp seconds, message) from a tlog, stopping quietly at a truncated end."""
    from epsplus_agent.link.dialect import mavutil  # sets up the MAVLink 2 dialect

    if not Path(path).is_file():
        raise UserError(f"tlog {path} does not exist")
    log = mavutil.mavlogfile(os.fspath(path), robust_parsing=True)
    try:
        while True:
            msg = log.recv_msg()
            if msg is None:
                return
            mtype = msg.get_type()
            if mtype == "BAD_DATA" or (types is not None and mtype not in types):
                continue
            yield msg._timestamp, msg
    finally:
        log.close()
