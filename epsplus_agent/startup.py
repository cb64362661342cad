"""Before the first leg, and after the last: the vehicle made ready for the agent, then given back.

Streams asked for at the rates the agent uses; the EKF's position estimate waited for (nothing
positional is believed before it, :mod:`readiness`); a position, a battery reading and the
autopilot parameters the run depends on (``[params]``, each confirmed, put back at the end);
and a first sonar sweep from the dock.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import clock
from .events import EventLog
from .geometry import GridFrame
from .link.connection import MavConnection
from .link.errors import LinkError
from .link.params import ParamChanges, ParamClient, ParamError
from .options import AgentError, AgentOptions
from .perception import Perception, pose_list

# What the agent asks the vehicle for (Hz). LOCAL_POSITION_NED must be asked for on ArduSub;
# the rest is turned down from ArduSub's defaults to what the agent uses: decoding is most of its
# work, and a sped-up simulation multiplies every rate. A vehicle without OBSTACLE_DISTANCE can be
# given DISTANCE_SENSOR by raising its rate here; the readers take both.
STREAMS_HZ = {
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 5.0,
    mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE: 2.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.2,
    mavlink.MAVLINK_MSG_ID_RANGEFINDER: 0.2,
    # 0 = stop. Intervals are per link on ArduPilot: the ground station keeps its own streams.
    mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR: 0.0,   # the sweep comes as OBSTACLE_DISTANCE
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,  # readiness: nothing positional is believed before it
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 0.0,
}

class Startup:
    def __init__(self, link: MavConnection, frame: GridFrame, opts: AgentOptions, senses: Perception,
                 events: EventLog, params: dict[str, float]) -> None:
        self.link, self.frame, self.opts, self.senses, self.events = link, frame, opts, senses, events
        self.params = dict(params)
        self._param_changes = ParamChanges(ParamClient(link))

    async def prepare(self) -> None:
        for msg_id, hz in STREAMS_HZ.items():
            await self.link.set_message_interval(msg_id, hz)
        await self._wait_ready()
        await self.senses.wait_for(lambda: self.senses.telemetry.pose is not None and self.senses.telemetry.geo is not None,
                                   30.0, "no position from the vehicle after its EKF became ready")
        await self.senses.wait_for(lambda: self.senses.telemetry.battery is not None, 30.0, "no battery reading")
        await self._set_params()
        self.senses.expect_sweep()  # the first decision needs a sweep from the dock
        await self.senses.wait_for(lambda: self.senses.swept, 30.0, "no sonar reading from the vehicle")
        self.events.emit("ready", pose=pose_list(self.senses.telemetry.pose), battery=self.senses.battery_pct())

    async def _wait_ready(self) -> None:
        """Wait for the EKF's position estimate (see :mod:`readiness`), asking for its origin.

        ArduPilot sends GPS_GLOBAL_ORIGIN and HOME_POSITION only now and then; asked for with
        MAV_CMD_REQUEST_MESSAGE it answers at once (no answer before it has an origin).
        """
        self.events.emit("waiting_for_position", why="positions before the EKF is ready are not positions")
        deadline = clock.now() + self.opts.ready_timeout_s
        while not self.senses.readiness.ready:
            if clock.now() > deadline:
                raise AgentError(f"no position estimate from the vehicle after {self.opts.ready_timeout_s:.0f} s: "
                                 f"{self.senses.readiness.describe()}")
            if self.senses.readiness.origin is None:
                for msg_id in (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
                    self.link.send(self.link.mav.command_long_encode(
                        self.link.target_system, self.link.target_component,
                        mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))
            await self.senses.wait_for(lambda: self.senses.readiness.ready, 2.0, "", quiet=True)
        self.events.emit("position_ready", **self.senses.readiness.as_event())

    async def _set_params(self) -> None:
        """The autopilot parameters the run depends on (``[params]``), set before anything arms."""
        for name, value in self.params.items():
            self.events.emit("param_set", **await self._param_changes.apply(name, value))

    async def restore_params(self) -> None:
        """Put the parameters back, unless that would strand the vehicle.

        A run that ends with the vehicle armed away from the dock (aborted) leaves it flying its
        fail-safe tail home: the settings that let it do so without the agent (the pilot-input
        failsafe not disarming it) stay until it is home; the operator is told.
        """
        if not self._param_changes.before:
            return
        names = sorted(self._param_changes.before)
        if self.link.armed and not self.senses.near(self.frame.dock, 1.0):
            self.events.emit("params_kept", names=names,
                             why="the vehicle is armed away from the dock, flying its mission home")
            return
        try:
            for done in await self._param_changes.restore():
                self.events.emit("param_restored", **done)
        except (ParamError, LinkError) as exc:
            self.events.emit("params_not_restored", names=names, why=str(exc))
