"""The emulated ArduSub vehicle: configuration, the physics step, and the vehicle's actions.

It is an imperative shell around small pure parts (boot and position estimate, vehicle
dynamics, navigator, mission storage and protocol, battery, streams). One physics step
(``1 / physics_hz`` simulated seconds) advances boot, battery, guidance and motion, then sends
whatever telemetry is due on each link. Incoming frames are handled as they arrive (or when
their simulated latency has passed) by :mod:`sim.handlers`.
"""
from __future__ import annotations

import asyncio
import math

from epsplus_agent.clock import wall as wall_clock
from epsplus_agent.geometry import GeoFrame
from epsplus_agent.world import check_dock

from .actions import Actions
from .running import Running
from .battery import Battery
from .clock import SimClock
from .config import EmulatorConfig, Truth
from .ekf import STAGE_TEXTS, Estimate, Stage
from .links import LinkHub
from .mavlink import mav
from .mission_server import MissionServer
from .mission_store import MissionItem, MissionStore, home_item
from .modes import MODE_NAMES, MODES
from .navigator import Navigator, State
from .params import Params
from .telemetry import Telemetry
from .transport import Endpoint
from .guidance import arrived, auto_goal
from .vehicle import Goal, VehicleState, clip_motion, guide

__all__ = ["MODES", "Emulator", "EmulatorConfig", "Truth"]
CLIMB_RATE = 0.5  # m/s, depth changes
CONTACT_M = 0.05  # pressed against an obstacle: one collision until the vehicle moves this far away
_ESTIMATES = {stage: Estimate(stage) for stage in Stage}


class Emulator(Running, Actions):
    """An ArduSub-like vehicle. See docs/emulator.md."""

    def __init__(self, cfg: EmulatorConfig) -> None:
        from .handlers import handle

        self.cfg = cfg
        self.world = cfg.world
        if cfg.start_cell is not None:
            check_dock(self.world.blocked, cfg.start_cell, self.world.name)
        self.clock = SimClock(cfg.speedup, cfg.lockstep)
        self.geo = GeoFrame(cfg.home_lat, cfg.home_lon)
        self.dyn = cfg.dynamics
        self.dt = 1.0 / cfg.physics_hz
        self.sim_time = 0.0
        self.epoch0 = wall_clock()  # (simulated in lock-step: the same stamps on every run)
        n0, e0 = self.world.frame.cell_to_local(cfg.start_cell or self.world.dock)
        self.state = VehicleState(north=n0, east=e0, heading_deg=cfg.heading_deg % 360.0)
        self.depth = self.target_depth = cfg.depth_m
        self.climb = 0.0
        self.battery = Battery(cfg.battery)
        self.armed = False
        self.custom_mode = MODES["MANUAL"]
        self.home: tuple[float, float] | None = None  # set once the EKF has an origin
        self.stage = Stage.BOOT
        self.ran_flat = False
        self.collisions = 0
        self.distance_m = 0.0
        self.min_battery_pct = self.battery.percent
        self._contact: tuple[float, float] | None = None  # where the vehicle last touched an obstacle
        self._path: list[tuple[float, float, float]] = [(0.0, n0, e0)]
        self._next_sample = cfg.path_sample_s
        self.guided: Goal | None = None
        self.guided_vel_until = 0.0
        self.hub = LinkHub(cfg.faults, cfg.signing_key, cfg.require_signing, lambda ls, m: handle(self, ls, m),
                           self._link_closed)
        self.hub.epoch0 = self.epoch0
        self.store = MissionStore(self._home_item)
        self.mission = MissionServer(cfg.mission, self.store, self.hub.send, self.hub.text, self._may_clear)
        self.params = Params.sitl(**{"WPNAV_SPEED": cfg.wpnav_speed * 100.0, "BATT_CAPACITY": cfg.battery.capacity_mah,
                                     **cfg.params})
        self.navigator = Navigator(self.store, self.geo, self.params.values["WPNAV_SPEED"] / 100.0, cfg.water_depth_m)
        self.telemetry = Telemetry(self)
        self._endpoints: list[Endpoint] = []
        self.endpoints: list[str] = []
        self._task: asyncio.Task | None = None
        self._built: dict[str, list] = {}
        self.steps = 0
        self._enter_stage(cfg.boot.stage(0.0))

    @property
    def signing_stats(self):
        return self.hub.signing_stats

    def _link_closed(self, link) -> None:
        self.mission.link_closed(link)

    # ================================================================== the step
    def _step(self) -> None:
        self.sim_time = round(self.sim_time + self.dt, 9)
        self.hub.now = self.sim_time
        if self.cfg.lockstep:
            self.clock.advance_to(self.sim_time)
        self.steps += 1
        self._built = {}
        if self.cfg.faults.active:
            self.hub.deliver_delayed()
        if self.stage < Stage.POSITION:  # boot only moves forward, and POSITION is its end
            stage = self.cfg.boot.stage(self.sim_time)
            if stage != self.stage:
                self._enter_stage(stage)
        self._physics()
        self.mission.tick(self.protocol_time())
        self._send_streams()
        self.hub.flush_texts()

    def _enter_stage(self, stage: Stage) -> None:
        """Boot progress: texts, the mission library at READY, home and origin at ORIGIN."""
        for s in Stage:
            if self.stage < s <= stage or (s == stage == Stage.BOOT):
                for text in STAGE_TEXTS[s]:
                    self.statustext(mav.MAV_SEVERITY_INFO, text)
        self.stage = stage
        if stage >= Stage.READY and self.mission.max_items == 0:
            self.mission.init()
        if stage >= Stage.ORIGIN and self.home is None:
            self.home = self.geo.to_global(self.state.north, self.state.east)
            self.send_home(None)

    def _physics(self) -> None:
        s, dt = self.state, self.dt
        powered = self.armed and not self.ran_flat
        goal = self._goal() if powered else None
        start = (s.north, s.east)
        proposed = guide(s, goal, self.dyn, dt)
        end, hit = clip_motion(self.world.blocked, self.world.frame, start, proposed)
        if hit:
            s.vn = s.ve = 0.0
            if self._contact is None or math.dist(self._contact, end) > CONTACT_M:
                self._collision(end)
            self._contact = end
        elif self._contact is not None and math.dist(self._contact, end) > CONTACT_M:
            self._contact = None  # moved away: the next hit is a new collision
        self.distance_m += math.dist(start, end)
        s.north, s.east = end
        self._depth_step(powered)
        at_dock = math.hypot(s.north, s.east) <= self.battery.cfg.dock_radius_m
        self.battery.step(dt, s.speed if powered else 0.0, True, at_dock and (not self.armed or s.speed < 0.05))
        self.min_battery_pct = min(self.min_battery_pct, self.battery.percent)
        if self.battery.flat and not self.ran_flat:
            self._run_flat()
        if self.mode_name == "AUTO":
            self.navigator.update((s.north, s.east), self.depth, self._arrived(), self.sim_time)
            self.flush_navigator()
        if self.sim_time >= self._next_sample - 1e-9:
            self._path.append((self.sim_time, s.north, s.east))
            self._next_sample += self.cfg.path_sample_s

    def _arrived(self) -> bool:
        radius = self.params.values["WPNAV_RADIUS"] / 100.0
        return arrived(self.navigator.goal(), self.state, self.depth, self.dyn, radius, self.armed)

    def _depth_step(self, powered: bool) -> None:
        target = 0.0 if self.mode_name == "SURFACE" else self.target_depth
        if self.mode_name == "AUTO" and (g := self.navigator.goal()) is not None:
            target = g[2]
        if not powered:
            target = self.depth
        step = max(-CLIMB_RATE * self.dt, min(CLIMB_RATE * self.dt, target - self.depth))
        self.climb = -step / self.dt
        self.depth += step

    def _goal(self) -> Goal | None:
        mode = self.mode_name
        if mode == "AUTO":
            return auto_goal(self.navigator, self.state, self.dyn)
        if mode == "GUIDED" and self.guided is not None:
            if self.guided.velocity is not None and self.sim_time > self.guided_vel_until:
                self.guided = Goal(self.state.north, self.state.east, self.navigator.speed)
            return self.guided
        return None  # hold position: no pilot input

    def _collision(self, where: tuple[float, float]) -> None:
        self.collisions += 1
        r, c = self.world.frame.local_to_cell(*where)
        self._path.append((self.sim_time, where[0], where[1]))
        self.statustext(mav.MAV_SEVERITY_WARNING, f"Collision at N{where[0]:.2f} E{where[1]:.2f} cell {r},{c}")

    def _run_flat(self) -> None:
        self.ran_flat = True
        self.armed = False
        self.state.vn = self.state.ve = 0.0
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "Battery exhausted: vehicle stopped")

    def _send_streams(self) -> None:
        now, streaming = self.sim_time, self.estimate.streaming
        for ls in list(self.hub.links.values()):
            for name in ls.streams.due(now):
                if not streaming and name != "HEARTBEAT":
                    continue
                msgs = self._built.get(name)
                if msgs is None:
                    msgs = self._built[name] = self.telemetry.build(name)
                for msg in msgs:
                    self.hub.write(ls, msg)
        if self.hub.tlog is not None:
            self.hub.tlog.maybe_flush()

    # ================================================================== state
    @property
    def estimate(self) -> Estimate:
        """Read several times a step: one Estimate a stage, made once."""
        return _ESTIMATES[self.stage]

    @property
    def ekf_ready(self) -> bool:
        return self.estimate.position_ok

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    @property
    def position(self) -> tuple[float, float]:
        return self.state.north, self.state.east

    @property
    def bottom_distance(self) -> float:
        return max(self.cfg.water_depth_m - self.depth, 0.0)

    @property
    def truth(self) -> Truth:
        s = self.state
        return Truth(self.sim_time, s.north, s.east, self.depth, s.heading_deg,
                     self.world.frame.local_to_cell(s.north, s.east), s.speed, self.battery.energy_j,
                     self.battery.percent, self.battery.charging, self.collisions, self.ran_flat,
                     self.mode_name, self.armed, tuple(self.store.items()), self.navigator.current_seq,
                     self.navigator.complete, self.distance_m, tuple(self._path), self.min_battery_pct)

    def _home_item(self) -> MissionItem:
        lat, lon = self.home or (0.0, 0.0)
        return home_item(int(round(lat * 1e7)), int(round(lon * 1e7)), self.cfg.home_alt_m, self.home is not None)

    def _may_clear(self) -> bool:
        """``AP_Mission::clear``: refused while armed with the mission running."""
        return not (self.armed and self.navigator.state is State.RUNNING)
