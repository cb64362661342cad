"""The agent's MAVLink layer: one asyncio connection to the vehicle and the mission micro-service."""

from epsplus_agent.link.connection import MavConnection
from epsplus_agent.link.stats import LinkStats
from epsplus_agent.link.dialect import mavlink, mode_number
from epsplus_agent.link.endpoints import parse_connection_string
from epsplus_agent.link.errors import CommandError, LinkError
from epsplus_agent.link.signing_keys import SigningTimestampStore, load_signing_key
from epsplus_agent.link.mission_items import MissionItem, mission_difference
from epsplus_agent.link.mission_protocol import MissionClient, MissionError, MissionTiming

__all__ = [
    "CommandError", "LinkError", "LinkStats", "MavConnection", "SigningTimestampStore", "load_signing_key",
    "mavlink", "mode_number", "parse_connection_string", "MissionClient", "MissionError", "MissionItem",
    "MissionTiming", "mission_difference",
]
