"""What happens to each frame heard: logged, then dropped for a named reason or delivered.

Every frame goes to the tlog as it came (a bad one is counted, not logged); a frame from another
system, of an unknown message id, or with fields no autopilot would send (:mod:`validate`) is
dropped under its reason in :class:`~stats.LinkStats`; the vehicle's own HEARTBEAT is remembered
(mode, armed, the link's liveness); the rest goes to the subscribers. A mixin of
:class:`~connection.MavConnection`, which owns the state it reads.
"""

from __future__ import annotations

import logging

from epsplus_agent import clock
from epsplus_agent.link.dialect import mavlink

_log = logging.getLogger(__name__)


class Inbound:
    """Frame filter and delivery (uses the connection's ``stats``, ``tlog``, ``validators``,
    ``target_system``/``target_component`` and its subscribers)."""

    def _bad_frame(self) -> None:
        self.stats.bad_frames += 1
        self.stats.drop("bad frame")

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        stats = self.stats
        if mtype == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")).lower():
                stats.signature_rejected += 1
                stats.drop("bad signature")
            else:
                self._bad_frame()
                stats.bad_bytes += len(getattr(msg, "data", b""))
            return
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        if mtype.startswith("UNKNOWN_"):
            stats.unknown_messages += 1
            stats.drop("unknown message id")
            return
        if msg.get_srcSystem() != self.target_system:
            stats.dropped_foreign += 1
            stats.drop("foreign system")
            return
        reason = self._invalid_reason(msg)
        if reason:
            stats.invalid_fields += 1
            stats.drop(str(reason))
            _log.debug("dropped %s from %d/%d: %s", mtype, msg.get_srcSystem(), msg.get_srcComponent(), reason)
            return
        stats.received += 1
        if mtype == "HEARTBEAT" and self._is_vehicle_heartbeat(msg):
            self.last_heartbeat = msg
            self._last_heartbeat_at = clock.now()
            stats.vehicle_heartbeats += 1
        self._deliver(mtype, msg)

    def _invalid_reason(self, msg) -> str | None:
        """The first validator's reason to drop ``msg``; a validator that fails refuses it too."""
        for validate in self.validators:
            try:
                reason = validate(msg)
            except Exception:  # a message so odd that a check cannot read it is not trusted
                return f"{msg.get_type()}: unreadable fields"
            if reason:
                return reason
        return None

    def _is_vehicle_heartbeat(self, msg) -> bool:
        return (msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component
                and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID)
