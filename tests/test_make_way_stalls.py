"""Make-way episodes that stall short of their point end (navigation/yielding.py, make_way_stalls).

In a closed corridor two lanes wide whose goals fill both lanes, a make-way
point lies ``< 2 r_s`` from the robot parked in the other lane (or past the
wall): the robot stops half way, on the axis, and closes both lanes. Progress:
such corridor swaps now finish. Safety: the rule only moves targets, so every
BVC controller still ends each step inside the cell it started it in (Zhou et
al. 2017, Theorem 1).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.yielding import make_way_stalls

from .corridor_scenes import closed_corridor_swap, corridor_with_parked
from .stepchecks import assert_steps_stay_in_cells

RS = 0.2


def _corridor_swap(per_side: int, width_rs: float = 6.0, length: float = 4.0) -> Scenario:
    """A closed corridor (a region), ``per_side`` robots at each end in two lanes; the groups swap ends."""
    return closed_corridor_swap(per_side, width_rs, RS, length=length, name=f"corridor_swap_{2 * per_side}")


@pytest.mark.parametrize(
    ("per_side", "controller", "limit"),
    # measured: geometric 369 steps (2/8 arrived in 3000 before episodes ended), ilqr 1111 (2/12)
    [(4, "geometric", 800), (6, "ilqr", 2000)],
)
def test_two_lane_corridor_swap_finishes(per_side, controller, limit):
    m = simulate(_corridor_swap(per_side), controller).metrics
    assert m["success"] and m["collisions"] == 0
    assert m["steps"] <= limit
    assert m["min_normalised_distance"] >= 1.0 - 1e-9


def test_episode_ends_after_the_stall_window_only():
    n = 4
    moved = [0.0, 0.0, 0.1, 0.0]  # robot 2 moves at full speed, robot 3 is at its point
    steps = np.full(n, 0.1)
    gap = [0.5, np.nan, 0.5, 0.01]
    count, off = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    for k in range(3):
        count, off, ended = make_way_stalls(moved, steps, 0.1, gap, steps, count, off, 3, 5)
        assert ended.tolist() == [k == 2, False, False, False]
    assert count.tolist() == [0, 0, 0, 0] and off.tolist() == [5, 0, 0, 0]
    count, off, ended = make_way_stalls(moved, steps, 0.1, [np.nan] * n, steps, count, off, 3, 5)
    assert not ended.any() and off.tolist() == [4, 0, 0, 0]


def test_make_way_stalls_leaves_its_inputs_alone():
    count = np.array([2, 0], dtype=np.int64)
    off = np.array([0, 3], dtype=np.int64)
    count.flags.writeable = off.flags.writeable = False
    gap = np.array([1.0, 1.0], np.float32)
    c2, o2, ended = make_way_stalls([0.0, 0.0], [0.1, 0.1], 0.1, gap, 0.1, count, off, 3, 7)
    assert ended.tolist() == [True, False] and c2.tolist() == [0, 1] and o2.tolist() == [7, 2]
    assert count.tolist() == [2, 0] and off.tolist() == [0, 3]


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    jitter=st.lists(st.floats(-0.04, 0.04, allow_nan=False), min_size=4, max_size=4),
    stall_steps=st.integers(1, 3),
)
def test_ending_episodes_keeps_every_robot_in_its_cell(controller, jitter, stall_steps):
    # Two movers in the lanes of a closed 6 r_s corridor meet two robots parked side by side in
    # both lanes (their make-way points have no room); a short stall window ends the episodes
    # (measured: episodes end in every controller and window within these 25 steps).
    y = 0.39
    parked = np.array([[0.0, y], [0.0, -y]]) + [[jitter[0], 0.0], [jitter[1], 0.0]]
    movers = np.array([[-1.2, y + jitter[2] * 0.1], [-1.2, -y + jitter[3] * 0.1]])
    sc = corridor_with_parked(movers, parked, 0.6, RS, name="corridor_stall")
    sim = bvcnav.Simulator(sc, controller, deadlock=DeadlockOptions(stall_steps=stall_steps))
    assert_steps_stay_in_cells(sim, 25, RS, label=controller)
