"""Which regions are corridors for the keep-right lane rule.

Classification: a corridor region free of obstacles stays a corridor (also
rotated, translated, given as lists or float32); a box of the same shape with
a door wall across it, or pillars on its axis, is two rooms / a hall, not a
corridor; obstacles touching it from outside leave it a corridor; corridors
between obstacles inside a declassified hull are still corridors. Progress:
two-room boxes 12 r_s wide (a uniform fleet and a mixed one) that the old rule
took for a corridor finish. Safety: with lanes on (an obstacle-free hall)
and off (the door box), every step of geometric, mpc and ilqr lands inside
the cell it started in and keeps pairs >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario, simulate
from bvcnav.navigation.corridor_classes import obstacle_free, region_corridors
from bvcnav.navigation.corridor_lanes import CorridorLanes, obstacle_corridors

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]
LANE_ARGS = (5 * RS, 12 * RS, 2.0)  # the DeadlockOptions defaults, in m at r_s = 0.2


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _door_walls(width, door, thick=0.2, x=0.0):
    """A wall across a box ``width`` tall at ``x``, with a door ``door`` wide in its middle."""
    h = width / 2
    return [_box(x - thick / 2, -h, x + thick / 2, -door / 2), _box(x - thick / 2, door / 2, x + thick / 2, h)]


def _pillars(xs, r=0.25):
    a = np.linspace(0, 2 * np.pi, 9)[:-1]
    return [np.c_[x + r * np.cos(a), r * np.sin(a)] for x in xs]


def _rigid(polys, angle, shift):
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    return [np.asarray(p) @ rot.T + shift for p in polys]


def door_box(per_side=3, width=2.4, half_length=2.8, door=1.0):
    """probe8's two-room box: 12 r_s wide, 5.6 m long, a door 5 r_s wide in the wall between the rooms."""
    ys = (np.arange(per_side) - (per_side - 1) / 2) * 0.6
    west = np.c_[np.full(per_side, -1.8), ys]
    east = np.c_[np.full(per_side, 1.8), ys]
    return Scenario(
        name="door_box",
        starts=np.r_[west, east],
        goals=np.r_[east, west],
        workspace=_box(-half_length, -width / 2, half_length, width / 2),
        obstacles=_door_walls(width, door),
        erode=True,
        safety_radius=RS,
        max_steps=150,
    )


def mixed_door(per_side=6, door=2.5):
    """probe8's mixed fleet (radii 0.15 / 0.3 / 0.5 m, r_s = 0.5) in a 12.6 m x 6 m two-room box (12 r_s wide)."""
    room = 6.0
    kinds = np.arange(2 * per_side) % 3
    ys = (np.arange(per_side) - (per_side - 1) / 2) * (room - 1.2) / max(per_side - 1, 1)
    west = np.c_[np.full(per_side, -3.0), ys]
    east = np.c_[np.full(per_side, 3.0), ys]
    west[1::2, 0] -= 1.5
    east[1::2, 0] += 1.5
    return Scenario(
        name="mixed_door",
        starts=np.r_[west, east],
        goals=np.r_[east, west],
        workspace=_box(-room - 0.3, -room / 2, room + 0.3, room / 2),
        obstacles=[_box(-0.3, -room / 2, 0.3, -door / 2), _box(-0.3, door / 2, 0.3, room / 2)],
        erode=True,
        safety_radius=0.5,
        radii=np.array([0.15, 0.3, 0.5])[kinds],
        speeds=np.array([1.5, 1.0, 0.5])[kinds],
        max_speed=1.5,
        max_steps=400,
    )


def hall(per_side=3, width=2.0, half_length=4.0):
    """An obstacle-free region 10 r_s wide and 4x as long: a corridor, two-way traffic."""
    ys = (np.arange(per_side) - (per_side - 1) / 2) * 0.5
    west = np.c_[np.full(per_side, 0.6 - half_length), ys]
    east = np.c_[np.full(per_side, half_length - 0.6), ys]
    return Scenario(
        name="hall",
        starts=np.r_[west, east],
        goals=np.r_[east, west],
        regions=[_box(-half_length, -width / 2, half_length, width / 2)],
        safety_radius=RS,
        max_steps=300,
    )


# ------------------------------------------------------------------ classification


def test_a_corridor_region_free_of_obstacles_stays_a_corridor():
    box = _box(-2.8, -1.2, 2.8, 1.2)
    assert region_corridors([box], [], *LANE_ARGS).tolist() == [True]
    # obstacles beside it (touching its walls from outside, or far away) change nothing
    outside = [_box(-1.0, 1.2, 1.0, 2.0), _box(-3.5, -1.2, -2.8, 1.2), _box(5.0, 5.0, 6.0, 6.0)]
    assert region_corridors([box], outside, *LANE_ARGS).tolist() == [True]


@pytest.mark.parametrize("door", [1.0, 1.6, 2.2])
def test_a_box_with_a_door_wall_is_two_rooms(door):
    box = _box(-2.8, -1.2, 2.8, 1.2)
    assert region_corridors([box], _door_walls(2.4, door), *LANE_ARGS).tolist() == [False]


def test_a_hall_with_pillars_on_its_axis_is_no_corridor():
    box = _box(-7.0, -1.2, 7.0, 1.2)
    assert region_corridors([box], _pillars([-3.0, -1.0, 1.0, 3.0]), *LANE_ARGS).tolist() == [False]
    # one region of a union keeps its class when an obstacle sits in another region only
    regs = [box, _box(7.0, -6.0, 19.0, 6.0)]
    assert region_corridors(regs, _pillars([13.0]), *LANE_ARGS).tolist() == [True, False]


@settings(max_examples=25, deadline=None)
@given(
    angle=st.floats(-np.pi, np.pi),
    shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
    door=st.floats(0.4, 1.8),
    x=st.floats(-2.4, 2.4),
)
def test_the_class_is_invariant_under_rigid_motions(angle, shift, door, x):
    box = _box(-2.8, -1.0, 2.8, 1.0)  # 10 r_s wide: off the class' width bounds
    walls = _door_walls(2.0, door, x=x)
    moved = _rigid([box, *walls], angle, np.array(shift))
    assert region_corridors(moved[:1], moved[1:], *LANE_ARGS).tolist() == [False]
    assert region_corridors(moved[:1], [], *LANE_ARGS).tolist() == [True]


def test_inputs_are_any_array_like_and_not_modified():
    box = _box(-2.8, -1.2, 2.8, 1.2)
    walls = _door_walls(2.4, 1.0)
    ro = [w.copy() for w in walls]
    for w in ro:
        w.flags.writeable = False
    strided = np.repeat(box, 2, axis=0)[::2]
    for region, obs in (
        (box.tolist(), [w.tolist() for w in walls]),
        (box.astype(np.float32), [w.astype(np.float32) for w in walls]),
        (strided, ro),
    ):
        assert not obstacle_free(region, obs, 1e-6)
        assert region_corridors([region], obs, *LANE_ARGS).tolist() == [False]
    np.testing.assert_array_equal(ro[0], walls[0])


def test_corridors_between_obstacles_stay_corridors_inside_a_declassified_hull():
    # a 12 r_s hull split lengthwise by two long blocks: the hull is no corridor, the gap between the blocks is
    blocks = [_box(-4.0, -1.2, 4.0, -0.4), _box(-4.0, 0.4, 4.0, 1.2)]
    gap = _box(-4.0, -0.4, 4.0, 0.4)
    lanes = CorridorLanes(
        [_box(-8.0, -1.2, 8.0, 1.2)],
        margin=RS,
        min_width=LANE_ARGS[0],
        max_width=LANE_ARGS[1],
        min_aspect=LANE_ARGS[2],
        look=1.0,
        exit=4 * RS,
        extra=[gap],
        obstacles=blocks,
    )
    assert lanes.corridor.tolist() == [False, True]


def _walls_and_gap(extra=()):
    # two blocks 8 m long, 10 r_s apart: a corridor between obstacles, unless something stands in it
    blocks = [_box(-4.0, -2.0, 4.0, -1.0), _box(-4.0, 1.0, 4.0, 2.0), *extra]
    return obstacle_corridors(blocks, RS, *LANE_ARGS)


def test_a_gap_between_two_walls_is_a_corridor_unless_a_wall_crosses_or_splits_it():
    (rect,) = _walls_and_gap()
    np.testing.assert_allclose(np.sort(rect[:, 1]), [-1.0, -1.0, 1.0, 1.0])
    # a door wall across it (door 5 r_s, between the 9 samples of the wall test) makes two rooms
    assert _walls_and_gap(_door_walls(2.0, 1.0, thick=0.1, x=0.5)) == []
    # so does a thin wall along its axis (two one-lane gaps, lanes W / 4 off the axis would graze it)
    assert _walls_and_gap([_box(-4.0, -0.05, 4.0, 0.05)]) == []
    # a block beside it (outside the gap) changes nothing
    assert len(_walls_and_gap([_box(-4.0, 2.5, 4.0, 3.0)])) == 1


def test_scenes_get_no_lanes_in_a_door_box_and_lanes_in_a_plain_hall():
    assert bvcnav.Simulator(door_box())._nav.lanes is None
    assert bvcnav.Simulator(mixed_door())._nav.lanes is None
    lanes = bvcnav.Simulator(hall())._nav.lanes
    assert lanes is not None and lanes.corridor.tolist() == [True]


# ------------------------------------------------------------------ progress


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_two_room_box_finishes(controller):
    # measured 51 steps (geometric), 49 (mpc, ilqr): as with corridor_lanes = false; the old rule: 5/6 in 700 steps
    m = simulate(door_box(), controller).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["steps"] <= 60


def test_the_mixed_fleet_crosses_the_door():
    # measured 244 steps = 48.8 s (as with corridor_lanes = false); the old rule: 2/12 in 700 steps
    m = simulate(mixed_door(), "geometric").metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0


def test_the_plain_hall_still_uses_its_lanes():
    sim = bvcnav.Simulator(hall())
    res = sim.run()
    m = res.metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    # at mid-hall every robot is within r_s / 2 of its lane, W / 4 = 0.5 m right of the axis
    # (measured 0.07 m at most; with corridor_lanes = false up to 0.3 m off)
    traj = np.asarray(res.positions)
    mid = np.abs(traj[..., 0]).argmin(axis=0)  # (N,) step each robot is nearest x = 0
    y_mid = traj[mid, np.arange(6), 1]
    np.testing.assert_allclose(y_mid, [-0.5] * 3 + [0.5] * 3, atol=RS / 2)


# ------------------------------------------------------------------ safety


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), warmup=st.integers(0, 30), steps=st.integers(1, 3), lanes=st.booleans())
def test_every_robot_stays_in_its_cell(controller, seed, warmup, steps, lanes):
    """The plain hall (lanes on) and the door box (no lanes), from perturbed starts."""
    rng = np.random.default_rng(seed)
    sc = hall() if lanes else door_box()
    sc = sc.replace(starts=np.asarray(sc.starts) + rng.uniform(-0.05, 0.05, (sc.n_robots, 2)))
    sim = bvcnav.Simulator(sc, controller)
    assert (sim._nav.lanes is not None) == lanes
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, tol=1e-7, label=controller)
