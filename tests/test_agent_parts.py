"""The agent's parts alone: takeover decisions on made-up missions, commits from made-up tracks,
perception before and after the EKF, the dock on a scripted vehicle in simulated time."""
from __future__ import annotations

import asyncio

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from epsplus_agent import lockstep
from epsplus_agent.battery import EnergyEstimator
from epsplus_agent.dock import Dock
from epsplus_agent.events import EventLog
from epsplus_agent.gauge import Gauge
from epsplus_agent.geometry import GeoFrame, GridFrame
from epsplus_agent.holds import hold_mission
from epsplus_agent.legs import Legs, Progress
from epsplus_agent.mission import MissionSpec, VehicleOptions, Waypoint, build_mission, written_over
from epsplus_agent.options import AgentOptions, RunStats
from epsplus_agent.perception import Perception
from epsplus_agent.planner.energy import EnergyModel
from epsplus_agent.planner.epsplus import EpsilonStarPlus, PlannerConfig, Step
from epsplus_agent.takeover import InFlight
from epsplus_agent.telemetry import Pose

FRAME = GridFrame((9, 0), 1.0)   # a 10 x 10 grid, dock bottom-left
OPTS = AgentOptions()
SPEC = MissionSpec(FRAME, GeoFrame(-35.0, 149.0), VehicleOptions())


LANE = [(8, 0), (7, 0), (6, 0), (5, 0), (5, 1), (5, 2), (5, 3), (6, 3), (7, 3), (8, 3), (9, 3)]


def lane_mission():
    """Up column 0 to row 5, across to column 3, down to row 9: waypoints at items 2, 3, 4, each
    standing for its planned step (steps numbered from 1, the first after the dock)."""
    ends = [(5, 0), (5, 3), (9, 3)]  # the ends of its straight runs: what a mission keeps of a leg
    leg = [Waypoint(c, "coverage", step=1 + LANE.index(c)) for c in ends]
    return build_mission(SPEC, leg, [Waypoint((9, 0), "retreat", True)], first_seq=2)


def in_flight(mission, seq, north, east, leg_cells, speed=0.5):
    leg = [Step(c, "coverage", 50.0, True) for c in leg_cells]
    first = 1 + LANE.index(leg_cells[0])  # the leg's first step, numbered as the mission's
    return InFlight(mission, seq, Pose(10.0, north, east, 2.0, speed), (9, 0), leg, FRAME,
                    np.zeros((10, 10), dtype=bool), OPTS, VehicleOptions(), 1.0, 1.0, first)


def test_a_hold_never_waits_at_the_waypoint_the_vehicle_has_loaded():
    m = lane_mission()
    assert [m.waypoints[q].cell for q in sorted(m.waypoints)][:3] == [(5, 0), (5, 3), (9, 3)]
    # flying to item 2 (loaded), 3.9 m short of it: the first wait goes on item 3, moved back to item 2's
    # cell (the vehicle stops where its leg ends), the second on item 4
    flight = in_flight(m, 2, 0.1, 0.0, [(8, 0), (7, 0), (6, 0), (5, 0), (5, 1), (5, 2), (5, 3)], speed=0.5)
    held, why = hold_mission(flight, SPEC)
    assert why == ""
    waits = {q: wp.hold_s for q, wp in held.waypoints.items() if wp.hold_s}
    assert sorted(waits) == [3, 4] and 2 not in waits
    assert held.waypoints[3].cell in {(5, 0), (5, 1), (5, 2)}  # on the segment after the loaded waypoint
    assert all(w == int(w) for w in waits.values())  # whole seconds: what ArduPilot keeps


def test_a_join_needs_the_same_way_up_to_the_loaded_waypoint_and_beyond_if_it_is_near():
    m = lane_mission()
    old = [Step(c, "coverage", 50.0, True) for c in [(8, 0), (7, 0), (6, 0), (5, 0), (5, 1), (5, 2), (5, 3), (6, 3)]]
    same = old + [Step((7, 3), "coverage", 40.0, True)]
    turned = old[:5] + [Step((4, 1), "coverage", 40.0, True)]   # leaves the old way after item 2's cell
    early = old[:2] + [Step((7, 1), "coverage", 40.0, True)]    # ... before it
    far = in_flight(m, 2, 0.0, 0.0, [s.cell for s in old])      # 4 m from item 2: an upload lands first
    join = far.join(old, same)
    assert join is not None and (join.seq, same[join.index].cell) == (2, (5, 0))
    assert far.join(old, turned) is not None  # it flies the loaded leg to its end, then the new way
    assert far.join(old, early) is None       # it would fly on to item 2 whatever the plan says
    near = in_flight(m, 2, 3.5, 0.0, [s.cell for s in old[3:]])  # 0.5 m short: it may load item 3 first
    assert near.join(old[3:], same[3:]) is not None and near.join(old[3:], turned[3:]) is None


def test_the_waypoints_locked_in_are_those_the_vehicle_can_reach_while_an_upload_goes_on():
    """Uploads of 1 s at 0.5 m/s: a vehicle 1 m short of its loaded waypoint cannot load the next
    one before the mission lands, so a plan may turn right after it; one flying faster than it
    was told (a current behind it) may, and the plan must keep the next waypoint too. (With
    half as much again of the slowest upload, and half a metre on top, three or four steps were
    locked in at a time and random-64's planner decided on readings that many steps old.)"""
    m = lane_mission()
    old = [Step(c, "coverage", 50.0, True) for c in [(8, 0), (7, 0), (6, 0), (5, 0), (5, 1), (5, 2), (5, 3), (6, 3)]]
    turned = old[:5] + [Step((4, 1), "coverage", 40.0, True)]   # leaves the old way after item 2's cell
    cells = [s.cell for s in old[2:]]
    assert in_flight(m, 2, 3.0, 0.0, cells, speed=0.5).join(old[2:], turned[2:]) is not None
    assert in_flight(m, 2, 3.0, 0.0, cells, speed=0.9).join(old[2:], turned[2:]) is None


def test_commits_follow_the_track_in_order_and_a_skipped_cell_goes_back():
    planner = EpsilonStarPlus(PlannerConfig(shape=(10, 10), dock=(9, 0), energy=EnergyModel(200.0, 1.0, 0.5)))
    planner.observe({(r, c) for r in range(10) for c in range(10)}, set())
    stats, events = RunStats(), EventLog(None)
    senses = Perception(FRAME, (10, 10), OPTS, stats, planner.observe)
    legs = Legs(planner, FRAME, OPTS, senses, stats, events)

    def fly(points):
        for n, e in points:
            stats.coverage_m += 0.5
            senses.track_cells.add(n, e)
            senses.track.append((n, e, stats.odometer_m))

    fly([(0.0, 0.0)])                             # on the dock
    steps, states = legs.plan()                   # (the dock's own step is committed at once)
    legs.replace(steps, states)
    assert [s.cell for s in steps[:3]] == [(8, 0), (7, 0), (6, 0)]
    assert not legs.commit_reached()              # nothing passed yet
    fly([(0.5, 0.0), (1.0, 0.0)])                 # into (8, 0) only
    assert legs.commit_reached() and [s.cell for s in legs.flown[2:]] == [(8, 0)]
    fly([(1.5, 0.6), (2.5, 0.6), (3.0, 0.0)])    # round (7, 0) through (7, 1), then into (6, 0)
    assert legs.commit_reached()
    assert [s.cell for s in legs.flown[2:]] == [(8, 0), (7, 0), (6, 0)]
    assert (7, 0) in legs.missed and legs.planner.states[7, 0] != legs.planner.states[6, 0]  # handed back
    assert legs.stats.missed == 1


def _status(pct: int):
    return mavlink.MAVLink_battery_status_message(0, 0, 1, 2500, [16000] + [65535] * 9, 100, -1, -1, pct)


def test_positions_before_the_ekf_are_not_positions():
    stats = RunStats()
    senses = Perception(FRAME, (10, 10), OPTS, stats, lambda f, o: False)
    senses.on_message(mavlink.MAVLink_local_position_ned_message(1000, 7e6, 3e6, 0, 0, 0, 0))  # pre-EKF garbage
    assert senses.pose is None and senses.telemetry.dock_ned is None
    for msg in [mavlink.MAVLink_gps_global_origin_message(-350000000, 1490000000, 0, 0)] + \
               [mavlink.MAVLink_ekf_status_report_message(0x33F, 0, 0, 0, 0, 0, 0)] * 3:
        senses.on_message(msg)
    senses.on_message(mavlink.MAVLink_local_position_ned_message(2000, 1.0, 2.0, 0, 0, 0, 0))
    assert senses.readiness.ready and senses.telemetry.dock_ned == (1.0, 2.0) and senses.pose.north == 0.0


class _ScriptedLink:
    """A vehicle that accepts BATTERY_RESET and then reports a full battery, once a second."""

    def __init__(self, senses: Perception) -> None:
        self.senses, self.commands = senses, []

    async def command_long(self, command, *params):
        self.commands.append((command, params))
        asyncio.get_running_loop().create_task(self._full_after_reset())
        return mavlink.MAV_RESULT_ACCEPTED

    async def _full_after_reset(self):
        for t in range(5):
            await asyncio.sleep(1.0)
            self.senses.on_message(_status(100))
            self.senses.on_message(mavlink.MAVLink_local_position_ned_message(100_000 + 1000 * t, 0, 0, 0, 0, 0, 0))


def test_without_a_charger_the_dock_resets_the_gauge_and_waits_for_three_full_readings():
    async def main():
        stats, events = RunStats(), EventLog(None)
        senses = Perception(FRAME, (10, 10), AgentOptions(charge="battery_reset"), stats, lambda f, o: False)
        gauge = Gauge(EnergyEstimator(EnergyModel(100.0, 1.0, 0.5)), stats, events)
        senses.on_battery = gauge.on_reading
        senses.readiness.ready = True
        for t, pct in enumerate((80, 79, 79)):  # docked at 79 %, at rest
            senses.on_message(mavlink.MAVLink_local_position_ned_message(90_000 + 1000 * t, 0, 0, 0, 0, 0, 0))
            senses.on_message(_status(pct))
        link = _ScriptedLink(senses)
        seen = []
        events.listeners.append(lambda e: seen.append(e["event"]))
        t0 = asyncio.get_running_loop().time()
        await Dock(link, AgentOptions(charge="battery_reset"), senses, gauge, events).charge(trip=1)
        return link.commands, seen, asyncio.get_running_loop().time() - t0

    commands, seen, took = lockstep.run(main())
    assert commands == [(mavlink.MAV_CMD_BATTERY_RESET, (1, 100))]
    assert seen == ["docked", "charge"] and 2.9 <= took <= 3.6  # three readings of 100 % after the reset


def test_a_vehicle_still_flying_to_the_corner_is_judged_on_its_way_round_it():
    """Committed at the corner (5, 0) half a cell before its centre, the vehicle still flies to
    that waypoint (item 2), then along row 5. The straight line from where it is to item 3
    passes 0.13 m from the wall at (6, 1): that is not its way, and no reason to stop it."""
    m = lane_mission()
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[6, 1] = True
    north, east = 3.55, 0.0
    assert FRAME.local_to_grid(north, east) == (0.5, 5.95)
    leg = [Step(c, "coverage", 50.0, True) for c in LANE[4:7]]

    def flight(seq):
        return InFlight(m, seq, Pose(10.0, north, east, 2.0, 0.4), (5, 0), leg, FRAME, blocked, OPTS,
                        VehicleOptions(), 1.0, 1.0, 1 + LANE.index((5, 1)))

    assert flight(2).clear_from_here((5, 3))      # via (5, 0): 0.5 m from the wall all the way
    assert not flight(3).clear_from_here((5, 3))  # already past item 2: straight from here it grazes it
    blocked[5, 2] = True                          # a new obstacle on the way along row 5
    assert not flight(2).clear_from_here((5, 3))


def test_cells_seen_after_a_leg_was_planned_are_not_forgotten_when_its_steps_are_committed():
    planner = EpsilonStarPlus(PlannerConfig(shape=(10, 10), dock=(9, 0), energy=EnergyModel(200.0, 1.0, 0.5)))
    planner.observe({(r, c) for r in range(6, 10) for c in range(10)}, set())
    stats, events = RunStats(), EventLog(None)
    senses = Perception(FRAME, (10, 10), OPTS, stats, lambda free, obstacles: legs.planner.observe(free, obstacles))
    legs = Legs(planner, FRAME, OPTS, senses, stats, events)
    senses.track_cells.add(0.0, 0.0)
    senses.track.append((0.0, 0.0, 0.0))
    legs.replace(*legs.plan())
    first = legs.steps[0].cell
    # seen by the committed state after the leg was planned (and already handed to the planner
    # copies of the next leg: nothing is pending)
    senses.observe({(5, c) for c in range(10)}, {(4, 4)})
    n, e = FRAME.cell_to_local(first)
    stats.coverage_m += 1.0
    senses.track_cells.add(n, e)
    senses.track.append((n, e, stats.odometer_m))
    assert legs.commit_reached() and legs.planner.position == first
    assert all(legs.planner.known_free((5, c)) for c in range(10))
    assert legs.planner.states[4, 4] == 2  # O: the obstacle too


def test_a_join_keeps_the_detour_point_the_vehicle_flies_to_if_the_plan_goes_on_the_same_way():
    """Items: 2 = (5, 0), 3 = a detour point (4, 2) standing for no step, 4 = (5, 3). Flying to
    item 3, the vehicle goes there whatever it is sent; a plan that still goes on to (5, 3) is
    joined at item 3 with the detour point kept, one that turns away first is not."""
    leg_wps = [Waypoint((5, 0), "coverage", step=4), Waypoint((4, 2), "coverage"),
               Waypoint((5, 3), "coverage", step=7), Waypoint((9, 3), "coverage", step=11)]
    m = build_mission(SPEC, leg_wps, [Waypoint((9, 0), "retreat", True)], first_seq=2)
    assert [m.waypoints[q].cell for q in sorted(m.waypoints)][:3] == [(5, 0), (4, 2), (5, 3)]
    old = [Step(c, "coverage", 50.0, True) for c in LANE[4:]]       # (5, 1) ... (9, 3): steps 5 ...
    north, east = FRAME.cell_to_local((5, 1))
    flight = InFlight(m, 3, Pose(10.0, north, east, 2.0, 0.5), (5, 0), old, FRAME, np.zeros((10, 10), dtype=bool),
                      OPTS, VehicleOptions(), 1.0, 1.0, 5)
    join = flight.join(old, old + [Step((8, 4), "coverage", 40.0, True)])
    assert join is not None and (join.seq, join.lead_in, old[join.index].cell) == (3, (4, 2), (5, 3))
    assert flight.join(old, old[:1] + [Step((6, 1), "coverage", 40.0, True)]) is None


def test_a_new_mission_is_written_over_the_one_the_vehicle_holds_only_where_it_differs():
    """In flight to item 3 of the lane mission, a new plan turns right at (5, 3) instead of going
    down: the vehicle keeps items 0-2 (it is past them), gets the changed items only, and where
    the new mission is shorter the old items after its end become speed items (nothing to fly
    after the dock)."""
    held = lane_mission()  # 0 home, 1 speed, 2 (5, 0), 3 (5, 3), 4 (9, 3), 5 speed, 6 (9, 0) the tail
    new = build_mission(SPEC, [Waypoint((5, 3), "coverage", step=7), Waypoint((5, 5), "coverage", step=9)],
                        [Waypoint((9, 5), "retreat", True), Waypoint((9, 0), "retreat", True)], first_seq=3)
    over = written_over(held, new, SPEC)
    assert over is not None
    holds, first, last = over
    assert holds.items[:3] == held.items[:3] and holds.items[3:] == new.items[3:]
    assert len(holds.items) == len(held.items) + 1  # one appended: as much as ArduPilot allows
    assert holds.waypoints == new.waypoints
    # item 3 (the waypoint flown to) and 5 (the speed item before the way home) are the same
    assert (first, last) == (4, len(holds.items) - 1) and holds.items[5] == held.items[5]
    vehicle = held.items + [None]  # what the vehicle holds after the partial write
    vehicle[first:last + 1] = holds.items[first:last + 1]
    assert vehicle == holds.items
    shorter = build_mission(SPEC, [Waypoint((5, 3), "coverage", step=7)], [Waypoint((9, 3), "retreat", True)],
                            first_seq=3)
    holds, first, last = written_over(held, shorter, SPEC)
    assert [i.command for i in holds.items[len(shorter.items):]] == [mavlink.MAV_CMD_DO_CHANGE_SPEED] * \
        (len(held.items) - len(shorter.items))
    longer = build_mission(SPEC, [Waypoint((5, 3), "coverage", step=7), Waypoint((5, 5), "coverage", step=9),
                                  Waypoint((3, 5), "coverage", step=11)],
                           [Waypoint((9, 5), "retreat", True), Waypoint((9, 0), "retreat", True)], first_seq=3)
    assert len(longer.items) > len(held.items) + 1 and written_over(held, longer, SPEC) is None


def test_the_waypoint_a_vehicle_flies_to_is_known_when_its_item_is_padding_of_the_new_mission():
    """A join that landed while the vehicle flew to the committed cell's waypoint (item 2) starts
    the new mission at item 3: item 2 is padding there. The vehicle still flies to item 2's old
    waypoint, then to item 3: item 3 is what it flies to, not "unknown" (which made the next plan
    start from the committed cell and turn before the waypoint it had loaded: a hold)."""
    leg = [Waypoint(c, "coverage", step=1 + LANE.index(c)) for c in [(5, 3), (9, 3)]]
    joined = build_mission(SPEC, leg, [Waypoint((9, 0), "retreat", True)], first_seq=3)
    assert 2 not in joined.waypoints and joined.waypoints[3].cell == (5, 3)
    north, east = FRAME.cell_to_local((5, 0))
    flight = InFlight(joined, 2, Pose(10.0, north + 0.3, east, 2.0, 0.5), (5, 0),
                      [Step(c, "coverage", 50.0, True) for c in LANE[4:]], FRAME, np.zeros((10, 10), dtype=bool),
                      OPTS, VehicleOptions(), 1.0, 1.0, 5)
    assert flight.flying_to() == 3
    assert in_flight(lane_mission(), 3, 5.0, 0.0, LANE[4:]).flying_to() == 3  # the current item itself


def test_a_hold_never_sends_the_vehicle_along_its_way_home():
    """Flying to the leg's last waypoint (2, 3), the next waypoints are the way home. A wait there
    would take the vehicle towards the dock and back again: the wait goes where its leg ends,
    or, if the way on from there is not clear, the vehicle is stopped (GUIDED) instead."""
    leg = [Waypoint(c, "coverage", step=i + 1) for i, c in enumerate([(5, 0), (5, 3), (2, 3)])]
    tail = [Waypoint(c, "retreat", True) for c in [(2, 7), (9, 7), (9, 0)]]
    m = build_mission(SPEC, leg, tail, first_seq=2)
    seqs = sorted(m.waypoints)
    assert [m.waypoints[q].cell for q in seqs] == [(5, 0), (5, 3), (2, 3), (2, 7), (9, 7), (9, 0)]
    north, east = FRAME.cell_to_local((3, 3))
    blocked = np.zeros((10, 10), dtype=bool)

    def flight():
        return InFlight(m, seqs[2], Pose(10.0, north, east, 2.0, 0.5), (5, 3), [Step((2, 3), "coverage", 50.0, True)],
                        FRAME, blocked, OPTS, VehicleOptions(), 1.0, 1.0, 3)

    held, why = hold_mission(flight(), SPEC)
    assert why == ""
    waits = sorted(q for q, wp in held.waypoints.items() if wp.hold_s)
    assert waits == seqs[3:5] and held.waypoints[seqs[3]].cell == (2, 3)  # it waits where its leg ends
    blocked[5:7, 5] = True  # the straight way on from (2, 3) to (9, 7) is no longer clear
    held, why = hold_mission(flight(), SPEC)
    assert held is None and why == "the first wait ahead would be on the way home"


def test_a_hold_on_a_long_transit_waits_where_the_upload_s_reach_runs_out_or_stops():
    """The next waypoint is 9 m on with no planned cell on the way (a transit). Waiting there
    would fly the vehicle 9 m on and 9 m back: the wait goes where the reach runs out, or, if the
    way on from there is not clear, the vehicle is stopped (GUIDED) instead."""
    leg = [Waypoint((5, 0), "coverage", step=1), Waypoint((5, 9), "coverage", step=2)]
    m = build_mission(SPEC, leg, [Waypoint(c, "retreat", True) for c in [(9, 9), (9, 0)]], first_seq=2)
    seqs = sorted(m.waypoints)
    north, east = FRAME.cell_to_local((6, 0))
    blocked = np.zeros((10, 10), dtype=bool)

    def flight():
        return InFlight(m, seqs[0], Pose(10.0, north, east, 2.0, 0.5), (6, 0),
                        [Step((5, 0), "coverage", 50.0, True), Step((5, 9), "coverage", 40.0, True)],
                        FRAME, blocked, OPTS, VehicleOptions(), 1.0, 1.0, 1)

    held, why = hold_mission(flight(), SPEC)
    assert why == "" and held.waypoints[seqs[1]].hold_s and held.waypoints[seqs[1]].cell in {(5, 0), (5, 1), (5, 2)}
    blocked[6:9, 3:6] = True  # from there the way on to (9, 9) is no longer clear
    held, why = hold_mission(flight(), SPEC)
    assert held is None and why == "the first wait ahead is far down a long leg"


def test_committed_steps_pay_for_their_turns_in_the_agents_energy_account():
    """The model energy the agent counts (what the battery is compared with to learn the cost
    ratio) is the planner's own: metres, and a turn wherever the committed way changes direction."""
    model = EnergyModel(200.0, 1.0, 0.5, per_turn=0.5)
    planner = EpsilonStarPlus(PlannerConfig(shape=(10, 10), dock=(9, 0), energy=model))
    planner.observe({(r, c) for r in range(10) for c in range(10)}, set())
    stats, events = RunStats(), EventLog(None)
    senses = Perception(FRAME, (10, 10), OPTS, stats, planner.observe)
    legs = Legs(planner, FRAME, OPTS, senses, stats, events)
    senses.track_cells.add(0.0, 0.0)
    senses.track.append((0.0, 0.0, 0.0))
    legs.replace(*legs.plan())
    cells = [s.cell for s in legs.steps[:30]]
    for cell in cells:  # the vehicle flies the first thirty planned cells (a spiral's three sides)
        n, e = FRAME.cell_to_local(cell)
        stats.coverage_m += 1.0
        senses.track_cells.add(n, e)
        senses.track.append((n, e, stats.odometer_m))
    assert legs.commit_reached() and legs.planner.position == cells[-1]
    moves = [np.subtract(b, a) for a, b in zip([(9, 0)] + cells, cells) if a != b]
    ways = [m / np.hypot(*m) for m in moves]
    turns = sum(not np.allclose(v, w) for v, w in zip([(-1, 0)] + ways, ways))  # setting off facing north
    assert turns >= 3 and stats.turns == turns and abs(stats.turn_energy - 0.5 * turns) < 1e-9
    metres = sum(np.hypot(*m) for m in moves)
    assert abs(stats.energy_model_used - (metres + 0.5 * turns)) < 1e-9
    assert abs(legs.planner.energy_left - (200.0 - stats.energy_model_used)) < 1e-9


def test_a_vehicle_on_its_way_home_flies_on_rather_than_back_to_the_cell_it_left():
    """Committed at (2, 7), the vehicle flies home by (6, 4) and is 60 % of the way there when a
    new way home is planned, straight from (2, 7). Flying on is 7 m; back to (2, 7) and the new
    way is 12.9 m: it flies on, unless the old way is no longer clear or the new plan covers."""
    def flight(old_cells, new, t, blocked=None):
        leg = [Step(c, "retreat", 40.0, False) for c in old_cells]
        m = build_mission(SPEC, [Waypoint(c, "retreat", step=1 + i) for i, c in enumerate(old_cells)], [],
                          first_seq=2)
        a, b = np.array(FRAME.cell_to_local((2, 7))), np.array(FRAME.cell_to_local(old_cells[0]))
        north, east = a + t * (b - a)
        grid = np.zeros((10, 10), dtype=bool) if blocked is None else blocked
        return InFlight(m, 2, Pose(10.0, float(north), float(east), 2.0, 0.6), (2, 7), leg, FRAME, grid, OPTS,
                        VehicleOptions(), 1.0, 1.0, 1).keeps_way_home(new)

    home = [Step((9, 0), "retreat", 30.0, False)]
    assert flight([(6, 4), (9, 0)], home, 0.6)
    wall = np.zeros((10, 10), dtype=bool)
    wall[7:9, 2:4] = True  # seen across the old way on from (6, 4)
    assert not flight([(6, 4), (9, 0)], home, 0.6, wall)
    assert not flight([(6, 4), (9, 0)], [Step((3, 6), "coverage", 35.0, True)] + home, 0.6)
    # just off the committed cell, on a way home round by (2, 1): back and the new way is shorter
    assert not flight([(2, 1), (9, 0)], home, 0.2)


def test_a_long_transit_is_progress_while_the_vehicle_closes_in_on_the_next_cell():
    """A step 40 cells away takes longer than the stall timeout to fly; the vehicle is not stalled
    while it comes nearer, and is once it stops coming nearer (it has drifted off the plan)."""
    progress = Progress(0.0, by_m=1.0)
    for t in range(0, 200, 2):  # 0.5 m/s towards a cell 110 m away
        progress.closer(float(t), 110.0 - 0.5 * t)
    assert progress.stalled_for(200.0) <= 4.0  # a metre nearer every 2 s
    for t in range(200, 400, 2):  # then it circles 10 m off and comes no nearer
        progress.closer(float(t), 10.0 + (t % 7) * 0.1)
    assert progress.stalled_for(400.0) > 120.0
    progress.made(400.0)  # a committed step is progress whatever the distance
    progress.closer(401.0, 50.0)
    assert progress.stalled_for(402.0) <= 2.0
