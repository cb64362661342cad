"""An operator's tools for tests: a pymavlink ground station, and a mission flown with one watching.

:func:`fly_watched` flies the small area of ``e2e_support`` on the emulator in lock-step (as
``epsplus-agent simulate`` does) with the emulator listening on two TCP ports, the agent on the first
and a :class:`GroundStation` on the second, the way a person runs MAVProxy beside an agent on
ArduPilot's second serial port. The ground station is plain pymavlink in its own thread: it sends
its heartbeat (sysid 255, as QGroundControl and MAVProxy do) and records what the agent (240/191)
sends it through the vehicle.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from e2e_support import E0, scenario  # noqa: E402
from epsplus_agent import lockstep  # noqa: E402
from epsplus_agent.config import parse_config  # noqa: E402
from epsplus_agent.session import Outputs, fly, summarise  # noqa: E402
from epsplus_agent.world import GridMap, load_map  # noqa: E402

AGENT = (240, 191)


@dataclass
class GroundStation:
    """A ground station on ``conn``: heartbeats at ``beat_hz``, a record of the agent's texts and values.

    Heard from, sysid 255 arms ArduSub's GCS failsafe (FS_GCS_ENABLE 2: disarm after FS_GCS_TIMEOUT,
    5 s, without one): against a sped-up SITL the heartbeats must come as often in *its* time.
    """

    conn: str
    beat_hz: float = 2.0
    ids: tuple[int, int] = (255, 190)
    texts: list = field(default_factory=list)    # (wall s, severity, text) from the agent
    values: list = field(default_factory=list)   # (wall s, name, value) from the agent
    heard: dict = field(default_factory=dict)    # (sysid, compid) -> messages
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> "GroundStation":
        self._thread = threading.Thread(target=self._run, daemon=True, name="ground-station")
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10)

    def _run(self) -> None:
        m = mavutil.mavlink_connection(self.conn, source_system=self.ids[0], source_component=self.ids[1],
                                       autoreconnect=False)
        m.mav.robust_parsing = True
        # the vehicle's own streams off on this link (a ground station sets its own rates): in
        # lock-step they come many times faster than real time, and only the agent's are watched
        m.mav.request_data_stream_send(1, 1, 0, 0, 0)
        t0 = next_beat = time.monotonic()
        try:
            while not self._stop.is_set():
                if time.monotonic() >= next_beat:
                    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                         0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
                    next_beat += 1.0 / self.beat_hz
                msg = m.recv_match(blocking=True, timeout=0.05)
                if msg is not None and msg.get_type() != "BAD_DATA":
                    self._record(msg, time.monotonic() - t0)
            # what the vehicle sent before it stopped is in the socket already: read it all (told
            # to stop the moment the mission ended, the thread once missed the last text under load)
            while (msg := m.recv_match(blocking=True, timeout=0.2)) is not None:
                if msg.get_type() != "BAD_DATA":
                    self._record(msg, time.monotonic() - t0)
        finally:
            m.close()

    def _record(self, msg, t: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self.heard[src] = self.heard.get(src, 0) + 1
        if src != AGENT:
            return
        if msg.get_type() == "STATUSTEXT":
            self.texts.append((round(t, 2), msg.severity, msg.text))
        elif msg.get_type() == "NAMED_VALUE_FLOAT":
            self.values.append((round(t, 2), msg.name, msg.value))

    def series(self, name: str) -> list[float]:
        return [v for _, n, v in self.values if n == name]

    def lines(self) -> list[str]:
        """What a person would read in the ground station, in order."""
        out = [f"STATUSTEXT 240/191 severity {sev}: {text}" for _, sev, text in self.texts]
        names = dict.fromkeys(n for _, n, _ in self.values)
        out += [f"NAMED_VALUE_FLOAT {n}: {len(self.series(n))} values, "
                f"{' '.join(f'{v:g}' for v in self.series(n)[::max(len(self.series(n)) // 8, 1)])} ... "
                f"last {self.series(n)[-1]:g}" for n in names]
        return out


def small_mission(tmp_path: Path):
    """Config, world and outputs of the small area (``e2e_support.MAP``) for ``fly``."""
    mp, _ = scenario(tmp_path, e0=E0)
    cfg = parse_config({"map": {"file": str(mp)}, "energy": {"capacity": E0}}, "test")
    return cfg, load_map(mp), Outputs.create(tmp_path / "out", fresh=True)


def fly_watched(tmp_path: Path, observers: Callable[[GridMap], list], charge_w: float = 400.0
                ) -> tuple[dict, GroundStation]:
    """The small mission in lock-step, a ground station on the emulator's second port; its summary.

    ``observers(world)``: the ``attach`` list, made for the run's map (as the CLI makes them).
    """
    from sim import BatteryConfig, Emulator, EmulatorConfig

    cfg, world, out = small_mission(tmp_path)
    e = cfg.scenario.energy
    battery = BatteryConfig.for_planner_units(e.capacity, cfg.vehicle.coverage_speed, e.coverage_per_m,
                                              charge_w=charge_w)
    emu = Emulator(EmulatorConfig(world=world, sonar_range_m=cfg.scenario.sensor.range_m, battery=battery))

    async def main():
        first, second = await emu.start(["tcp:127.0.0.1:0", "tcp:127.0.0.1:0"])
        gcs = GroundStation(second).start()
        try:
            agent, stats = await fly(cfg, first, out, world, attach=observers(world))
        finally:
            await emu.stop()
            gcs.stop()
        return summarise(agent, stats, world), gcs

    return lockstep.run(main())
