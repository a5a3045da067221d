"""Arrival order in closed corridors and dead ends (navigation/arrival_order.py).

A robot whose goal lies in the lane of a deeper robot of its direction waits
in a staggered queue short of its goal until the deeper one has passed.
Geometry: who blocks whom, where the queue stands, patience releases every
hold. Progress: a group entering a dead end two lanes wide, each robot to
the mirror slot of its start, finishes (it jams without the rule), and so
does a closed-corridor swap. Safety: only targets move, so every step of
geometric, mpc and ilqr stays in its buffered Voronoi cell (Zhou et al.
2017, Theorem 1; hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, simulate
from bvcnav.navigation.arrival_order import ArrivalOrder, blocking_pairs
from bvcnav.workspace import Workspace

from .corridor_scenes import closed_corridor_swap, dead_end_entry
from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
STEP = 0.2  # max_speed * dt of the scenes
W = 2 * RS + STEP  # lane half width
ORDER = DeadlockOptions(arrival_order=True)


def _frozen(a, dtype=float):
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


def test_the_front_robot_of_a_lane_blocks_the_deeper_one_behind_it():
    # lane y = 0, both heading +x: robot 1 in front has the shallow goal, robot 0 behind the deep one;
    # robot 2 in the other lane (0.78 away) and robot 3 coming the other way block nobody
    p = _frozen([[-2.0, 0.0], [-1.5, 0.0], [-1.5, 0.78], [2.5, 0.05]], np.float32)
    g = _frozen([[2.0, 0.0], [1.5, 0.0], [1.5, 0.78], [-2.0, 0.05]])
    a = _frozen([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]])
    before = (p.copy(), g.copy())
    out = blocking_pairs(p, g, a, np.ones(4, bool), np.ones(4, bool), W, 40 * RS, RS)
    assert out.tolist() == [False, True, False, False]
    np.testing.assert_array_equal(p, before[0])  # read-only float32 inputs, left alone
    np.testing.assert_array_equal(g, before[1])


def test_a_goal_beside_the_deeper_goal_is_not_in_the_way():
    # same depth, other lane: the follower's line ends beside it, not past it
    p, g = [[-2.0, -0.39], [-1.5, 0.39]], [[2.0, -0.39], [2.0, 0.39]]
    out = blocking_pairs(p, g, [[1.0, 0.0], [1.0, 0.0]], [True, True], [True, True], W, 40 * RS, RS)
    assert not out.any()


def test_a_follower_past_the_goal_no_longer_holds_it():
    g = [[3.0, 0.0], [1.0, 0.0]]
    ahead = blocking_pairs([[0.0, 0.0], [0.5, 0.0]], g, [[1, 0], [1, 0]], [True] * 2, [True] * 2, W, 8.0, RS)
    past = blocking_pairs([[1.0 + W, 0.0], [0.5, 0.0]], g, [[1, 0], [1, 0]], [True] * 2, [True] * 2, W, 8.0, RS)
    assert ahead.tolist() == [False, True] and past.tolist() == [False, False]


def _order(starts, goals, ws=None, **kw):
    base = dict(safety_radius=RS, step=STEP, goal_tolerance=0.05, hold_rs=2.0, patience=30.0, reach_rs=40.0)
    return ArrivalOrder(starts, goals, **(base | kw), workspace=ws)


def test_the_queue_is_staggered_short_of_the_goals_and_keeps_the_gap():
    # a dead end two lanes wide: four shallow robots wait for two deep ones behind them
    ws = Workspace.build([[[-3.0, -0.6], [3.0, -0.6], [3.0, 0.6], [-3.0, 0.6]]], margin=RS)
    p = np.array([[-2.5, -0.39], [-2.5, 0.39], [0.0, -0.39], [0.0, 0.39], [0.5, -0.39], [0.5, 0.39]])
    g = np.array([[2.5, -0.39], [2.5, 0.39], [2.0, -0.39], [2.0, 0.39], [1.5, -0.39], [1.5, 0.39]])
    order = _order(p, g, ws)
    order.update(p, np.zeros(6, bool))
    held = np.flatnonzero(order.held)
    # about one place per gap of corridor: 4 (ahead) and 2 get one; 5 and 3 find none within their
    # way left and head for their goals this step
    assert held.tolist() == [2, 4]
    x = order.hold_targets[held]
    d = np.linalg.norm(x[:, None] - x[None], axis=2)[np.triu_indices(len(x), 1)]
    assert d.min() >= 4 * RS + STEP - 1e-9  # a deeper robot passes between any two places
    assert (x[:, 0] <= g[held, 0] - 2 * RS + 1e-9).all()  # short of the goal, on the side it comes from
    assert (np.linalg.norm(x - g[held], axis=1) <= np.linalg.norm(p[held] - g[held], axis=1) + 1e-9).all()
    assert (np.abs(x[:, 1]) <= 0.4 + 1e-9).all()  # in the free space (eroded walls at 0.4)


def test_patience_releases_a_hold_whose_follower_never_comes():
    # the deep robot never moves: the shallow one waits patience * (d + w) / (v dt) steps, then parks
    p = np.array([[-2.0, 0.0], [1.0 - 2 * RS, 0.0]])
    g = np.array([[2.0, 0.0], [1.0, 0.0]])
    order = _order([[-2.0, 0.0], [-1.0, 0.0]], g, patience=2.0)
    steps = 0
    while True:
        order.update(p, np.zeros(2, bool))
        if not order.held[1]:
            break
        steps += 1
        assert steps <= order.budget + 1
    assert order.budget == int(np.ceil(2.0 * (2 * RS + W) / STEP)) and order.released == 1
    order.update(p, np.zeros(2, bool))
    assert not order.held.any()  # released for good


def test_options_are_validated():
    with pytest.raises(ValueError, match="arrival_order_gap_rs"):
        DeadlockOptions(arrival_order_gap_rs=-1.0)
    with pytest.raises(ValueError, match="arrival_order"):
        DeadlockOptions(arrival_order=1)


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
def test_a_group_entering_a_dead_end_finishes(controller):
    # 8 robots, two lanes of a closed corridor 6 r_s wide, 6 m: without the rule the front robots
    # park first and wall the deep goals off: in 600 steps geometric 0 of 8 arrive, mpc 4 of 8
    sc = dead_end_entry(8, 6.0, RS, length=6.0, max_steps=600, name="dead_end")
    r = simulate(sc, controller, deadlock=ORDER)
    m = r.metrics
    assert m["success"] and m["collisions"] == 0 and m["min_normalised_distance"] >= 1.0 - 1e-9
    assert m["steps"] <= MEASURED_WITH[controller] + 50


MEASURED_WITH = {"geometric": 306, "mpc": 494}


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(jitter=st.lists(st.floats(-0.02, 0.02, allow_nan=False), min_size=6, max_size=6))
def test_held_robots_and_their_followers_stay_in_their_cells(controller, jitter):
    # a dead end two lanes wide, 6 robots: the four front ones are held in the queue from the start
    sc = dead_end_entry(6, 6.0, RS, length=3.0, name="dead_end_cells")
    starts = np.asarray(sc.starts) + np.column_stack([jitter, np.zeros(6)])
    sc = bvcnav.Scenario(name=sc.name, starts=starts, goals=sc.goals, regions=sc.regions, erode=True, safety_radius=RS)
    sim = bvcnav.Simulator(sc, controller, deadlock=ORDER)
    assert_steps_stay_in_cells(sim, 25, RS, label=controller)
    assert sim._nav.order.held.any() or sim._nav.order.used.any()  # the rule acted


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
def test_a_closed_three_lane_corridor_swap_finishes(controller):
    # 6 robots a side swap ends of a closed corridor 8 r_s wide, 4 m (corridor_bench closed_6_w8_L4).
    # Without the rule, in 600 steps: geometric finishes (141 steps), mpc 0 of 12 arrive (all in 813),
    # ilqr 8 of 12 (6 of 12 after 3000)
    sc = closed_corridor_swap(6, 8.0, RS, length=4.0, max_steps=600, name="closed_corridor")
    m = simulate(sc, controller, deadlock=ORDER).metrics
    assert m["success"] and m["collisions"] == 0 and m["min_normalised_distance"] >= 1.0 - 1e-9
