"""The emulated ArduSub vehicle: links, commands and modes, the physics step, and telemetry.

It is an imperative shell around small pure parts (vehicle dynamics, navigator, mission
server, battery, streams). One physics step (``1 / physics_hz`` simulated seconds) updates
battery, guidance and motion, then sends whatever telemetry is due on each link. Incoming
frames are handled as they arrive (or when their simulated latency has passed).
"""
from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass, field, replace

from epsplus_agent.errors import UserError
from epsplus_agent.geometry import Cell, GeoFrame
from epsplus_agent.world import GridMap, check_dock

from .battery import Battery, BatteryConfig
from .clock import SimClock
from .faults import FaultConfig, FaultyDirection, link_faults
from .mavlink import SYSID, decoder, encoder, mav, message_name, pack
from .mission_server import MissionItem, MissionServer, MissionServerConfig
from .navigator import Navigator
from .params import Params
from .signing import SigningStats, sign_link
from .streams import STREAM_GROUPS, Streams
from .telemetry import Telemetry
from epsplus_agent.tlog import TlogWriter
from .transport import Endpoint, InProcessPeer, Link, make_endpoint
from .vehicle import DynamicsConfig, Goal, VehicleState, clip_motion, guide

MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "CIRCLE": 7,
         "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}
MODE_NAMES = {v: k for k, v in MODES.items()}
FORCE_DISARM = 21196
GUIDED_VELOCITY_TIMEOUT_S = 3.0
CLIMB_RATE = 0.5  # m/s, depth changes


@dataclass(frozen=True)
class EmulatorConfig:
    world: GridMap
    home_lat: float = -35.363261  # ArduPilot SITL's default location (CMAC)
    home_lon: float = 149.165230
    home_alt_m: float = 0.0  # altitude of the water surface (AMSL)
    depth_m: float = 2.0  # operating depth below the surface
    water_depth_m: float = 10.0  # surface to bottom: RANGEFINDER reads this minus depth
    sonar_range_m: float = 5.0
    speedup: float = 1.0
    lockstep: bool = False
    physics_hz: float = 20.0
    wpnav_speed: float = 1.0  # m/s, WPNAV_SPEED
    ekf_ready_after_s: float = 0.0  # ArduSub SITL: about 35 s
    start_cell: Cell | None = None  # default: the dock
    heading_deg: float = 0.0
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    mission: MissionServerConfig = field(default_factory=MissionServerConfig)
    tlog: str | None = None
    path_sample_s: float = 1.0
    signing_key: bytes | None = None  # 32 bytes: sign every frame sent, verify every frame heard
    require_signing: bool = False  # refuse unsigned frames (needs signing_key)

    def __post_init__(self) -> None:
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"signing_key must be 32 bytes, got {len(self.signing_key)}")
        if self.require_signing and self.signing_key is None:
            raise ValueError("require_signing needs a signing_key")


@dataclass(frozen=True)
class Truth:
    """Ground truth for tests: what really happened, whatever the telemetry said."""

    sim_time: float
    north: float
    east: float
    depth: float
    heading_deg: float
    cell: Cell
    speed: float
    energy_j: float
    battery_pct: float
    charging: bool
    collisions: int
    ran_flat: bool
    mode: str
    armed: bool
    mission_items: tuple[MissionItem, ...]
    mission_seq: int
    mission_complete: bool
    distance_m: float
    path: tuple[tuple[float, float, float], ...]  # (sim time, north, east)
    min_battery_pct: float = 100.0  # the lowest true charge of the whole run (faults never touch it)

    @property
    def position(self) -> tuple[float, float]:
        return self.north, self.east


@dataclass
class _LinkState:
    link: Link
    index: int
    dec: object
    enc: object
    streams: Streams
    fin: FaultyDirection
    fout: FaultyDirection


class Emulator:
    """An ArduSub-like vehicle. See docs/emulator.md."""

    def __init__(self, cfg: EmulatorConfig) -> None:
        self.cfg = cfg
        self.world = cfg.world
        if cfg.start_cell is not None:
            check_dock(self.world.blocked, cfg.start_cell, self.world.name)
        self.clock = SimClock(cfg.speedup, cfg.lockstep)
        self.geo = GeoFrame(cfg.home_lat, cfg.home_lon)
        self.dyn = cfg.dynamics
        self.dt = 1.0 / cfg.physics_hz
        self.sim_time = 0.0
        self.epoch0 = time.time()
        n0, e0 = self.world.frame.cell_to_local(cfg.start_cell or self.world.dock)
        self.state = VehicleState(north=n0, east=e0, heading_deg=cfg.heading_deg % 360.0)
        self.depth = cfg.depth_m
        self.target_depth = cfg.depth_m
        self.climb = 0.0
        self.battery = Battery(cfg.battery)
        self.armed = False
        self.custom_mode = MODES["MANUAL"]
        self.home = self.geo.to_global(n0, e0)
        self.ekf_ready = False
        self.ran_flat = False
        self.collisions = 0
        self.distance_m = 0.0
        self.min_battery_pct = self.battery.percent
        self._in_contact = False
        self._path: list[tuple[float, float, float]] = [(0.0, n0, e0)]
        self._next_sample = cfg.path_sample_s
        self._guided: Goal | None = None
        self._guided_vel_until = 0.0
        self.navigator = Navigator(self.dyn, cfg.wpnav_speed, self.geo, self._on_reached)
        self.mission = MissionServer(cfg.mission, self._send, self._home_item, self.statustext,
                                     self._on_mission_replaced)
        self.params = Params.for_vehicle(cfg.wpnav_speed, self.dyn.acceptance_m, self.dyn.accel,
                                         cfg.battery.capacity_wh, cfg.battery.nominal_v)
        self.telemetry = Telemetry(self)
        self._links: dict[Link, _LinkState] = {}
        self._link_count = 0
        self._endpoints: list[Endpoint] = []
        self.endpoints: list[str] = []
        self._task: asyncio.Task | None = None
        self._tlog: TlogWriter | None = None
        self._built: dict[str, list] = {}
        self.steps = 0
        self.signing_stats = SigningStats()

    # ================================================================== lifecycle
    async def start(self, connections: list[str] | None = None) -> list[str]:
        """Open the endpoints (default ``tcp:127.0.0.1:5760``) and, unless lock-step, start running."""
        if self.cfg.tlog:
            self._tlog = TlogWriter(self.cfg.tlog, append=False)
        try:
            for conn in connections if connections is not None else ["tcp:127.0.0.1:5760"]:
                ep = make_endpoint(conn, self._attach)
                self.endpoints.append(await ep.open())
                self._endpoints.append(ep)
        except UserError:
            await self.stop()
            raise
        self.clock.start()
        if not self.cfg.lockstep:
            self._task = asyncio.create_task(self._run())
        return list(self.endpoints)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
        for ep in self._endpoints:
            await ep.close()
        self._endpoints.clear()
        for ls in list(self._links.values()):
            ls.link.close()
        if self._tlog is not None:
            self._tlog.close()

    async def __aenter__(self) -> "Emulator":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    def open_inprocess(self, name: str = "inprocess") -> InProcessPeer:
        """A client connected without sockets (frames are still real MAVLink bytes)."""
        peer = InProcessPeer(name)
        self._attach(peer.link)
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
        while True:
            target = self.clock.now()
            batch = 0
            while self.sim_time + self.dt <= target + 1e-9 and batch < 400:
                self._step()
                batch += 1
            wait = self.clock.wall_delay(self.sim_time + self.dt - self.clock.now())
            await asyncio.sleep(max(wait, 0.002) if batch < 400 else 0)

    # ================================================================== links
    def _attach(self, link: Link) -> None:
        fin, fout = link_faults(self.cfg.faults, self._link_count)
        ls = _LinkState(link, self._link_count, decoder(), encoder(),
                        Streams.defaults(self.sim_time), fin, fout)
        if self.cfg.signing_key is not None:
            sign_link(ls.enc, ls.dec, self.cfg.signing_key, self.cfg.require_signing, self.signing_stats,
                      self._link_count)
        self._link_count += 1
        self._links[link] = ls
        link.on_data = self._on_bytes
        link.on_close = self._detach

    def _detach(self, link: Link) -> None:
        self._links.pop(link, None)
        self.mission.link_closed(link)

    def _on_bytes(self, link: Link, data: bytes) -> None:
        ls = self._links.get(link)
        if ls is None:
            return
        try:
            msgs = ls.dec.parse_buffer(data) or []
        except Exception:  # a corrupt frame: robust parsing skips it next time
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if self.cfg.faults.active:
                for m in ls.fin.admit(msg, self.sim_time):
                    self._handle(ls, m)
            else:
                self._handle(ls, msg)

    def _send(self, link: Link, msg) -> None:
        ls = self._links.get(link)
        if ls is not None:
            self._write(ls, msg)

    def _write(self, ls: _LinkState, msg) -> None:
        frame = pack(ls.enc, msg)
        if self._tlog is not None:
            self._tlog.write(frame, self.epoch0 + self.sim_time)
        if not self.cfg.faults.active:
            ls.link.write(frame)
            return
        for f in ls.fout.admit(frame, self.sim_time):
            ls.link.write(f)

    def broadcast(self, msg) -> None:
        for ls in list(self._links.values()):
            self._write(ls, msg)

    def statustext(self, severity: int, text: str) -> None:
        self.broadcast(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    # ================================================================== the step
    def _step(self) -> None:
        self.sim_time = round(self.sim_time + self.dt, 9)
        if self.cfg.lockstep:
            self.clock.advance_to(self.sim_time)
        self.steps += 1
        self._built = {}
        if self.cfg.faults.active:
            self._deliver_delayed()
        if not self.ekf_ready and self.sim_time >= self.cfg.ekf_ready_after_s:
            self.ekf_ready = True
            self.statustext(mav.MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS")
        self._physics()
        self.mission.tick(self.protocol_time())
        self._send_streams()

    def _deliver_delayed(self) -> None:
        for ls in list(self._links.values()):
            for msg in ls.fin.due(self.sim_time):
                self._handle(ls, msg)
            for frame in ls.fout.due(self.sim_time):
                ls.link.write(frame)

    def _physics(self) -> None:
        s, dt = self.state, self.dt
        powered = self.armed and not self.ran_flat
        goal = self._goal() if powered else None
        start = (s.north, s.east)
        proposed = guide(s, goal, self.dyn, dt)
        end, hit = clip_motion(self.world.blocked, self.world.frame, start, proposed)
        if hit:
            s.vn = s.ve = 0.0
            if not self._in_contact:
                self._collision(end)
        self._in_contact = hit
        self.distance_m += math.dist(start, end)
        s.north, s.east = end
        self._depth_step(powered)
        at_dock = math.hypot(s.north, s.east) <= self.battery.cfg.dock_radius_m
        holding = s.speed < 0.05
        self.battery.step(dt, s.speed if powered else 0.0, True, at_dock and (not self.armed or holding))
        self.min_battery_pct = min(self.min_battery_pct, self.battery.percent)
        if self.battery.flat and not self.ran_flat:
            self._run_flat()
        if powered and self.mode_name == "AUTO" and self.navigator.started:
            self.navigator.update((s.north, s.east), self.sim_time)
        if self.sim_time >= self._next_sample - 1e-9:
            self._path.append((self.sim_time, s.north, s.east))
            self._next_sample += self.cfg.path_sample_s

    def _depth_step(self, powered: bool) -> None:
        target = 0.0 if self.mode_name == "SURFACE" else self.target_depth
        if not powered:
            target = self.depth
        step = max(-CLIMB_RATE * self.dt, min(CLIMB_RATE * self.dt, target - self.depth))
        self.climb = -step / self.dt
        self.depth += step

    def _goal(self) -> Goal | None:
        s = self.state
        here = (s.north, s.east)
        mode = self.mode_name
        if mode == "AUTO" and self.navigator.started:
            return self.navigator.goal(here)
        if mode == "GUIDED" and self._guided is not None:
            if self._guided.velocity is not None and self.sim_time > self._guided_vel_until:
                self._guided = Goal(s.north, s.east, self.navigator.default_speed)
            return self._guided
        return None  # hold position: no pilot input

    def _collision(self, where: tuple[float, float]) -> None:
        self.collisions += 1
        r, c = self.world.frame.local_to_cell(*where)
        self._path.append((self.sim_time, where[0], where[1]))
        self.statustext(mav.MAV_SEVERITY_WARNING,
                        f"Collision at N{where[0]:.2f} E{where[1]:.2f} cell {r},{c}")

    def _run_flat(self) -> None:
        self.ran_flat = True
        self.armed = False
        self.state.vn = self.state.ve = 0.0
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "Battery exhausted: vehicle stopped")

    def _send_streams(self) -> None:
        now = self.sim_time
        for ls in list(self._links.values()):
            for name in ls.streams.due(now):
                msgs = self._built.get(name)
                if msgs is None:
                    msgs = self._built[name] = self.telemetry.build(name)
                for msg in msgs:
                    self._write(ls, msg)
        if self._tlog is not None:
            self._tlog.maybe_flush()

    # ================================================================== state
    def protocol_time(self) -> float:
        """Clock for mission-protocol re-requests and timeouts.

        Simulated time by default, as ArduPilot SITL does under SIM_SPEEDUP (so at 100x the 8 s
        cancel is 80 ms of wall time: scale ``retry_s``/``timeout_s`` by the speed-up, or set
        ``MissionServerConfig(wall_clock_timers=True)`` in real-time mode, for a client with
        wall-clock timers).
        """
        if self.cfg.mission.wall_clock_timers and not self.cfg.lockstep:
            return time.monotonic()
        return self.sim_time

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    @property
    def bottom_distance(self) -> float:
        return max(self.cfg.water_depth_m - self.depth, 0.0)

    @property
    def truth(self) -> Truth:
        s = self.state
        return Truth(self.sim_time, s.north, s.east, self.depth, s.heading_deg,
                     self.world.frame.local_to_cell(s.north, s.east), s.speed, self.battery.energy_j,
                     self.battery.percent, self.battery.charging, self.collisions, self.ran_flat,
                     self.mode_name, self.armed, tuple(self.mission.items), self.navigator.current_seq,
                     self.navigator.complete, self.distance_m, tuple(self._path), self.min_battery_pct)

    def _home_item(self) -> MissionItem:
        lat, lon = self.home
        return MissionItem(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), self.cfg.home_alt_m)

    def _on_reached(self, seq: int) -> None:
        self.broadcast(mav.MAVLink_mission_item_reached_message(seq))
        self.statustext(mav.MAV_SEVERITY_INFO, f"Reached command #{seq}")

    def _on_mission_replaced(self) -> None:
        running = self.mode_name == "AUTO" and self.navigator.started
        self.navigator.set_mission(self.mission.items, (self.state.north, self.state.east), running)

    # ================================================================== incoming
    def _handle(self, ls: _LinkState, msg) -> None:
        if msg.get_srcSystem() == SYSID and msg.get_srcComponent() == 1:
            return  # our own echo
        if self.mission.handle(ls.link, msg, self.protocol_time()):
            return
        handler = _HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, ls, msg)

    def _ack(self, ls: _LinkState, msg, command: int, result: int) -> None:
        self._write(ls, mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))

    def _on_command(self, ls: _LinkState, msg) -> None:
        if msg.target_system not in (0, SYSID):
            return
        from .commands import run_command

        result = run_command(self, ls, msg)
        if result is not None:
            self._ack(ls, msg, msg.command, result)

    def _on_set_mode(self, ls: _LinkState, msg) -> None:
        if msg.target_system not in (0, SYSID):
            return
        result = self.set_mode(msg.custom_mode) if msg.base_mode & 1 else mav.MAV_RESULT_UNSUPPORTED
        self._ack(ls, msg, mav.MAVLINK_MSG_ID_SET_MODE, result)

    def _on_request_data_stream(self, ls: _LinkState, msg) -> None:
        names = STREAM_GROUPS.get(msg.req_stream_id, ())
        hz = msg.req_message_rate if msg.start_stop else 0
        for name in names:
            ls.streams.set_hz(name, hz, self.sim_time)

    def _on_mission_set_current(self, ls: _LinkState, msg) -> None:
        if msg.target_system not in (0, SYSID):
            return
        if not self.set_current(msg.seq):
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mission: invalid item {msg.seq}")
        self._write(ls, self.telemetry.mission_current()[0])

    def _on_position_target(self, ls: _LinkState, msg) -> None:
        if msg.target_system not in (0, SYSID) or self.mode_name != "GUIDED":
            return
        from .commands import guided_goal

        goal = guided_goal(self, msg)
        if goal is not None:
            self._guided = goal
            if goal.velocity is not None:
                self._guided_vel_until = self.sim_time + GUIDED_VELOCITY_TIMEOUT_S

    def _on_timesync(self, ls: _LinkState, msg) -> None:
        if msg.tc1 == 0:
            self._write(ls, mav.MAVLink_timesync_message(int(self.sim_time * 1e9), msg.ts1))

    def _on_param(self, ls: _LinkState, msg) -> None:
        from .commands import handle_param

        handle_param(self, ls, msg)

    # ================================================================== actions
    def set_mode(self, mode: int) -> int:
        """Change flight mode like ArduSub: AUTO needs a mission; AUTO/GUIDED need a position."""
        if mode not in MODE_NAMES:
            return mav.MAV_RESULT_FAILED
        name = MODE_NAMES[mode]
        if name in ("AUTO", "GUIDED") and not self.ekf_ready:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change failed: need position estimate")
            return mav.MAV_RESULT_FAILED
        if name == "AUTO" and not self.mission.items:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change failed: mission is empty")
            return mav.MAV_RESULT_FAILED
        self.custom_mode = mode
        here = (self.state.north, self.state.east)
        if name == "AUTO":
            self.navigator.start(here)
        else:
            self.navigator.started = self.navigator.started and name != "AUTO"
        if name == "GUIDED":
            self._guided = Goal(here[0], here[1], self.navigator.default_speed)
        return mav.MAV_RESULT_ACCEPTED

    def arm(self, arm: bool) -> int:
        if arm:
            if self.ran_flat or self.battery.flat:
                self.statustext(mav.MAV_SEVERITY_CRITICAL, "PreArm: Battery exhausted")
                return mav.MAV_RESULT_FAILED
            if not self.armed:
                self.home = self.geo.to_global(self.state.north, self.state.east)
                self.statustext(mav.MAV_SEVERITY_INFO, "Arming motors")
            self.armed = True
        else:
            if self.armed:
                self.statustext(mav.MAV_SEVERITY_INFO, "Disarming motors")
            self.armed = False
        return mav.MAV_RESULT_ACCEPTED

    def set_current(self, seq: int) -> bool:
        running = self.mode_name == "AUTO" and self.navigator.started
        return self.navigator.set_current(seq, (self.state.north, self.state.east), running)

    def set_speed(self, speed: float) -> None:
        self.navigator.speed = min(speed, self.dyn.max_speed)

    def set_default_speed(self, speed: float) -> None:
        self.navigator.default_speed = speed
        self.navigator.speed = speed

    def set_acceptance(self, radius_m: float) -> None:
        self.dyn = replace(self.dyn, acceptance_m=radius_m)
        self.navigator.dyn = self.dyn

    def request_message(self, ls: _LinkState, msg_id: int) -> int:
        name = message_name(msg_id)
        msgs = self.telemetry.build(name) if name else []
        for m in msgs:
            self._write(ls, m)
        return mav.MAV_RESULT_ACCEPTED if msgs else mav.MAV_RESULT_FAILED

    def set_interval(self, ls: _LinkState, msg_id: int, interval_us: float) -> int:
        name = message_name(msg_id)
        if name is None or name not in self.telemetry.builders or name == "AUTOPILOT_VERSION":
            return mav.MAV_RESULT_FAILED
        if interval_us < 0:
            ls.streams.set_hz(name, 0.0, self.sim_time)
        elif interval_us == 0:
            ls.streams.set_default(name, self.sim_time)
        else:
            ls.streams.set_hz(name, 1e6 / interval_us, self.sim_time)
        return mav.MAV_RESULT_ACCEPTED


_HANDLERS = {
    "COMMAND_LONG": Emulator._on_command,
    "COMMAND_INT": Emulator._on_command,
    "SET_MODE": Emulator._on_set_mode,
    "REQUEST_DATA_STREAM": Emulator._on_request_data_stream,
    "MISSION_SET_CURRENT": Emulator._on_mission_set_current,
    "SET_POSITION_TARGET_LOCAL_NED": Emulator._on_position_target,
    "SET_POSITION_TARGET_GLOBAL_INT": Emulator._on_position_target,
    "TIMESYNC": Emulator._on_timesync,
    "PARAM_REQUEST_LIST": Emulator._on_param,
    "PARAM_REQUEST_READ": Emulator._on_param,
    "PARAM_SET": Emulator._on_param,
}
