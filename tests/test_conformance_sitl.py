"""The emulator against real ArduSub SITL: one pymavlink client does exactly the same steps to each.

:func:`flight_script` boots the vehicle (an upload at once, then waiting for the EKF), uploads a
short mission (home, DO_CHANGE_SPEED, five waypoints in three lanes 3 m apart, 2 m deep), reads
it back (item by item, and every item asked for at once), arms, flies AUTO, replaces the mission
while the vehicle flies to item 4, rewrites items 5..6 with MISSION_WRITE_PARTIAL_LIST while it
flies to item 5, waits for the end, and resets the battery gauge. SITL and the emulator (in a
child process) run side by side at 10x, each with its own client thread; the tests compare what
the two clients saw. Times are the vehicles' own simulated clocks (time_boot_ms), never wall
time. Measured figures are printed (``pytest -s``) and kept in docs/emulator.md.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import pytest
from pymavlink import mavutil

from epsplus_agent.geometry import GeoFrame
from epsplus_agent.world import map_from_text
from sitl_support import HOME, sitl_dir, start_sitl

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(150)]
SPEEDUP = 10.0
DEPTH = 2.0
# Item 0 home, 1 DO_CHANGE_SPEED, then waypoints (north, east) in metres from the start, 2 m deep.
LANES = [(6, 0), (6, 3), (0, 3, 2.0), (0, 6), (6, 6)]  # items 2..6; item 4 holds 2 s
REPLACE_WHILE = 4  # flying to item 4, (0, 3): a new mission whose item 4 is elsewhere, without a hold
REPLACED = [(6, 0), (6, 3), (3, 4.5), (0, 7), (6, 7), (6, 9)]  # items 2..7
PARTIAL_WHILE = 5  # flying to item 5, the replacement's (0, 7): items 5..6 rewritten in place
PARTIAL = {5: (0, 8), 6: (5, 8)}
# Where "Reached command #N" must come: the old item 4 and the old item 5 (the legs in progress).
EXPECTED_REACHED = [(2, (6, 0)), (3, (6, 3)), (4, (0, 3)), (5, (0, 7)), (6, (5, 8)), (7, (6, 9))]
EKF_POS_HORIZ_ABS, EKF_CONST_POS = 0x10, 0x80


# ====================================================================== the client
class Client:
    """pymavlink over TCP; every message kept with the vehicle's simulated time."""

    def __init__(self, conn: str) -> None:
        self.m = mavutil.mavlink_connection(conn, source_system=245, source_component=190,
                                            dialect="ardupilotmega", autoreconnect=False)
        self.mav = self.m.mav
        self.t = 0.0  # simulated seconds: the last time_boot_ms heard
        self.log: list[tuple[float, object]] = []
        self.cursor = 0

    def pump(self) -> None:
        msg = self.m.recv_match(blocking=True, timeout=0.01)
        while msg is not None:
            if msg.get_type() != "BAD_DATA" and msg.get_srcSystem() == 1:
                if hasattr(msg, "time_boot_ms"):
                    self.t = msg.time_boot_ms / 1000.0
                self.log.append((self.t, msg))
            msg = self.m.recv_match(blocking=False)

    def wait(self, pred, sim_s: float, what: str):
        """The next message (after the cursor) matching ``pred`` within ``sim_s`` simulated seconds."""
        t_end, wall_end = self.t + sim_s, time.monotonic() + sim_s / SPEEDUP * 4 + 10
        while True:
            while self.cursor < len(self.log):
                self.cursor += 1
                if pred(self.log[self.cursor - 1][1]):
                    return self.log[self.cursor - 1][1]
            if self.t > t_end or time.monotonic() > wall_end:
                raise TimeoutError(f"no {what} within {sim_s} s (vehicle time {self.t:.1f})")
            self.pump()

    def mark(self) -> int:
        self.cursor = len(self.log)
        return self.cursor

    def command(self, cmd: int, *p: float):
        self.mark()
        self.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 5, f"ack of {cmd}")

    def transfer(self, start_msg, items: dict[int, tuple]) -> list[str]:
        """Send ``start_msg`` (COUNT or WRITE_PARTIAL_LIST), answer requests; the types seen, in order."""
        start = self.mark()
        self.m.mav.send(start_msg)
        ack = None
        while ack is None:
            m = self.wait(lambda m: m.get_type().startswith("MISSION_"), 20, "mission transfer")
            if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
                self.mav.mission_item_int_send(1, 1, m.seq, *items[m.seq])
            elif m.get_type() == "MISSION_ACK":
                ack = m
        received = lambda m: m.get_type() == "STATUSTEXT" and m.text == "Flight plan received"  # noqa: E731
        if not any(received(m) for _t, m in self.log[start:self.cursor]):  # it may come just before the ACK
            self.wait(received, 2, "text")
        return [_kind(m) for _t, m in self.log[start:self.cursor] if _kind(m)]

    def download(self, first: int = 0) -> tuple[list[str], list]:
        """MISSION_REQUEST_LIST, then the items from ``first`` on (the agent's read-back of a
        mission padded up to the vehicle's item number asks for the flown part only)."""
        start = self.mark()
        self.mav.mission_request_list_send(1, 1, 0)
        count = self.wait(lambda m: m.get_type() == "MISSION_COUNT", 5, "MISSION_COUNT").count
        items = []
        for seq in range(first, count):
            self.mav.mission_request_int_send(1, 1, seq, 0)
            items.append(self.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 5, "item"))
        self.mav.mission_ack_send(1, 1, 0, 0)
        return [_kind(m) for _t, m in self.log[start:self.cursor] if _kind(m)], items

    def download_at_once(self) -> list:
        """MISSION_REQUEST_LIST, then every item asked for before any has come (a read-back with
        ``MissionClient(download_window=N)`` keeps N requests out at once: the vehicle must answer
        each on its own)."""
        self.mark()
        self.mav.mission_request_list_send(1, 1, 0)
        count = self.wait(lambda m: m.get_type() == "MISSION_COUNT", 5, "MISSION_COUNT").count
        for seq in range(count):
            self.mav.mission_request_int_send(1, 1, seq, 0)
        items = [self.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, 5, "item")
                 for seq in range(count)]
        self.mav.mission_ack_send(1, 1, 0, 0)
        return items


def _row(i) -> tuple:
    """A read-back item as compared: seq, frame, command, params 1-4, x, y, z to the millimetre."""
    return (i.seq, i.frame, i.command, i.param1, i.param2, i.param3, i.param4, i.x, i.y, round(i.z, 3))


def _kind(m) -> str | None:
    """A transfer message as compared: its type, with the result for an ACK and the seq for items."""
    t = m.get_type()
    if t == "MISSION_ACK":
        return f"ACK {m.type}"
    if t in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM_INT"):
        return f"{t} {m.seq}"
    if t == "MISSION_COUNT":
        return f"COUNT {m.count}"
    if t == "STATUSTEXT" and m.text == "Flight plan received":
        return "TEXT received"
    return None


# ====================================================================== the flight
@dataclass
class Observations:
    early_upload: list[str] = field(default_factory=list)  # answers to uploads in the first seconds
    boot: dict[str, float] = field(default_factory=dict)  # stage -> first simulated time seen
    ekf_flags: list[int] = field(default_factory=list)  # distinct values, in order
    pre_ekf_fixes: list[tuple[int, int]] = field(default_factory=list)  # (lat, lon) before the position was good
    auto_refused: tuple[int, str] = (0, "")
    upload: list[str] = field(default_factory=list)
    download: list[str] = field(default_factory=list)
    readback: list[tuple] = field(default_factory=list)
    readback_from_4: tuple[list[str], list[tuple]] = ([], [])  # a read-back of items 4.. only
    readback_at_once: list[tuple] = field(default_factory=list)  # every item asked for at once
    replace_upload: list[str] = field(default_factory=list)
    partial_upload: list[str] = field(default_factory=list)
    reached: list[tuple[float, int, tuple[float, float]]] = field(default_factory=list)  # "Reached command #N"
    item_reached: list[int] = field(default_factory=list)  # MISSION_ITEM_REACHED seqs
    track: list[tuple[float, float, float]] = field(default_factory=list)  # (t since AUTO, north, east)
    battery: dict[str, int] = field(default_factory=dict)

    def leg_times(self) -> list[float]:
        ends = [t for t, _n, _p in self.reached]
        return [b - a for a, b in zip([0.0] + ends, ends)]


def _item(geo: GeoFrame, start: tuple[float, float], north: float, east: float, hold: float = 0.0) -> tuple:
    lat, lon = geo.to_global(start[0] + north, start[1] + east)
    return (6, 16, 0, 1, hold, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), -DEPTH, 0)


def _mission(geo, start, home, points) -> dict[int, tuple]:
    speed = (2, 178, 0, 1, 1, 0.5, -1, 0, 0, 0, 0.0, 0)  # as the agent sends it (frame 2, throttle -1)
    items = [(0, 16, 0, 1, 0, 0, 0, 0, home[0], home[1], 0.0, 0), speed]
    return dict(enumerate(items + [_item(geo, start, *p) for p in points]))


def _early_upload(c: Client, obs: Observations) -> None:
    """MISSION_COUNT from the first heartbeat on, until the vehicle asks for an item."""
    c.wait(lambda m: m.get_type() == "HEARTBEAT", 30, "HEARTBEAT")
    while True:
        c.mav.mission_count_send(1, 1, 2, 0)
        m = c.wait(lambda m: m.get_type() in ("MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"), 5, "answer")
        obs.early_upload.append(_kind(m))
        if m.get_type() != "MISSION_ACK":
            break
        time.sleep(0.2 / SPEEDUP)
    c.mav.mission_item_int_send(1, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0.0, 0)
    m = c.wait(lambda m: m.get_type() in ("MISSION_ACK", "MISSION_REQUEST"), 5, "answer")
    c.mav.mission_item_int_send(1, 1, 1, 6, 16, 0, 1, 0, 0, 0, 0, 0, 0, -DEPTH, 0)
    c.wait(lambda m: m.get_type() == "MISSION_ACK", 5, "ACK")
    obs.early_upload.append("done")


def _boot(c: Client, obs: Observations) -> None:
    """Until the EKF reports a good horizontal position: what the vehicle says about where it is.

    Every message since this step began counts, each at the vehicle time it came with: under
    load the client lags, and what arrived while it waited for the mode refusal, or the time of
    the newest message instead of this one's, made a stage look late (21.3 s, not 19.2 s)."""
    begin = len(c.log)
    c.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 100000, 0, 0, 0, 0, 0)
    ack = c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 3)
    text = c.wait(lambda m: m.get_type() == "STATUSTEXT" and "Mode" in m.text, 2, "refusal")
    obs.auto_refused = (ack.result, text.text)
    c.cursor = begin
    while True:
        m = c.wait(lambda m: True, 90, "EKF position")
        kind, t = m.get_type(), c.log[c.cursor - 1][0]
        if kind == "EKF_STATUS_REPORT" and (not obs.ekf_flags or obs.ekf_flags[-1] != m.flags):
            obs.ekf_flags.append(m.flags)
            if m.flags & EKF_POS_HORIZ_ABS and not m.flags & EKF_CONST_POS:
                obs.boot.setdefault("ekf_position", t)
        elif kind == "GLOBAL_POSITION_INT":
            obs.pre_ekf_fixes.append((m.lat, m.lon))
            if m.lat != 0:
                obs.boot.setdefault("gps_position", t)
        elif kind in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION", "LOCAL_POSITION_NED"):
            obs.boot.setdefault(kind, t)
        elif kind == "STATUSTEXT" and m.text == "EKF3 IMU0 is using GPS":
            obs.boot.setdefault("using_gps", t)
        if {"ekf_position", "using_gps", "LOCAL_POSITION_NED"} <= set(obs.boot):
            return


def flight_script(conn: str) -> Observations:
    """The same steps against any vehicle on ``conn``; what the client saw."""
    c, obs = Client(conn), Observations()
    _early_upload(c, obs)
    _boot(c, obs)
    gp = c.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 5, "GLOBAL_POSITION_INT")
    lp = c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 5, "LOCAL_POSITION_NED")
    geo, start, home = GeoFrame(gp.lat / 1e7, gp.lon / 1e7), (0.0, 0.0), (gp.lat, gp.lon)
    origin = (lp.x, lp.y)
    mission = _mission(geo, start, home, LANES)
    obs.upload = c.transfer(c.mav.mission_count_encode(1, 1, len(mission), 0), mission)
    obs.download, items = c.download()
    obs.readback = [_row(i) for i in items[1:]]
    kinds, items = c.download(first=4)
    obs.readback_from_4 = (kinds, [(i.seq, i.frame, i.command, i.x, i.y, round(i.z, 3)) for i in items])
    obs.readback_at_once = [_row(i) for i in c.download_at_once()[1:]]
    c.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    auto_index = len(c.log)
    c.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 3)
    t_auto = c.t

    def flying_to(n: int):
        c.wait(lambda m: m.get_type() == "STATUSTEXT" and m.text == f"Mission: {n} WP", 120, f"item {n}")

    flying_to(REPLACE_WHILE)
    _run(c, 2.0)
    new = _mission(geo, start, home, REPLACED)
    obs.replace_upload = c.transfer(c.mav.mission_count_encode(1, 1, len(new), 0), new)
    flying_to(PARTIAL_WHILE)
    _run(c, 1.0)
    part = {seq: _item(geo, start, *PARTIAL[seq]) for seq in PARTIAL}
    first, last = min(PARTIAL), max(PARTIAL)
    obs.partial_upload = c.transfer(c.mav.mission_write_partial_list_encode(1, 1, first, last, 0), part)
    c.wait(lambda m: m.get_type() == "MISSION_CURRENT" and m.mission_state == 5, 150, "mission complete")
    _run(c, 1.0)
    before = c.wait(lambda m: m.get_type() == "BATTERY_STATUS", 2, "BATTERY_STATUS")
    c.command(mavutil.mavlink.MAV_CMD_BATTERY_RESET, 1, 37)
    c.mark()
    after = c.wait(lambda m: m.get_type() == "BATTERY_STATUS", 2, "BATTERY_STATUS")
    obs.battery = {"before": before.battery_remaining, "after": after.battery_remaining,
                   "consumed_after": after.current_consumed}
    _collect_flight(obs, c.log[auto_index:], t_auto, origin)
    c.m.close()
    return obs


def _run(c: Client, sim_s: float) -> None:
    t_end = c.t + sim_s
    while c.t < t_end:
        c.pump()


def _collect_flight(obs: Observations, log, t_auto: float, origin: tuple[float, float]) -> None:
    here = origin
    for t, m in log:
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            here = (m.x, m.y)
            obs.track.append((t - t_auto, m.x - origin[0], m.y - origin[1]))
        elif kind == "STATUSTEXT" and m.text.startswith("Reached command #"):
            obs.reached.append((t - t_auto, int(m.text.split("#")[1]), (here[0] - origin[0], here[1] - origin[1])))
        elif kind == "MISSION_ITEM_REACHED":
            obs.item_reached.append(m.seq)


# ====================================================================== comparisons
def track_rms(a: list[tuple[float, float, float]], b: list[tuple[float, float, float]], step: float = 0.5) -> float:
    """RMS horizontal distance between two tracks, resampled (linear) at common times."""
    t_end = min(a[-1][0], b[-1][0])
    ts = [i * step for i in range(int(t_end / step) + 1)]
    pa, pb = _resample(a, ts), _resample(b, ts)
    return math.sqrt(sum(math.dist(p, q) ** 2 for p, q in zip(pa, pb)) / len(ts))


def _resample(track, ts):
    out, j = [], 0
    for t in ts:
        while j + 1 < len(track) - 1 and track[j + 1][0] < t:
            j += 1
        (t0, n0, e0), (t1, n1, e1) = track[j], track[min(j + 1, len(track) - 1)]
        k = 0.0 if t1 <= t0 else min(max((t - t0) / (t1 - t0), 0.0), 1.0)
        out.append((n0 + k * (n1 - n0), e0 + k * (e1 - e0)))
    return out


def _emulator_config():
    from sim import EmulatorConfig

    world = map_from_text("\n".join(["." * 41] * 41), dock=(20, 20))  # open water, 1 m cells
    return EmulatorConfig(world=world, home_lat=HOME[0], home_lon=HOME[1], speedup=SPEEDUP)


@pytest.fixture(scope="module")
def flights(tmp_path_factory) -> dict[str, Observations]:
    if sitl_dir() is None:
        pytest.skip("no ArduSub SITL here: shared/ardusub-sitl is missing (set EPSPLUS_SITL_DIR)")
    from sim.process import EmulatorProcess

    sitl = start_sitl(tmp_path_factory.mktemp("conformance"), SPEEDUP)
    emu = EmulatorProcess(_emulator_config())
    try:
        [endpoint] = emu.start(["tcp:127.0.0.1:0"])
        with ThreadPoolExecutor(2) as pool:
            runs = {"sitl": pool.submit(flight_script, sitl.conn), "emulator": pool.submit(flight_script, endpoint)}
            return {k: f.result() for k, f in runs.items()}
    finally:
        emu.stop()
        sitl.stop()


# ====================================================================== the tests
def _report(name: str, value) -> None:
    print(f"[conformance] {name}: {value}")


def test_early_upload_gets_no_space_then_is_accepted(flights):
    for who, obs in flights.items():
        _report(f"{who} early upload answers", obs.early_upload[:3] + ["..."] + obs.early_upload[-3:])
        assert obs.early_upload[0] == "ACK 4" and obs.early_upload[-2:] == ["MISSION_REQUEST 0", "done"], who
    assert set(flights["sitl"].early_upload[:-2]) == set(flights["emulator"].early_upload[:-2]) == {"ACK 4"}


def test_boot_timeline_and_pre_ekf_positions(flights):
    sitl, emu = flights["sitl"], flights["emulator"]
    _report("boot sitl", sitl.boot)
    _report("boot emulator", emu.boot)
    _report("EKF flags sitl / emulator", (sitl.ekf_flags, emu.ekf_flags))
    assert emu.ekf_flags[-2:] == sitl.ekf_flags[-2:] == [0xA7, 0x33F]
    assert emu.auto_refused == sitl.auto_refused == (4, "Mode change failed: AUTO requires position")
    for who, obs in flights.items():
        assert obs.pre_ekf_fixes[0] == (0, 0), who  # GLOBAL_POSITION_INT before a fix: lat 0, lon 0
        assert obs.pre_ekf_fixes[-1] != (0, 0), who
        assert obs.boot["gps_position"] < obs.boot["GPS_GLOBAL_ORIGIN"] < obs.boot["LOCAL_POSITION_NED"], who
    for stage in ("gps_position", "GPS_GLOBAL_ORIGIN", "using_gps", "ekf_position"):
        assert emu.boot[stage] == pytest.approx(sitl.boot[stage], abs=1.5), stage


def test_mission_transfers_look_alike(flights):
    sitl, emu = flights["sitl"], flights["emulator"]
    _report("upload sitl", sitl.upload)
    _report("download sitl", sitl.download)
    _report("partial sitl", sitl.partial_upload)
    assert emu.upload == sitl.upload
    assert emu.download == sitl.download
    assert emu.replace_upload == sitl.replace_upload
    assert emu.partial_upload == sitl.partial_upload == ["MISSION_REQUEST 5", "MISSION_REQUEST 6", "ACK 0",
                                                          "TEXT received"]


def test_a_read_back_may_start_at_any_item(flights):
    for who, obs in flights.items():
        kinds, items = obs.readback_from_4
        assert kinds == ["COUNT 7", "MISSION_ITEM_INT 4", "MISSION_ITEM_INT 5", "MISSION_ITEM_INT 6"], who
        assert items == [(r[0], r[1], r[2], r[7], r[8], r[9]) for r in obs.readback[3:]], who


def test_a_read_back_may_ask_for_every_item_at_once(flights):
    """ArduSub answers each MISSION_REQUEST_INT on its own, so the agent's read-back asks for
    the next few items before the first has come; the emulator must do the same."""
    for who, obs in flights.items():
        assert obs.readback_at_once == obs.readback and len(obs.readback) == 6, who


def test_read_back_is_normalised_alike(flights):
    sitl, emu = flights["sitl"], flights["emulator"]
    _report("read-back sitl", sitl.readback[:2])
    speed = sitl.readback[0]
    assert speed[1:3] == (0, 178) and speed[7:] == (0, 0, 0.0)  # frame 0, x = y = z = 0
    assert {item[1] for item in sitl.readback[1:]} == {3}  # frame 6 reads back 3
    for s, e in zip(sitl.readback, emu.readback, strict=True):
        assert s[:7] == e[:7] and s[9] == e[9]
        assert abs(s[7] - e[7]) <= 1 and abs(s[8] - e[8]) <= 1  # lat/lon from each vehicle's own fix


def test_waypoints_are_reached_in_the_same_order_and_places(flights):
    for who, obs in flights.items():
        _report(f"{who} reached", [(round(t, 1), n, (round(p[0], 2), round(p[1], 2))) for t, n, p in obs.reached])
        assert [n for _t, n, _p in obs.reached] == [n for n, _p in EXPECTED_REACHED], who
        for (_t, n, where), (_n, target) in zip(obs.reached, EXPECTED_REACHED):
            assert math.dist(where, target) < 0.3, (who, n, where)  # keep-the-leg: the old items 4 and 5
    assert flights["emulator"].item_reached == flights["sitl"].item_reached


def test_tracks_and_leg_times_agree(flights):
    sitl, emu = flights["sitl"], flights["emulator"]
    rms = track_rms(sitl.track, emu.track)
    ratios = [e / s for s, e in zip(sitl.leg_times(), emu.leg_times())]
    _report("track RMS (m)", round(rms, 3))
    _report("leg times sitl (s)", [round(t, 2) for t in sitl.leg_times()])
    _report("leg times emulator (s)", [round(t, 2) for t in emu.leg_times()])
    _report("leg time ratio emulator/sitl", [round(r, 3) for r in ratios])
    assert rms <= 0.5
    assert all(0.8 <= r <= 1.2 for r in ratios)


def test_battery_reset_sets_the_gauge(flights):
    for who, obs in flights.items():
        _report(f"{who} battery", obs.battery)
        assert obs.battery["after"] in (36, 37) and obs.battery["before"] > 37, who
        assert obs.battery["consumed_after"] == pytest.approx(0.63 * 3300, abs=3), who
