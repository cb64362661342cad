"""The agent's MAVLink layer: one asyncio connection to the vehicle and the mission micro-service."""

from epsplus_agent.link.connection import (
    CommandError,
    LinkError,
    LinkStats,
    MavConnection,
    SigningTimestampStore,
    load_signing_key,
    mavlink,
    mode_number,
    parse_connection_string,
)
from epsplus_agent.link.mission_protocol import (
    MissionClient,
    MissionError,
    MissionItem,
    MissionTiming,
    mission_difference,
)

__all__ = [
    "CommandError", "LinkError", "LinkStats", "MavConnection", "SigningTimestampStore", "load_signing_key",
    "mavlink", "mode_number", "parse_connection_string", "MissionClient", "MissionError", "MissionItem",
    "MissionTiming", "mission_difference",
]
