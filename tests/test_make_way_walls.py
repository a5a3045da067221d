"""Make-way points past a wall (navigation/yielding.py, make_way_in_free_space).

In a closed corridor a make-way point ``c = 2 r_s + v dt`` across a mover's
line often lies past the wall: the robot stops at the wall, still in the
strip, and the mover stalls behind it. Geometry: such points move back to
the wall when that leaves the mover ``2 r_s`` of room, else across the line,
else the robot does not make way. Progress: ilqr's swap in a closed corridor
three lanes wide finishes. Safety: only targets move, so every step of
geometric, mpc and ilqr stays in its buffered Voronoi cell (Zhou et al.
2017, Theorem 1; hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, simulate
from bvcnav.navigation.yielding import MakeWay, make_way_in_free_space, make_way_targets
from bvcnav.workspace import Workspace

from .corridor_scenes import closed_corridor_swap, corridor_with_parked
from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
C = 2 * RS + 0.2  # strip half width: 2 r_s + one step


def _corridor(half_width):
    h = half_width
    return Workspace.build([[[-2.0, -h], [2.0, -h], [2.0, h], [-2.0, h]]], margin=RS)


def _points(ws, mover, goal):
    p = np.array([mover, goal], dtype=float)
    u = np.array([[1.0, 0.0], [0.0, 0.0]])
    mw = make_way_targets(p, u, [3.0, 0.0], [True, False], [False, True], p, C)
    p.flags.writeable = False  # read-only inputs are accepted and left alone
    return mw, make_way_in_free_space(mw, p, p, np.full(2, 2 * RS), ws)


def test_a_point_inside_is_kept():
    mw, out = _points(_corridor(0.6), [-1.0, -0.39], [0.0, -0.39])
    np.testing.assert_allclose(out.targets, [[0.0, -0.39 + C]])
    assert out.rows.tolist() == mw.rows.tolist() == [1]


def test_a_point_past_the_wall_moves_back_to_the_wall_when_the_mover_has_room():
    _, out = _points(_corridor(0.6), [-1.0, 0.0], [0.0, 0.3])  # point at y = 0.6, the wall at 0.4
    (x,) = out.targets
    assert x[1] <= 0.4 + 1e-9 and x[1] >= 2 * RS - 1e-3  # the mover keeps 2 r_s of room


def test_without_room_at_the_wall_the_robot_makes_way_across_the_line():
    _, out = _points(_corridor(1.0), [-1.0, 0.5], [0.0, 0.7])  # wall at 0.8: 0.3 of room only
    np.testing.assert_allclose(out.targets, [[0.0, 0.5 - C]])


def test_with_no_free_side_the_robot_stays_parked():
    _, out = _points(_corridor(0.6), [-1.0, 0.1], [0.0, 0.35])  # 0.3 at the wall, across at -0.5
    assert len(out.rows) == 0 and out.targets.shape == (0, 2)


def test_no_rows_pass_through():
    empty = MakeWay(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64))
    assert make_way_in_free_space(empty, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), _corridor(0.6)) is empty


def _closed(per_side, width_rs, length=4.0, max_steps=3000):
    return closed_corridor_swap(per_side, width_rs, RS, length=length, max_steps=max_steps, name="closed_corridor")


def test_three_lane_closed_corridor_swap_finishes_for_ilqr():
    # measured 159 steps; 6/12 arrived in 3000 steps with points past the walls (make_way_walls=False)
    m = simulate(_closed(6, 8.0, max_steps=LIMIT), "ilqr", deadlock=DeadlockOptions(make_way_walls=True)).metrics
    assert m["success"] and m["collisions"] == 0
    assert m["min_normalised_distance"] >= 1.0 - 1e-9


LIMIT = 600


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(jitter=st.lists(st.floats(-0.04, 0.04, allow_nan=False), min_size=5, max_size=5))
def test_points_moved_off_walls_keep_every_robot_in_its_cell(controller, jitter):
    # robots parked in the three lanes of a closed corridor 8 r_s wide, movers in both outer lanes:
    # their make-way points lie past the walls and are moved
    y = 0.59
    parked = np.array([[0.0, -y], [0.0, 0.0], [0.0, y]]) + np.column_stack([jitter[:3], np.zeros(3)])
    movers = np.array([[-1.2, -y + jitter[3] * 0.1], [1.2, y + jitter[4] * 0.1]])
    sc = corridor_with_parked(movers, parked, 0.8, RS, name="corridor_walls")
    sim = bvcnav.Simulator(sc, controller, deadlock=DeadlockOptions(make_way_walls=True))
    assert_steps_stay_in_cells(sim, 25, RS, label=controller)
