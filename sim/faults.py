"""Link and sensor faults for reliability tests, applied per link and per direction.

Times are *simulated*: latency and jitter are simulated milliseconds and outage windows are
simulated seconds since boot, so a lock-step test sees exactly the same faults every run
(the RNG is seeded). Loss, duplication and reordering act on whole MAVLink frames, after
a TCP stream has been cut into frames, so they behave alike on every transport.
"""
from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, field
from functools import cached_property


@dataclass(frozen=True)
class FaultConfig:
    loss_in: float = 0.0  # probability a frame from a client is dropped
    loss_out: float = 0.0  # probability a frame to a client is dropped
    latency_ms: float = 0.0  # one-way delay, simulated ms, both directions
    baud: float = 0.0  # serial bits per second, each way (10 bits a byte, frames back to back); 0 = no limit
    jitter_ms: float = 0.0  # uniform extra delay in [0, jitter_ms]
    duplicate: float = 0.0  # probability a frame is delivered twice
    reorder: float = 0.0  # probability a frame is held back behind the next one
    outages: tuple[tuple[float, float], ...] = ()  # (start_s, end_s): nothing gets through
    sensor_dropout: float = 0.0  # probability one range reading is missing
    range_noise_m: float = 0.0  # Gaussian sigma added to range readings that saw something
    range_spike: float = 0.0  # probability a range reading is wrong: a phantom echo or a missed obstacle
    battery_noise: float = 0.0  # Gaussian sigma, as a fraction of the true value, on V/I/%
    battery_freeze_after_s: float | None = None  # battery readings stop changing after this
    battery_freeze_for_s: float | None = None  # ... and start again this much later (None: never)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss_in", "loss_out", "duplicate", "reorder", "sensor_dropout", "range_spike"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"fault {name} must be a probability in [0, 1], got {p}")
        if self.battery_freeze_for_s is not None and not self.battery_freeze_for_s > 0:
            raise ValueError(f"fault battery_freeze_for_s must be positive, got {self.battery_freeze_for_s}")
        object.__setattr__(self, "outages", tuple(tuple(w) for w in self.outages))

    @cached_property
    def active(self) -> bool:
        """Is the link model on at all? Asked for every frame, so worked out once (frozen)."""
        return any((self.loss_in, self.loss_out, self.latency_ms, self.jitter_ms, self.baud,
                    self.duplicate, self.reorder, self.outages))

    def in_outage(self, t: float) -> bool:
        return any(start <= t < end for start, end in self.outages)

    def battery_frozen(self, t: float) -> bool:
        """Is the battery gauge stuck at simulated time ``t``?"""
        start = self.battery_freeze_after_s
        if start is None or t < start:
            return False
        return self.battery_freeze_for_s is None or t < start + self.battery_freeze_for_s


# A wake-up asked for at a frame's due time can come a rounding error early (the emulator's
# clock is an offset of the loop's): such a frame is due, not left for the next physics step.
_DUE_TOLERANCE_S = 1e-9


@dataclass
class FaultyDirection:
    """One direction of one link: decides what happens to each frame, queues delayed ones."""

    cfg: FaultConfig
    loss: float
    rng: random.Random
    _queue: list[tuple[float, int, object]] = field(default_factory=list)  # a heap: (due, n, frame)
    _held: object | None = None
    _n: int = 0
    _free_at: float = 0.0  # when the serial line has sent everything queued so far
    _unwoken: list[float] = field(default_factory=list)  # due times of frames queued since wake_times()

    def admit(self, frame: object, now: float) -> list:
        """Frames (bytes out, decoded messages in) to deliver now; delayed ones come from :meth:`due`."""
        cfg = self.cfg
        if cfg.in_outage(now) or (self.loss and self.rng.random() < self.loss):
            return []
        frames = [frame, frame] if cfg.duplicate and self.rng.random() < cfg.duplicate else [frame]
        if cfg.reorder:
            frames = self._reorder(frames)
        if not (cfg.latency_ms or cfg.jitter_ms or cfg.baud):
            return frames
        for f in frames:
            sent = now
            if cfg.baud:  # on the wire after everything before it: 10 bits a byte (start, 8 data, stop)
                sent = self._free_at = max(now, self._free_at) + 10.0 * _size(f) / cfg.baud
            delay = (cfg.latency_ms + self.rng.uniform(0.0, cfg.jitter_ms)) / 1000.0
            self._n += 1
            heapq.heappush(self._queue, (sent + delay, self._n, f))
            self._unwoken.append(sent + delay)
        return []

    def wake_times(self) -> list[float]:
        """When the frames queued since the last call are due: each needs its own wake-up.

        One wake-up for the earliest frame only left a frame queued behind others (a mission
        request behind a burst of telemetry on a 115,200 baud line) waiting for the next physics
        step: 50 ms, one item in five of every upload.
        """
        times, self._unwoken = sorted(set(self._unwoken)), []
        return times

    def _reorder(self, frames: list) -> list:
        out: list = []
        for f in frames:
            if self._held is None and self.rng.random() < self.cfg.reorder:
                self._held = f
                continue
            out.append(f)
            if self._held is not None:
                out.append(self._held)
                self._held = None
        return out

    def due(self, now: float) -> list:
        """Delayed frames whose time has come, in delivery-time order (then in admission order:
        ``n`` is unique, so a frame itself is never compared). The queue is a heap because this
        is asked at every physics step and by every frame's timer, and mostly nothing is due."""
        queue, now = self._queue, now + _DUE_TOLERANCE_S
        ready = []
        while queue and queue[0][0] <= now:
            ready.append(heapq.heappop(queue)[2])
        return ready


def _size(frame: object) -> int:
    """Bytes of a frame: raw bytes (outbound) or a decoded message (inbound)."""
    return len(frame) if isinstance(frame, (bytes, bytearray)) else len(frame.get_msgbuf())


def link_faults(cfg: FaultConfig, link_index: int) -> tuple[FaultyDirection, FaultyDirection]:
    """(inbound, outbound) fault stages for one link, seeded from the config seed and link."""
    base = cfg.seed * 1000 + link_index * 2
    return (FaultyDirection(cfg, cfg.loss_in, random.Random(base)),
            FaultyDirection(cfg, cfg.loss_out, random.Random(base + 1)))
