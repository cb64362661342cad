"""Mission files: QGC WPL 110 and QGroundControl .plan, round trips and pymavlink compatibility."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from epsplus_agent.errors import UserError
from epsplus_agent.link import MissionItem, mavlink
from epsplus_agent.missionfile import load_plan, load_wpl, save_plan, save_wpl, write_atomic

REL_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def sub_mission(n: int = 6) -> list[MissionItem]:
    items = [MissionItem(0, 0, 16, x=473977000, y=85455000, z=0.0)]
    for seq in range(1, n):
        if seq == 2:
            items.append(MissionItem(seq, 2, mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=0.35,
                                     param3=-1, param4=math.nan))
        else:
            items.append(MissionItem(seq, REL_INT, 16, x=473977420 + seq * 91, y=85455940 - seq * 37,
                                     z=-2.0 - seq / 4))
    return items


coords = st.tuples(st.integers(-900000000, 900000000), st.integers(-1800000000, 1800000000),
                   st.floats(-500, 0, allow_nan=False).map(lambda v: round(v, 3)))


@settings(max_examples=60, deadline=None)
@given(st.lists(coords, min_size=1, max_size=30))
def test_wpl_round_trip_is_exact_for_integer_coordinates(tmp_path_factory, points):
    path = tmp_path_factory.mktemp("wpl") / "m.waypoints"
    items = [MissionItem(0, 0, 16)] + [MissionItem(i + 1, REL_INT, 16, x=x, y=y, z=z)
                                       for i, (x, y, z) in enumerate(points)]
    save_wpl(path, items)
    back = load_wpl(path)
    assert back == items
    assert all(isinstance(i.x, int) for i in back[1:])


def test_wpl_reads_with_pymavlink_mavwp(tmp_path):
    path = tmp_path / "m.waypoints"
    items = sub_mission()
    save_wpl(path, items)
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == len(items)
    for item, wp in zip(items, loader.wpoints):
        assert (wp.seq, wp.frame, wp.command, wp.autocontinue) == (item.seq, item.frame, item.command,
                                                                    item.autocontinue)
        assert MissionItem.from_msg(wp) == item  # legacy float item equals within float precision


def test_file_written_by_mavwp_loads(tmp_path):
    path = tmp_path / "mavwp.waypoints"
    loader = mavwp.MAVWPLoader()
    for item in sub_mission():
        loader.add(item.to_legacy_msg(mavlink.MAVLink(None), 1, 1))
    loader.save(str(path))
    back = load_wpl(path)
    assert [(i.seq, i.command, i.frame) for i in back] == [(i.seq, i.command, i.frame) for i in sub_mission()]
    assert abs(back[1].x - sub_mission()[1].x) <= 10  # mavwp writes 6 decimals: 0.1 m


def test_plan_round_trip_and_structure(tmp_path):
    path = tmp_path / "m.plan"
    items = sub_mission()
    save_plan(path, items, cruise_speed=0.75, hover_speed=0.3)
    doc = json.loads(path.read_text())
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "epsplus-agent")
    mission = doc["mission"]
    assert (mission["version"], mission["firmwareType"], mission["vehicleType"]) == (2, 3, 12)
    assert mission["cruiseSpeed"] == 0.75 and mission["hoverSpeed"] == 0.3
    assert mission["plannedHomePosition"] == [47.3977, 8.5455, 0.0]
    first = mission["items"][0]
    assert first["type"] == "SimpleItem" and first["doJumpId"] == 1 and first["autoContinue"] is True
    assert first["params"][4:6] == [47.3977511, 8.5455903]
    assert mission["items"][1]["params"][3] is None  # NaN as QGroundControl writes it
    assert load_plan(path) == items


def test_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "m.waypoints"
    save_wpl(path, sub_mission(3))
    before = path.read_text()

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("os.fsync", broken_fsync)
    with pytest.raises(UserError, match="No space left on device"):
        save_wpl(path, sub_mission(8))
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.waypoints"]  # no temporary left behind


def test_write_atomic_replaces(tmp_path):
    write_atomic(tmp_path / "f", "one")
    write_atomic(tmp_path / "f", "two")
    assert (tmp_path / "f").read_text() == "two"


@pytest.mark.parametrize("text, message", [
    ("QGC WPL 100\n", "not a QGC WPL 110 file"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\n", "line 2: expected 12 fields, found 6"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\tlat\t8\t-2\t1\n", "line 2:"),
])
def test_bad_wpl_files(tmp_path, text, message):
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(UserError, match=message) as err:
        load_wpl(path)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("text, message", [
    ("{not json", "not JSON"),
    ('{"fileType": "Plan", "mission": {}}', "not a QGroundControl plan"),
    ('{"fileType": "Fence", "mission": {"items": []}}', "fileType is 'Fence'"),
])
def test_bad_plan_files(tmp_path, text, message):
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(UserError, match=message):
        load_plan(path)


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_wpl(tmp_path / "nope.waypoints")
