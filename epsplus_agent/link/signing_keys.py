"""MAVLink 2 signing: the key, and an outgoing timestamp that never goes backwards."""
from __future__ import annotations

import contextlib
import hashlib
import os
import time
from pathlib import Path

from epsplus_agent.errors import UserError

SIGNING_EPOCH = 1420070400  # 2015-01-01, the MAVLink signing epoch
SIGNING_TICKS_PER_S = 100_000  # signing timestamps count 10 us ticks


def load_signing_key(spec: str | os.PathLike | bytes) -> bytes:
    """A 32-byte signing key from raw bytes, a key file, 64 hex digits, or a passphrase.

    A key file holds 32 raw bytes or 64 hex digits. Any other text is a passphrase, hashed with
    SHA-256 exactly as MAVProxy's ``signing setup`` does, so both ends can share one phrase.
    """
    if isinstance(spec, bytes):
        if len(spec) != 32:
            raise UserError(f"signing key must be 32 bytes, got {len(spec)}")
        return spec
    text = os.fspath(spec)
    path = Path(text)
    if path.is_file():
        data = path.read_bytes()
        if len(data) == 32:
            return data
        stripped = data.strip()
        if len(stripped) == 64 and _is_hex(stripped):
            return bytes.fromhex(stripped.decode())
        raise UserError(f"signing key file {text}: needs 32 raw bytes or 64 hex digits, found {len(data)} bytes")
    if len(text) == 64 and _is_hex(text.encode()):
        return bytes.fromhex(text)
    if not text:
        raise UserError("signing key: empty passphrase")
    return hashlib.sha256(text.encode("utf-8")).digest()


def _is_hex(data: bytes) -> bool:
    return all(c in b"0123456789abcdefABCDEF" for c in data)


def signing_now() -> int:
    """The wall clock as a signing timestamp (10 us ticks since 2015-01-01)."""
    return int(max(time.time() - SIGNING_EPOCH, 0) * SIGNING_TICKS_PER_S)


class SigningTimestampStore:
    """Keeps the outgoing signing timestamp in a file so it never goes backwards across restarts.

    Companion computers often have no RTC and can boot with a clock in the past; a receiver that
    saw our newer timestamps would then reject every frame. On start we take the later of the clock
    and the stored value plus a margin that covers what was sent after the last save.
    """

    MARGIN = 60 * SIGNING_TICKS_PER_S

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def initial(self) -> int:
        stored = self.load()
        return signing_now() if stored is None else max(signing_now(), stored + self.MARGIN)

    def load(self) -> int | None:
        try:
            text = self.path.read_text().strip()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise UserError(f"signing timestamp file {self.path}: {exc.strerror}") from None
        if not text.isdigit():
            raise UserError(f"signing timestamp file {self.path}: expected a number, found {text[:40]!r}")
        return int(text)

    def save(self, timestamp: int) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w") as f:
            f.write(f"{timestamp}\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)


class SignedLink:
    """Signing on a connection (a mixin of MavConnection): the key set up with a timestamp that
    never goes backwards, and unsigned frames let in only when signing is not required."""

    def _setup_signing(self, key: bytes) -> None:
        initial = self._signing_store.initial() if self._signing_store else None
        self._master.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned,
                                   initial_timestamp=initial)
        self._save_signing_timestamp()

    def _allow_unsigned(self, mav, msg_id: int) -> bool:
        """pymavlink asks this for unsigned and for wrongly signed frames; take only the former."""
        wrongly_signed = mav.signing.badsig_count > self._badsig_seen
        self._badsig_seen = mav.signing.badsig_count
        return not wrongly_signed and not self.require_signing

    def _save_signing_timestamp(self) -> None:
        if self._signing_store is not None and self._master.mav.signing.secret_key is not None:
            with contextlib.suppress(OSError):
                self._signing_store.save(self._master.mav.signing.timestamp)
