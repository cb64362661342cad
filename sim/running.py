"""Running an emulator: endpoints, real time (paced by a speed-up) or lock-step (driven by a test).

A mixin of :class:`~sim.emulator.Emulator`; everything here is about time and sockets, nothing
about the vehicle.
"""
from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING

from epsplus_agent.errors import UserError
from epsplus_agent.tlog import TlogWriter

from .transport import InProcessPeer, make_endpoint

if TYPE_CHECKING:
    from .emulator import Emulator


class Running:
    async def start(self, connections: list[str] | None = None) -> list[str]:
        """Open the endpoints (default ``tcp:127.0.0.1:5760``) and, unless lock-step, start running."""
        if self.cfg.tlog:
            self.hub.tlog = TlogWriter(self.cfg.tlog, append=False)
        try:
            for conn in connections if connections is not None else ["tcp:127.0.0.1:5760"]:
                ep = make_endpoint(conn, self.hub.attach)
                self.endpoints.append(await ep.open())
                self._endpoints.append(ep)
        except UserError:
            await self.stop()
            raise
        if not self.cfg.lockstep:
            self._task = asyncio.create_task(self._run())
        return list(self.endpoints)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for ep in self._endpoints:
            await ep.close()
        self._endpoints.clear()
        self.hub.close()

    async def __aenter__(self) -> "Emulator":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def open_inprocess(self, name: str = "inprocess") -> InProcessPeer:
        """A client connected without sockets (frames are still real MAVLink bytes)."""
        peer = InProcessPeer(name)
        self.hub.attach(peer.link)
        return peer

    async def advance(self, seconds: float) -> None:
        """Lock-step: run ``seconds`` of simulated time, yielding to I/O between steps."""
        for _ in range(self._steps_for(seconds)):
            self._step()
            await asyncio.sleep(0)

    def step(self, seconds: float | None = None) -> None:
        """Lock-step, synchronous: run ``seconds`` (default one physics step) without yielding."""
        for _ in range(self._steps_for(seconds if seconds is not None else self.dt)):
            self._step()

    def _steps_for(self, seconds: float) -> int:
        return max(int(round(seconds / self.dt)), 0)

    async def _run(self) -> None:
        """Real time: keep simulated time at wall time x speed-up, in batches of steps."""
        while self.cfg.clock_from_first_client and not self.hub.links:
            await asyncio.sleep(0.002)
        self.clock.start()
        loop = asyncio.get_running_loop()
        self.hub.clock = self.clock.now  # frames delayed by the link model arrive when due
        self.hub.later = lambda sim_s, callback: loop.call_later(self.clock.wall_delay(sim_s), callback)
        while True:
            target = self.clock.now()
            batch = 0
            while self.sim_time + self.dt <= target + 1e-9 and batch < 400:
                self._step()
                batch += 1
            wait = self.clock.wall_delay(self.sim_time + self.dt - self.clock.now())
            await asyncio.sleep(max(wait, 0.002) if batch < 400 else 0)

    def protocol_time(self) -> float:
        """Clock for mission-protocol re-requests and timeouts.

        Simulated time by default, as ArduPilot SITL does under SIM_SPEEDUP (so at 100x the 8 s
        cancel is 80 ms of wall time: scale ``retry_s``/``timeout_s`` by the speed-up, or set
        ``MissionServerConfig(wall_clock_timers=True)`` in real-time mode, for a client with
        wall-clock timers).
        """
        if self.cfg.mission.wall_clock_timers and not self.cfg.lockstep:
            return asyncio.get_running_loop().time()
        return self.sim_time

