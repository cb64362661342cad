"""The emulator in a child process, driven over a pipe: start, read ground truth, stop.

A sped-up emulator and an agent in one interpreter fight over one lock: at 200x the vehicle's
physics, sonar and telemetry alone keep a core busy, and every MAVLink round trip of a mission
upload waits for the other thread's time slice. In its own process the vehicle gets its own core,
exactly as ArduSub SITL does, and the two still meet only over the MAVLink socket.
"""
from __future__ import annotations

import asyncio
import multiprocessing as mp
from multiprocessing.connection import Connection

from epsplus_agent.errors import UserError

from .emulator import Emulator, EmulatorConfig, Truth


class EmulatorProcess:
    def __init__(self, cfg: EmulatorConfig) -> None:
        self.cfg = cfg
        ctx = mp.get_context("spawn")  # no inherited event loops or threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(cfg, child), name="epsplus-emulator", daemon=True)
        self.endpoints: list[str] = []

    def start(self, connections: list[str], timeout_s: float = 60.0) -> list[str]:
        self._proc.start()
        self._conn.send(("start", connections))
        if not self._conn.poll(timeout_s):
            self._proc.kill()
            raise UserError("the emulator did not start")
        kind, value = self._conn.recv()
        if kind == "error":
            self._proc.join(5)
            raise UserError(value)
        self.endpoints = value
        return value

    def truth(self) -> Truth:
        self._conn.send(("truth", None))
        return self._conn.recv()[1]

    def stop(self) -> Truth:
        """Stop the emulator; returns its final ground truth."""
        self._conn.send(("stop", None))
        truth = self._conn.recv()[1]
        self._proc.join(10)
        return truth


def _serve(cfg: EmulatorConfig, conn: Connection) -> None:
    asyncio.run(_main(cfg, conn))


async def _main(cfg: EmulatorConfig, conn: Connection) -> None:
    loop = asyncio.get_running_loop()
    emu = Emulator(cfg)
    done = asyncio.Event()

    def on_request() -> None:
        kind, value = conn.recv()
        if kind == "start":
            loop.create_task(_start(emu, value, conn))
        elif kind == "truth":
            conn.send(("truth", emu.truth))
        else:
            done.set()

    loop.add_reader(conn.fileno(), on_request)
    await done.wait()
    await emu.stop()
    conn.send(("truth", emu.truth))


async def _start(emu: Emulator, connections: list[str], conn: Connection) -> None:
    try:
        conn.send(("ready", await emu.start(connections)))
    except UserError as exc:
        conn.send(("error", str(exc)))
