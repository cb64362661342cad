"""The MAVLink parameter micro-service, client side, and the agent's changes to the vehicle.

The agent depends on some of the autopilot's parameters: the speeds its missions assume and the
failsafes that decide what the vehicle does if the agent dies (ArduSub's pilot-input failsafe
disarms a vehicle whose companion stops sending MANUAL_CONTROL, wherever it is: the fail-safe
tail home never flies). So it sets them itself, believes a value only when the vehicle's
PARAM_VALUE echoes it, and puts every one back when it is done. The vehicle answers PARAM_SET
with PARAM_VALUE holding what it kept; ArduPilot does not answer a name it does not know.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .. import clock
from ..errors import UserError
from ..options import PARAM_NAME
from .connection import MavConnection
from .queues import next_message

NAME = PARAM_NAME  # ArduPilot's parameter names: at most 16 characters


class ParamError(UserError):
    """The vehicle does not have, or would not take, a parameter the agent needs."""


def check_name(name: str) -> str:
    if not NAME.match(name):
        raise ParamError(f"parameter name {name!r} is not a MAVLink parameter name (A-Z, 0-9, _, up to 16)")
    return name


def same_value(a: float, b: float) -> bool:
    """Equal as the vehicle stores it: a float32 on the wire."""
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


class ParamClient:
    """PARAM_REQUEST_READ and PARAM_SET with one vehicle, each retried until PARAM_VALUE answers."""

    def __init__(self, conn: MavConnection, *, timeout: float = 1.5, retries: int = 5,
                 target_component: int = 1) -> None:
        self.conn = conn
        self.timeout = timeout
        self.retries = retries
        self.target_component = target_component

    async def get(self, name: str) -> float:
        check_name(name)
        msg = self.conn.mav.param_request_read_encode(self.conn.target_system, self.target_component,
                                                      name.encode(), -1)
        return (await self._exchange(msg, name, f"vehicle has no parameter {name} (no PARAM_VALUE for it)")).param_value

    async def set(self, name: str, value: float) -> float:
        """Set ``name``; returns what the vehicle kept (it may round or refuse: the caller compares)."""
        check_name(name)
        msg = self.conn.mav.param_set_encode(self.conn.target_system, self.target_component, name.encode(),
                                             float(value), mavlink.MAV_PARAM_TYPE_REAL32)
        return (await self._exchange(msg, name, f"vehicle did not answer setting {name} = {value:g}")).param_value

    async def _exchange(self, msg, name: str, failure: str):
        with self.conn.subscription("PARAM_VALUE") as queue:
            for _ in range(self.retries + 1):
                self.conn.send(msg)
                deadline = clock.now() + self.timeout
                while (reply := await next_message(queue, deadline)) is not None:
                    if _param_id(reply) == name:
                        return reply
        raise ParamError(failure)


def _param_id(msg) -> str:
    pid = msg.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.rstrip("\x00")


@dataclass
class ParamChanges:
    """The parameters the agent set, with what they were, so they can be put back."""

    client: ParamClient
    before: dict[str, float] = field(default_factory=dict)

    async def apply(self, name: str, value: float) -> dict:
        """Set one parameter and check the vehicle kept it; one-line ParamError if not."""
        old = await self.client.get(name)
        self.before.setdefault(name, old)
        if not same_value(old, value):
            kept = await self.client.set(name, value)
            if not same_value(kept, value):
                raise ParamError(f"vehicle refused parameter {name} = {value:g} (it kept {kept:g})")
        return {"name": name, "old": old, "new": value}

    async def restore(self) -> list[dict]:
        """Put every changed parameter back; returns what was restored."""
        done = []
        for name, old in self.before.items():
            kept = await self.client.set(name, old)
            done.append({"name": name, "value": old, "kept": same_value(kept, old)})
        self.before.clear()
        return done
