"""MAVLink 2 message signing for the emulated vehicle: sign what it sends, check what it hears.

Like ArduPilot: once a key is set every outgoing frame is signed; a wrongly signed frame (bad
signature, or a replayed / out-of-date timestamp) is always refused; with ``require_signing`` an
unsigned frame is refused too — all but RADIO_STATUS, as ArduPilot does — so an unsigned or
foreign-keyed ground station can neither command the vehicle, change its mode nor touch its
mission. Refusals are counted per message type in :class:`SigningStats` (``emu.signing_stats``).
Timestamps are wall-clock (10 us ticks since 2015-01-01) even in lock-step: replay protection
is about real time.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

from .mavlink import message_name

SIGNING_EPOCH = 1420070400  # 2015-01-01
ALWAYS_UNSIGNED = frozenset({"RADIO_STATUS"})  # a radio modem cannot sign


@dataclass
class SigningStats:
    rejected_unsigned: Counter = field(default_factory=Counter)  # message type -> frames
    rejected_bad_signature: Counter = field(default_factory=Counter)
    accepted_unsigned: int = 0  # only without require_signing

    @property
    def rejected(self) -> int:
        return sum(self.rejected_unsigned.values()) + sum(self.rejected_bad_signature.values())


def signing_timestamp() -> int:
    return int(max(time.time() - SIGNING_EPOCH, 0) * 100_000)


def sign_link(enc, dec, key: bytes, require: bool, stats: SigningStats, link_id: int) -> None:
    """Make one link's encoder sign and its decoder verify (and count what it refuses)."""
    # One signing state for both directions, as ArduPilot keeps it: a newer timestamp heard from
    # the peer moves our clock forward, so what we send next is never behind what it has seen.
    dec.signing = enc.signing
    enc.signing.secret_key = key
    enc.signing.sign_outgoing = True
    enc.signing.link_id = link_id % 256
    enc.signing.timestamp = signing_timestamp()
    seen_bad = [0]

    def allow_unsigned(mav, msg_id: int) -> bool:
        # pymavlink asks this both for unsigned frames and for frames whose signature failed.
        name = message_name(msg_id) or f"UNKNOWN_{msg_id}"
        if mav.signing.badsig_count > seen_bad[0]:
            seen_bad[0] = mav.signing.badsig_count
            stats.rejected_bad_signature[name] += 1
            return False
        if require and name not in ALWAYS_UNSIGNED:
            stats.rejected_unsigned[name] += 1
            return False
        stats.accepted_unsigned += 1
        return True

    dec.signing.allow_unsigned_callback = allow_unsigned
