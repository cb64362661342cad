"""Replaying a run from its tlog alone: obstacles, segments, trips, the picture, bad files.

The tlog is synthetic but built like the agent's: the vehicle (system 1) streams
LOCAL_POSITION_NED, ATTITUDE, OBSTACLE_DISTANCE (body frame, from the shared ray-caster against a
hidden map), MISSION_CURRENT and VFR_HUD; the agent (system 240) uploads one mission per trip with
DO_CHANGE_SPEED items (0.5 m/s coverage, 1.0 m/s transit) and the vehicle accepts it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from epsplus_agent import cli
from epsplus_agent.errors import UserError
from epsplus_agent.geometry import GeoFrame, GridFrame, cast_ray
from epsplus_agent.link import mavlink
from epsplus_agent.plot import split_trips
from epsplus_agent.replay import collect, replay_tlog
from epsplus_agent.tlog import TlogWriter, read_tlog

ROWS, COLS, DOCK, OBSTACLE = 6, 8, (5, 0), (1, 4)
FRAME = GridFrame(DOCK, 1.0)
GEO = GeoFrame(47.0, 8.0)
NED_AT_DOCK = (12.0, -3.0)  # the autopilot's local origin is not the dock
COVER, TRANSIT = 0.5, 1.0
EPOCH = 1_700_000_000.0

# Each trip: (waypoint cell, speed flown to reach it). Trip 1 sweeps row 3 and comes home along
# row 5; trip 2 sweeps row 1 up to the obstacle, which its sonar sees, and comes home.
TRIPS = [
    [((3, 0), TRANSIT), ((3, 7), COVER), ((4, 7), COVER), ((4, 1), COVER), ((5, 1), TRANSIT), ((5, 0), TRANSIT)],
    [((1, 0), TRANSIT), ((1, 3), COVER), ((2, 3), COVER), ((2, 1), COVER), ((5, 1), TRANSIT), ((5, 0), TRANSIT)],
]


def world() -> np.ndarray:
    blocked = np.zeros((ROWS, COLS), dtype=bool)
    blocked[OBSTACLE] = True
    return blocked


@dataclass
class Flight:
    """Writes what the agent's tlog would hold for a vehicle flying ``TRIPS`` on ``world()``."""

    log: TlogWriter
    missions: bool = True
    yaw_error: float = 0.0  # degrees added to, then taken from, successive ATTITUDE headings
    t: float = 0.0
    north: float = 0.0
    east: float = 0.0
    yaw: float = 0.0
    vehicle: object = field(default_factory=lambda: mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    agent: object = field(default_factory=lambda: mavlink.MAVLink(None, srcSystem=240, srcComponent=191))
    current: int = 0
    _next_sweep: float = 0.0

    def send(self, link, msg) -> None:
        self.log.write(bytes(msg.pack(link)), timestamp=EPOCH + self.t)
        link.seq = (link.seq + 1) % 256

    def upload(self, trip) -> dict[int, int]:
        """One mission per trip: home, then a speed item wherever the speed changes, then the waypoint."""
        items, seq_of, speed = [("home", None)], {}, None
        for k, (cell, v) in enumerate(trip):
            if v != speed:
                items.append(("speed", v))
                speed = v
            seq_of[k] = len(items)
            items.append(("wp", cell))
        if not self.missions:
            return seq_of
        self.send(self.agent, self.agent.mission_count_encode(1, 1, len(items), 0))
        for seq, (kind, value) in enumerate(items):
            if kind == "speed":
                msg = self.agent.mission_item_int_encode(1, 1, seq, mav.MAV_FRAME_MISSION, mav.MAV_CMD_DO_CHANGE_SPEED,
                                                         0, 1, 1.0, value, -1.0, 0, 0, 0, 0.0, 0)
            else:
                lat, lon = GEO.to_global(*FRAME.cell_to_local(DOCK if value is None else value))
                msg = self.agent.mission_item_int_encode(1, 1, seq, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                         mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                                         round(lat * 1e7), round(lon * 1e7), -2.0, 0)
            self.send(self.agent, msg)
        self.send(self.vehicle, self.vehicle.mission_ack_encode(240, 191, mav.MAV_MISSION_ACCEPTED, 0))
        return seq_of

    def tick(self, vn: float, ve: float, speed_now: float) -> None:
        """0.2 s of vehicle output at the current state."""
        v = self.vehicle
        ms = int(round(self.t * 1000))
        if self.missions:
            self.send(v, v.mission_current_encode(self.current, 0, 0, 0))
        self.send(v, v.vfr_hud_encode(speed_now, speed_now, int(self.yaw) % 360, 0, 0.0, 0.0))
        yaw = self.yaw + (self.yaw_error if ms % 400 else -self.yaw_error)
        self.send(v, v.attitude_encode(ms, 0.0, 0.0, math.radians((yaw + 180) % 360 - 180), 0, 0, 0))
        self.send(v, v.local_position_ned_encode(ms, NED_AT_DOCK[0] + self.north, NED_AT_DOCK[1] + self.east,
                                                 2.0, vn, ve, 0.0))
        if self.t >= self._next_sweep:
            self.sweep()
            self._next_sweep = self.t + 0.5
        self.t = round(self.t + 0.2, 6)

    def sweep(self) -> None:
        origin = FRAME.local_to_grid(self.north, self.east)
        dist = []
        for i in range(72):
            d = cast_ray(world(), origin, (self.yaw + 5 * i) % 360, 5.0)
            dist.append(501 if d >= 5.0 else int(round(d * 100)))
        self.send(self.vehicle, self.vehicle.obstacle_distance_encode(
            int(self.t * 1e6), mav.MAV_DISTANCE_SENSOR_ULTRASOUND, dist, 5, 20, 500, 0.0, 0.0,
            mav.MAV_FRAME_BODY_FRD))

    def hold(self, seconds: float) -> None:
        for _ in range(int(round(seconds / 0.2))):
            self.tick(0.0, 0.0, 0.0)

    def fly(self, cell, speed: float) -> None:
        tn, te = FRAME.cell_to_local(cell)
        dn, de = tn - self.north, te - self.east
        length = math.hypot(dn, de)
        self.yaw = math.degrees(math.atan2(de, dn)) % 360
        steps = max(1, math.ceil(length / (speed * 0.2)))
        for k in range(1, steps + 1):
            self.north, self.east = tn - dn * (1 - k / steps), te - de * (1 - k / steps)
            self.tick(dn / length * speed, de / length * speed, speed)

    def run(self, trips=TRIPS) -> None:
        self.hold(2.0)
        for trip in trips:
            seq_of = self.upload(trip)
            for k, (cell, speed) in enumerate(trip):
                self.current = seq_of[k]
                self.fly(cell, speed)
            self.hold(10.0)  # recharging on the dock


def write_log(path, missions: bool = True, trips=TRIPS, yaw_error: float = 0.0) -> None:
    with TlogWriter(path) as log:
        Flight(log, missions, yaw_error).run(trips)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "mission.tlog"
    write_log(path)
    return path


def offset(replay) -> tuple[int, int]:
    """Replay grid index minus true map index (the replay grid also holds the walls around the map)."""
    return replay.dock[0] - DOCK[0], replay.dock[1] - DOCK[1]


def to_true(replay, cell) -> tuple[int, int]:
    dr, dc = offset(replay)
    return cell[0] - dr, cell[1] - dc


def test_the_obstacle_the_sonar_saw_is_on_the_map_and_nothing_free_is(log):
    replay = replay_tlog(log)
    truth = world()
    inside = {to_true(replay, (r, c)) for r, c in zip(*np.nonzero(replay.obstacles))}
    inside = {c for c in inside if 0 <= c[0] < ROWS and 0 <= c[1] < COLS}
    assert inside == {OBSTACLE}
    for r, c in zip(*np.nonzero(replay.seen_free)):
        tr, tc = to_true(replay, (r, c))
        assert 0 <= tr < ROWS and 0 <= tc < COLS and not truth[tr, tc]


def test_echoes_misplaced_by_a_heading_error_are_outvoted(tmp_path):
    path = tmp_path / "compass.tlog"
    write_log(path, yaw_error=1.0)
    run, _ = collect(msg for _t, msg in read_tlog(path))
    assert any(run.free[c] for c in run.hits), "the heading error should make some readings disagree"
    replay = replay_tlog(path)
    inside = {to_true(replay, (r, c)) for r, c in zip(*np.nonzero(replay.obstacles))}
    assert {c for c in inside if 0 <= c[0] < ROWS and 0 <= c[1] < COLS} == {OBSTACLE}
    assert replay.shape == (ROWS + 2, COLS + 2)


def test_the_grid_covers_everything_seen_with_the_dock_where_the_run_started(log):
    replay = replay_tlog(log)
    # The map's edge reads as a wall, so the grid is the map plus a one-cell ring of wall.
    assert replay.shape == (ROWS + 2, COLS + 2)
    assert offset(replay) == (1, 1)
    assert replay.steps[0]["cell"] == list(replay.dock)


def test_cells_crossed_only_on_the_way_out_or_home_are_entered_though_not_covered(log):
    """summary.json counts the cells the track entered; the replay's coverage only those flown at
    coverage speed. The plot reports both, so the two figures can be told apart, not mistaken."""
    replay = replay_tlog(log)
    entered = {to_true(replay, (r, c)) for r, c in zip(*np.nonzero(replay.entered))}
    covered = {to_true(replay, (r, c)) for r, c in zip(*np.nonzero(replay.covered))}
    assert covered < entered
    assert {(2, 0), (5, 1)} <= entered - covered  # an advance cell and a retreat cell
    assert entered == {tuple(to_true(replay, s["cell"])) for s in replay.steps}
    assert replay.entered_ratio > replay.coverage_ratio


def test_segments_trips_and_coverage_follow_the_commanded_speeds(log):
    replay = replay_tlog(log)
    assert replay.trips == 2
    trips = split_trips(replay.steps)
    assert len(trips) == 2
    for trip in trips:
        kinds = [s["segment"] for s in trip[1:]]
        first_cover, last_cover = kinds.index("coverage"), len(kinds) - 1 - kinds[::-1].index("coverage")
        assert set(kinds[:first_cover]) == {"advance"}
        assert set(kinds[first_cover:last_cover + 1]) == {"coverage"}
        assert set(kinds[last_cover + 1:]) == {"retreat"}
        assert trip[-1]["cell"] == list(replay.dock)
    by_cell = {(tuple(to_true(replay, s["cell"])), s["segment"]) for s in replay.steps}
    assert ((3, 5), "coverage") in by_cell and ((1, 2), "coverage") in by_cell
    assert ((2, 0), "advance") in by_cell and ((5, 1), "retreat") in by_cell
    swept = {(3, c) for c in range(8)} | {(4, c) for c in range(1, 8)} | {(1, c) for c in range(4)} \
        | {(2, c) for c in range(1, 4)}
    covered = {to_true(replay, (r, c)) for r, c in zip(*np.nonzero(replay.covered))}
    assert covered == swept
    assert replay.coverage_ratio == pytest.approx(len(swept) / (ROWS * COLS - 1))
    expected_m = 2 + 7 + 1 + 6 + 1 + 1 + 4 + 3 + 1 + 2 + 3 + 1
    assert replay.path_length_m == pytest.approx(expected_m, abs=1e-6)


def test_without_mission_messages_groundspeed_decides_the_segments(tmp_path, log):
    path = tmp_path / "no-missions.tlog"
    write_log(path, missions=False)
    with_missions, without = replay_tlog(log), replay_tlog(path)
    assert [s["segment"] for s in without.steps] == [s["segment"] for s in with_missions.steps]
    assert without.trips == 2


def test_a_truncated_log_plots_what_it_has(tmp_path, log):
    data = log.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: int(len(data) * 0.72) + 3])  # mid-frame, in the second trip
    replay = replay_tlog(cut)
    assert replay.trips == 2 and split_trips(replay.steps)[-1][-1]["cell"] != list(replay.dock)
    assert cli.main(["plot", str(cut)]) == 0
    assert (tmp_path / "cut.png").stat().st_size > 0


@settings(max_examples=12, deadline=None)
@given(fraction=st.floats(0.0, 1.0))
def test_a_log_cut_anywhere_replays_or_is_a_clean_error(tmp_path_factory, log, fraction):
    cut = tmp_path_factory.mktemp("cut") / "cut.tlog"
    data = log.read_bytes()
    cut.write_bytes(data[: int(len(data) * fraction)])
    try:
        replay = replay_tlog(cut)
    except UserError as exc:
        assert "no LOCAL_POSITION_NED" in str(exc)
        return
    assert replay.steps[0]["cell"] == list(replay.dock)
    assert all(0 <= s["cell"][0] < replay.shape[0] and 0 <= s["cell"][1] < replay.shape[1] for s in replay.steps)
    assert not any(replay.obstacles[tuple(s["cell"])] for s in replay.steps)


def test_of_several_runs_in_one_file_the_last_is_replayed(tmp_path, log):
    path = tmp_path / "two.tlog"
    short = tmp_path / "short.tlog"
    write_log(short, trips=TRIPS[:1])
    path.write_bytes(log.read_bytes() + short.read_bytes())
    replay = replay_tlog(path)
    assert replay.runs == 2 and replay.trips == 1


def test_plot_writes_a_png_next_to_the_log_or_where_asked(tmp_path, log, capsys):
    assert cli.main(["plot", str(log)]) == 0
    png = log.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 trips" in capsys.readouterr().out
    out = tmp_path / "picture.png"
    assert cli.main(["plot", str(log), "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("content", [None, b"", b"this is not a telemetry log\n" * 50, bytes(range(256)) * 40])
def test_a_missing_or_foreign_file_is_one_line_and_exit_2(tmp_path, capsys, content):
    path = tmp_path / "bad.tlog"
    if content is not None:
        path.write_bytes(content)
    assert cli.main(["plot", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.tlog" in err and "Traceback" not in err
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("cell", ["0", "-1", "nan"])
def test_a_bad_cell_size_is_exit_2(log, capsys, cell):
    assert cli.main(["plot", str(log), "--cell", cell]) == 2
    assert "--cell" in capsys.readouterr().err


def test_the_mission_in_force_follows_partial_writes_and_read_backs_from_an_item_on():
    """The plot colours a track by the speed the mission in force commands: after a partial
    write (the agent's missions in flight) and a read-back of only the items written, the
    mission in force is the old one with those items replaced."""
    from epsplus_agent.replay_reader import Missions

    m = mav.MAVLink(None, srcSystem=240, srcComponent=191)

    def item(seq, speed=None):
        if speed is None:
            return m.mission_item_int_encode(1, 1, seq, 6, mav.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, seq, seq, -2, 0)
        return m.mission_item_int_encode(1, 1, seq, 2, mav.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, speed, -1, 0, 0, 0, 0, 0)

    def transfer(start, items, missions):
        for msg in [start, *items, m.mission_ack_encode(1, 1, mav.MAV_MISSION_ACCEPTED, 0)]:
            missions.feed(msg)

    missions = Missions()
    transfer(m.mission_count_encode(1, 1, 5, 0), [item(0), item(1, 0.5), item(2), item(3), item(4)], missions)
    missions.feed(m.mission_current_encode(4))
    assert missions.commanded_speed() == 0.5
    transfer(m.mission_write_partial_list_encode(1, 1, 3, 5, 0), [item(3, 1.0), item(4), item(5)], missions)
    assert sorted(missions.active) == [0, 1, 2, 3, 4, 5] and missions.commanded_speed() == 1.0
    transfer(m.mission_count_encode(1, 1, 6, 0), [item(4), item(5)], missions)  # a read-back of 4.. only
    assert sorted(missions.active) == [0, 1, 2, 3, 4, 5] and missions.commanded_speed() == 1.0
    transfer(m.mission_write_partial_list_encode(1, 1, 2, 3, 0), [item(2)], missions)  # item 3 lost: no effect
    assert missions.active[3].command == mav.MAV_CMD_DO_CHANGE_SPEED
