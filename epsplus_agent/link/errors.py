"""What the link layer raises: one-line errors a user can act on."""
from __future__ import annotations

from epsplus_agent.errors import UserError


class LinkError(UserError):
    """The link to the vehicle cannot do what was asked (no heartbeat, no ACK, cannot open)."""


class CommandError(UserError):
    """The vehicle answered a command with something other than MAV_RESULT_ACCEPTED."""
