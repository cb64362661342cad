"""pymavlink's telemetry-log format: each frame prefixed by an 8-byte big-endian timestamp (µs).

Timestamps are the wall-clock time the emulator started plus the *simulated* time the frame
was sent, so a sped-up or lock-step run replays (mavlogdump, MAVExplorer) on its own clock.
"""
from __future__ import annotations

import struct
import time
from pathlib import Path

from epsplus_agent.errors import UserError


class TlogWriter:
    def __init__(self, path: str | Path, epoch0: float) -> None:
        try:
            self._f = open(path, "wb")
        except OSError as exc:
            raise UserError(f"cannot write tlog {path}: {exc.strerror or exc}") from None
        self.epoch0 = epoch0
        self._last_flush = time.monotonic()

    def write(self, sim_time: float, frame: bytes) -> None:
        self._f.write(struct.pack(">Q", int((self.epoch0 + sim_time) * 1e6)) + frame)
        self.maybe_flush()

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= 0.5:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
