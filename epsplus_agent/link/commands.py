"""Commands to the vehicle: COMMAND_LONG with its ACK and retries, and the ones the agent uses.

A mixin of :class:`~epsplus_agent.link.connection.MavConnection` (it needs its ``send``,
``subscription``, ``recv_match`` and last heartbeat). A command the vehicle accepted is not yet
done: a mode change, arming and disarming are confirmed by the vehicle's next heartbeats.
"""
from __future__ import annotations

import asyncio
from typing import Callable

from epsplus_agent import clock
from epsplus_agent.link.dialect import enum_name, mavlink, message_id, mode_name, mode_number
from epsplus_agent.link.errors import CommandError, LinkError
from epsplus_agent.link.queues import next_message

FORCE_DISARM_MAGIC = 21196


class Commands:
    async def command_long(self, command: int, *params: float, timeout: float = 1.5,
                           retries: int = 5) -> int:
        """Send COMMAND_LONG until a COMMAND_ACK for it arrives; returns the MAV_RESULT."""
        padded = [float(p) for p in params] + [0.0] * (7 - len(params))
        if len(padded) != 7:
            raise ValueError("COMMAND_LONG takes at most 7 parameters")
        with self.subscription("COMMAND_ACK") as queue:
            for confirmation in range(retries + 1):
                self.send(self.mav.command_long_encode(self.target_system, self.target_component,
                                                       command, min(confirmation, 255), *padded))
                result = await self._await_ack(queue, command, timeout)
                if result is not None:
                    return result
        raise LinkError(f"no COMMAND_ACK for {enum_name('MAV_CMD', command)} from the vehicle on "
                        f"{self.spec.device} after {retries + 1} tries")

    async def _await_ack(self, queue: asyncio.Queue, command: int, timeout: float) -> int | None:
        deadline = clock.now() + timeout
        while True:
            msg = await next_message(queue, deadline)
            if msg is None:
                return None
            if msg.command != command or getattr(msg, "target_system", 0) not in (0, self.source_system):
                continue
            if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                deadline = clock.now() + timeout
                continue
            return msg.result

    async def command_checked(self, command: int, *params: float, what: str = "") -> None:
        result = await self.command_long(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            label = what or enum_name("MAV_CMD", command)
            raise CommandError(f"vehicle refused {label}: {enum_name('MAV_RESULT', result)}")

    async def set_message_interval(self, msg: str | int, hz: float) -> int:
        """Ask for a message at ``hz`` (0 or less stops it); returns the MAV_RESULT."""
        interval_us = int(1e6 / hz) if hz > 0 else -1
        return await self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id(msg), interval_us)

    async def set_mode(self, mode: str | int, *, confirm_timeout: float = 3.0) -> None:
        """Switch ArduSub mode (DO_SET_MODE, custom mode) and wait for the heartbeat to show it."""
        number = mode_number(mode)
        await self.command_checked(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   number, what=f"mode {mode_name(number)}")
        await self._confirm(lambda hb: hb.custom_mode == number, confirm_timeout,
                            f"vehicle accepted mode {mode_name(number)} but its heartbeat does not show it")

    async def arm(self, *, confirm_timeout: float = 3.0) -> None:
        await self.command_checked(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arming")
        await self._confirm(lambda hb: hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, confirm_timeout,
                            "vehicle accepted arming but its heartbeat still shows it disarmed")

    async def disarm(self, force: bool = False, *, confirm_timeout: float = 3.0) -> None:
        await self.command_checked(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                   FORCE_DISARM_MAGIC if force else 0, what="disarming")
        await self._confirm(lambda hb: not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, confirm_timeout,
                            "vehicle accepted disarming but its heartbeat still shows it armed")

    async def _confirm(self, check: Callable[[object], object], timeout: float, failure: str) -> None:
        if self.last_heartbeat is not None and check(self.last_heartbeat):
            return
        hb = await self.recv_match("HEARTBEAT", lambda m: self._is_vehicle_heartbeat(m) and check(m), timeout)
        if hb is None:
            raise LinkError(failure)
