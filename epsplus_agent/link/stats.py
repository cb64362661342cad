"""What a link did and what it refused, counted (one :class:`LinkStats` per connection)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass
class LinkStats:
    """Counters a test or an operator reads to see what the link did and what it refused."""

    received: int = 0  # delivered to subscribers
    sent: int = 0
    dropped_foreign: int = 0  # from a system id other than the vehicle's
    bad_frames: int = 0  # bad CRC, bad length, garbage between frames
    bad_bytes: int = 0  # bytes those bad frames held (unlike their count, independent of read sizes)
    unknown_messages: int = 0  # well-formed frames with an id this dialect lacks
    signature_rejected: int = 0  # unsigned (when required) or wrongly signed
    invalid_fields: int = 0  # refused by a validator (NaN, out of range, ...)
    queue_overflows: int = 0  # a slow subscriber lost its oldest message
    vehicle_heartbeats: int = 0
    # every drop above, by reason: "bad frame", "bad signature", "unknown message id",
    # "foreign system", and each validator's reason (e.g. "LOCAL_POSITION_NED: non-finite x")
    dropped_reasons: Counter = field(default_factory=Counter)

    def drop(self, reason: str) -> None:
        self.dropped_reasons[reason] += 1
