"""Goals inside one-lane passages (navigation.goal_slots): progress on slot scenes, safety of every step."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator, simulate
from bvcnav.navigation.goal_slots import goal_inside, in_lane, lane_evictions, still_behind

from .stepchecks import assert_steps_stay_in_cells


def slot_scene(a_start, b_start, b_goal, rs: float, max_steps: int = 600) -> Scenario:
    """A 7 x 5 m room cut by a wall at 2 <= y <= 3 with a one-cell slot at 3 <= x <= 4 (as on a grid map);
    robot 0's goal is the slot's centre, robot 1 crosses the wall."""
    wall = [
        np.array([[0, 2], [3, 2], [3, 3], [0, 3]], dtype=float),
        np.array([[4, 2], [7, 2], [7, 3], [4, 3]], dtype=float),
    ]
    return Scenario(
        name="slot", starts=[a_start, b_start], goals=[[3.5, 2.5], b_goal], safety_radius=rs, dt=0.2,
        max_speed=1.0, max_steps=max_steps, workspace=np.array([[0, 0], [7, 0], [7, 5], [0, 5]], dtype=float),
        obstacles=wall,
    )  # fmt: skip


@pytest.mark.parametrize("rs", [0.25, 0.35])
def test_goal_in_slot_and_a_robot_through_it_both_arrive(rs):
    # robot 0 comes from above into the slot, robot 1 from below goes up through it: without the goal
    # slot rule robot 0 drives in without the passage's token while robot 1 holds it, and they meet in
    # the slot (rs 0.35: frozen for the whole run; rs 0.25: 345 steps)
    sc = slot_scene([2.5, 4.4], [3.5, 0.5], [3.8, 4.5], rs, max_steps=300)
    res = simulate(sc)
    assert res.metrics["success"], list(res.status)
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert res.metrics["steps"] <= 200


def test_parked_robot_leaves_the_slot_for_a_mover_and_returns():
    # robot 0 is already parked in the slot; robot 1 must pass through it: robot 0 makes way along the
    # axis (out on the mover's far side) and comes back
    sc = slot_scene([3.5, 2.5], [3.5, 0.5], [3.5, 4.5], 0.25, max_steps=400)
    sim = Simulator(sc)
    left = False
    while not sim.done and sim.step_count < 400:
        sim.step()
        left |= bool(np.hypot(*(sim.positions[0] - [3.5, 2.5])) > 0.5)
    assert left
    assert (sim.status == "reached").all(), list(sim.status)
    assert sim.result().metrics["collisions"] == 0


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=4, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    rs=st.sampled_from([0.25, 0.3, 0.35]),
)
def test_slot_scene_steps_stay_in_cells(controller, seed, rs):
    # every step of every controller ends in the robot's own buffered cell and keeps pairs >= 2 r_s
    # (Zhou et al. 2017, Theorem 1) while the goal slot rule moves targets in and out of the slot
    rng = np.random.default_rng(seed)
    a = [rng.uniform(0.5, 6.5), rng.uniform(3.5, 4.5)]
    b = [rng.uniform(0.5, 6.5), rng.uniform(0.5, 1.5)]
    g = [rng.uniform(0.5, 6.5), rng.uniform(3.6, 4.5)]
    if np.hypot(*np.subtract(a, g)) < 2 * rs + 0.05:
        g = [7.0 - g[0], g[1]]
    sc = slot_scene(a, b, g, rs)
    assert_steps_stay_in_cells(Simulator(sc, controller=controller), 30, rs, label=(seed, rs))


def test_lane_kernels():
    # a goal at the slot's centre is inside; one a cell beyond is not
    c, u, n = np.array([[3.5, 2.5]] * 2), np.array([[0.0, 1.0]] * 2), np.array([[-1.0, 0.0]] * 2)
    got = goal_inside(np.array([[3.5, 2.5], [3.5, 3.6]]), c, u, n, np.full(2, 0.5), np.ones(2), 0.5)
    assert got.tolist() == [True, False]
    assert in_lane(np.array([0.7, 1.1]), np.array([0.0, 0.0]), 0.5, 1.0, 0.5).tolist() == [True, False]
    # a parked robot at s = 0 with a mover behind it at s = -1 (direction +1) leaves towards -1's far side
    s = np.array([0.0, -1.0, 2.0])
    out = lane_evictions(s, np.array([True, False, False]), np.array([False, True, False]))
    assert out.tolist() == [-1, 0, 0]
    # abreast (same s; a mover at s = 0 has direction -1): leaves too with a tolerance, not without
    s2 = np.array([0.0, 0.0])
    assert lane_evictions(s2, np.array([True, False]), np.array([False, True]), 0.25).tolist() == [1, 0]
    assert lane_evictions(s2, np.array([True, False]), np.array([False, True])).tolist() == [0, 0]
    # it waits while the mover is behind it, not once the mover has passed
    ev = np.array([True, False])
    assert still_behind(np.array([0.8, -1.0]), np.array([-1, 0]), ev, np.array([False, True])).tolist() == [True, False]
    assert not still_behind(np.array([0.8, 1.2]), np.array([-1, 0]), ev, np.array([False, True])).any()
