"""Several goals in one one-lane aisle (navigation.aisle_order): deeper first, out of the near mouth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator
from bvcnav.navigation.aisle_order import (
    blocked_drivers,
    deeper_first_holds,
    entry_directions,
    near_mouth_evictions,
    route_entry_points,
)
from bvcnav.navigation.aisle_route_order import crossing_keys, first_requests
from bvcnav.navigation.passages import Passage, PassageRule

from .stepchecks import assert_steps_stay_in_cells


def aisle_scene(starts, goals, rs: float, max_steps: int = 400) -> Scenario:
    """A 10 x 9 m room with two shelf blocks 6 x 2 cells (1 m; each row of cells one rectangle, as on a grid
    map) and the one-cell aisle 2 <= x <= 8, 4 <= y <= 5 between them (a one-lane passage)."""
    shelves = [np.array([[2, y], [8, y], [8, y + 1], [2, y + 1]], dtype=float) for y in (2, 3, 5, 6)]
    return Scenario(
        name="aisle", starts=starts, goals=goals, safety_radius=rs, dt=0.2, max_speed=1.0, max_steps=max_steps,
        workspace=np.array([[0, 0], [10, 0], [10, 9], [0, 9]], dtype=float), obstacles=shelves,
    )  # fmt: skip


# robot 0 reaches the east mouth first and its goal (x = 6.5) is the shallower one seen from there; robot 1's
# (x = 3.5) lies behind it. Parked at its goal, robot 0 blocks robot 1 for ever (both held by "detour")
SAME_MOUTH = ([[9.5, 4.5], [9.5, 1.5]], [[6.5, 4.5], [3.5, 4.5]])
# robot 0 enters from the west bound for x = 6.5, robot 1 from the east bound for x = 3.5: each passes the
# other's goal (whoever parks first blocks the other)
CROSSED = ([[0.5, 4.5], [9.5, 4.5]], [[6.5, 4.5], [3.5, 4.5]])
# three goals in the aisle, the shallowest robot first at the mouth
THREE = ([[9.5, 4.5], [9.5, 2.5], [9.5, 0.5]], [[6.5, 4.5], [4.5, 4.5], [2.5, 4.5]])


def _assert_all_arrive(sc: Scenario, controller: str) -> None:
    res = Simulator(sc, controller=controller).run()
    assert res.metrics["success"], (controller, list(res.held_by))
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
@pytest.mark.parametrize("rs", [0.25, 0.35])
def test_two_goals_in_one_aisle_in_the_blocking_order_both_arrive(controller, rs):
    # deeper first: robot 0 waits in its parking slot until robot 1 is past its goal (42-45 steps)
    _assert_all_arrive(aisle_scene(*SAME_MOUTH, rs), controller)


def test_without_the_order_the_blocking_pair_freezes():
    # the same scene with the rule off: robot 0 parks first and robot 1 never reaches its goal
    sc = aisle_scene(*SAME_MOUTH, 0.25, max_steps=300)
    res = Simulator(sc, deadlock={"passage_lane_order": False}).run()
    assert not res.metrics["success"]
    assert res.status[1] != "reached"


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
def test_crossed_goals_the_parked_robot_leaves_through_the_arrivals_mouth(controller):
    # robot 0 parks first; robot 1 arrives deeper from the east: robot 0 leaves through the east mouth
    # (not the west one, from where it would block robot 1 again), waits there and comes back after it
    sc = aisle_scene(*CROSSED, 0.25)
    sim = Simulator(sc, controller=controller)
    inside = east = False
    while not sim.done and sim.step_count < sc.max_steps:
        sim.step()
        x0 = float(sim.positions[0, 0])
        east |= inside and x0 > 8.0
        inside |= 5.0 < x0 < 8.0
        assert not (inside and x0 < 2.0)  # never back out of the west mouth
    assert east
    assert (sim.status == "reached").all(), list(sim.holds)
    assert sim.result().metrics["collisions"] == 0


@pytest.mark.parametrize("rs", [0.25, 0.35])
def test_three_goals_in_one_aisle_arrive(rs):
    _assert_all_arrive(aisle_scene(*THREE, rs), "geometric")


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 10_000), rs=st.sampled_from([0.25, 0.3, 0.35]))
def test_aisle_scene_steps_stay_in_cells(controller, seed, rs):
    # every step of every controller ends in the robot's own buffered cell and keeps pairs >= 2 r_s
    # (Zhou et al. 2017, Theorem 1) while the order rule parks, evicts and backs robots out of the aisle
    rng = np.random.default_rng(seed)
    gx = rng.choice(np.arange(2.5, 8.0), size=3, replace=False)
    starts = [[rng.choice([0.5, 9.5]), y] for y in (0.5, 4.5, 8.5)]
    sc = aisle_scene(starts, [[x, 4.5] for x in gx], rs)
    assert_steps_stay_in_cells(Simulator(sc, controller=controller), 40, rs, label=(seed, rs))


def test_order_kernels():
    # lane along x from -3 to 3; robots 0 and 1 both enter from s < 0 (+1); robot 1's goal is deeper
    s = np.array([-4.0, -6.0, 1.0])
    s_goal = np.array([0.0, 2.0, -2.0])
    entry = entry_directions(s, np.array([-4.0, -3.5, 4.0]), s_goal, 3.0)
    assert entry.tolist() == [1, 1, -1]
    holders = np.ones(3, dtype=bool)
    done = np.zeros(3, dtype=bool)
    assert deeper_first_holds(s, s_goal, entry, holders, done, 0.5).tolist() == [True, False, False]
    # once robot 1 is past robot 0's goal by 2 r_s, or parked at its own, robot 0 goes
    s_past = np.array([-4.0, 0.6, 1.0])
    assert not deeper_first_holds(s_past, s_goal, entry, holders, done, 0.5).any()
    assert not deeper_first_holds(s, s_goal, entry, holders, np.array([False, True, False]), 0.5).any()
    # robot 0 parked at s = 0 is in the way of robot 1 waiting at the -1 mouth: it leaves towards that mouth
    s = np.array([0.0, -4.0])
    s_goal = np.array([0.0, 2.0])
    res, arr = np.array([True, False]), np.array([False, True])
    leave, by = near_mouth_evictions(s, s_goal, np.array([0, 1]), res, arr, 0.5, np.full(2, -1))
    assert leave.tolist() == [1, 0] and by.tolist() == [1, -1]
    # no counter-eviction: robot 1 evicted robot 0 once, so robot 0 never evicts robot 1
    s = np.array([-4.0, 2.0])
    leave, _ = near_mouth_evictions(s, np.array([3.0, 2.0]), np.array([1, 0]), arr, res, 0.5, np.array([1, -1]))
    assert leave.tolist() == [0, 0]
    # a driver with a parked robot ahead in its way backs out towards the mouth it came in
    s = np.array([-2.0, 0.0])
    out = blocked_drivers(s, np.array([2.0, 0.0]), np.array([True, False]), np.array([False, True]), 0.5)
    assert out.tolist() == [1, 0]
    assert not blocked_drivers(s, np.array([-1.0, 0.0]), np.array([True, False]), np.array([False, True]), 0.5).any()


def test_route_entry_points():
    # robot 0 has a corner waypoint before its goal ahead; robot 1 is on its last leg: its own position
    wp = np.array([[[1.0, 1.0], [2.0, 0.0], [5.0, 0.0]], [[1.0, 1.0], [5.0, 0.0], [5.0, 0.0]]])
    x = np.array([[0.0, 0.0], [3.0, 0.2]])
    got = route_entry_points(x, wp, np.array([0, 1]))
    assert np.allclose(got, [[2.0, 0.0], [3.0, 0.2]])
    assert np.allclose(x, [[0.0, 0.0], [3.0, 0.2]])  # inputs untouched


@pytest.mark.parametrize("route_order", [False, True])
def test_a_robot_requests_the_aisle_its_route_meets_first(route_order):
    # a one-cell aisle (x 2..8, gate at x = 5) and a two-cell cross-aisle gap beyond its east mouth (gate at
    # y = 3, listed first); the robot at the west mouth is in both request boxes, its route crosses the aisle
    # first. Visited in index order it used to take the gap's token and drive through the aisle without the
    # aisle's; in route order it requests the aisle
    gap = Passage([8.0, 3.0], [10.0, 3.0], half_length=0.5)
    aisle = Passage([5.0, 4.0], [5.0, 5.0], half_length=3.0)
    rule = PassageRule([gap, aisle], 1, unit=0.35, step=0.2, goal_slots=True, lane_order=True, route_order=route_order)
    x = np.array([[1.8, 4.5]])
    wp = np.array([[[8.5, 4.5], [9.0, 2.0], [9.0, 0.5]]])
    rule.update(x, wp, np.zeros(1, dtype=np.int64))
    if route_order:
        assert rule.admitted[0] == 1 or rule.waiting[0] == 1
    else:
        assert rule.admitted[0] == 0  # the old order: the gap, not the aisle


def test_crossing_keys_and_first_requests():
    # one route of two segments: (0, 0) -> (4, 0) -> (4, -4); gate 0 across the first at x = 2, gate 1 across
    # the second at y = -1, gate 2 nowhere near it
    start = np.array([[[0.0, 0.0], [4.0, 0.0]]])
    end = np.array([[[4.0, 0.0], [4.0, -4.0]]])
    a = np.array([[2.0, -1.0], [3.0, -1.0], [9.0, 9.0]])
    b = np.array([[2.0, 1.0], [5.0, -1.0], [9.0, 10.0]])
    keys = crossing_keys(start, end, np.ones((1, 2), dtype=bool), a, b)
    assert np.allclose(keys[:, 0], [0.5, 1.25, np.inf])
    visit = np.array([4, 7, 9])
    assert first_requests(keys, np.ones((3, 1), dtype=bool), visit).tolist() == [4]
    assert first_requests(keys, np.array([[False], [True], [True]]), visit).tolist() == [7]
    assert first_requests(keys, np.zeros((3, 1), dtype=bool), visit).tolist() == [-1]
