"""The vehicle's links: framing, signing, faults and the tlog on the way out; parsing on the way in.

One :class:`LinkState` per connected client (TCP connection, UDP peer, in-process pair), each with
its own encoder (own sequence numbers, as ArduPilot keeps per channel), decoder, telemetry
schedule and fault model.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from epsplus_agent.tlog import TlogWriter

from .faults import FaultConfig, FaultyDirection, link_faults
from .mavlink import COMPID, SYSID, decoder, encoder, mav, pack
from .routing import Router
from .signing import SigningStats, sign_link
from .streams import Streams
from .transport import Link


@dataclass
class LinkState:
    link: Link
    index: int
    dec: object
    enc: object
    streams: Streams
    fin: FaultyDirection
    fout: FaultyDirection


class LinkHub:
    """Every link the vehicle has; ``on_message(ls, msg)`` gets each frame that survives the faults.

    It routes as ArduPilot does (:mod:`sim.routing`): a frame that arrives on one link for another
    system or for everyone is first sent on, unchanged, to the other links that have been heard from.
    """

    def __init__(self, faults: FaultConfig, signing_key: bytes | None, require_signing: bool,
                 on_message: Callable[[LinkState, object], None], on_close: Callable[[Link], None]) -> None:
        self.faults = faults
        self.signing_key = signing_key
        self.require_signing = require_signing
        self.signing_stats = SigningStats()
        self.tlog: TlogWriter | None = None
        self.epoch0 = 0.0
        self._on_message = on_message
        self._on_close = on_close
        self.links: dict[Link, LinkState] = {}
        self.router = Router((SYSID, COMPID))
        self.forwarded = 0  # frames sent on to another link
        self._texts: list[tuple[Link | None, object]] = []
        self._count = 0
        self.now = 0.0  # simulated time, for fault windows and the tlog
        # simulated time between physics steps, and a way to be called back after simulated
        # seconds (set by a running emulator): delayed frames arrive when they are due, not at the
        # next step, so a 115,200 baud link is 115,200 baud and not 20 frames a second
        self.clock: Callable[[], float] = lambda: self.now
        self.later: Callable[[float, Callable[[], None]], None] | None = None

    def attach(self, link: Link) -> None:
        fin, fout = link_faults(self.faults, self._count)
        ls = LinkState(link, self._count, decoder(), encoder(), Streams.defaults(self.now), fin, fout)
        if self.signing_key is not None:
            sign_link(ls.enc, ls.dec, self.signing_key, self.require_signing, self.signing_stats, self._count)
        self._count += 1
        self.links[link] = ls
        link.on_data = self._on_bytes
        link.on_close = self._detach

    def _detach(self, link: Link) -> None:
        self.links.pop(link, None)
        self.router.forget(link)
        self._on_close(link)

    def _on_bytes(self, link: Link, data: bytes) -> None:
        ls = self.links.get(link)
        if ls is None:
            return
        try:
            msgs = ls.dec.parse_buffer(data) or []
        except Exception:  # a corrupt frame: robust parsing skips it next time
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if self.faults.active:
                for m in ls.fin.admit(msg, self.clock()):
                    self._arrived(ls, m)
                self._wake_for(ls.fin)
            else:
                self._arrived(ls, msg)

    def _arrived(self, ls: LinkState, msg) -> None:
        """Route first, then handle, as ArduPilot's ``packetReceived`` does."""
        for link in self.router.heard(ls.link, msg):
            other = self.links.get(link)
            if other is not None:
                self.forwarded += 1
                self._out(other, bytes(msg.get_msgbuf()))
        self._on_message(ls, msg)

    def deliver_delayed(self) -> None:
        now = self.clock()
        for ls in list(self.links.values()):
            for msg in ls.fin.due(now):
                self._arrived(ls, msg)
            for frame in ls.fout.due(now):
                ls.link.write(frame)

    def _wake_for(self, direction: FaultyDirection) -> None:
        if self.later is None:
            return
        for due in direction.wake_times():
            self.later(max(due - self.clock(), 0.0), self.deliver_delayed)

    def send(self, link: Link, msg) -> None:
        ls = self.links.get(link)
        if ls is not None:
            self.write(ls, msg)

    def write(self, ls: LinkState, msg) -> None:
        self._out(ls, pack(ls.enc, msg))

    def _out(self, ls: LinkState, frame: bytes) -> None:
        """One frame onto one link: into the tlog, then through that link's outbound faults."""
        if self.tlog is not None:
            self.tlog.write(frame, self.epoch0 + self.now)
        if not self.faults.active:
            ls.link.write(frame)
            return
        for f in ls.fout.admit(frame, self.clock()):
            ls.link.write(f)
        self._wake_for(ls.fout)

    def broadcast(self, msg) -> None:
        for ls in list(self.links.values()):
            self.write(ls, msg)

    def text(self, link: Link | None, severity: int, text: str) -> None:
        """STATUSTEXT to one link (``link.send_text``) or to all (``GCS_SEND_TEXT``).

        Queued, as ArduPilot queues them: they go out after the reply to the message that caused
        them (a refused mode change: COMMAND_ACK first, then "Mode change failed ...").
        """
        self._texts.append((link, mav.MAVLink_statustext_message(severity, text.encode()[:50])))

    def flush_texts(self) -> None:
        texts, self._texts = self._texts, []
        for link, msg in texts:
            if link is None:
                self.broadcast(msg)
            else:
                self.send(link, msg)

    def close(self) -> None:
        for ls in list(self.links.values()):
            ls.link.close()
        if self.tlog is not None:
            self.tlog.close()
