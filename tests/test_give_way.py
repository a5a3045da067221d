"""Giving way in locked contact (``navigation.give_way``) and the sight clearance of route shortcuts.

Progress: two routed robots that start side by side (touching) and must swap
sides at a small angle slid along each other for the whole crossing (69
steps, paths 11.4 m for 8.1 m); with the rule the one with the shorter
remaining route waits a step or two and passes behind (49 steps).
Safety: the rule only moves targets, so every robot still ends each step in
the cell it started it in (hypothesis over positions in an obstacle field).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator, simulate
from bvcnav.navigation.give_way import give_way_targets
from bvcnav.navigation.routing import Router, inflated_obstacles

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _pair(dy: float = 1.0) -> Scenario:
    """Two robots touching side by side at x = -4 whose goals at x = 4 are ``dy`` across the line."""
    return Scenario(
        name="pair",
        starts=[[-4, 1.025 * RS], [-4, -1.025 * RS]],
        goals=[[4, -dy], [4, dy]],
        safety_radius=RS,
        workspace=_box(-6, -4, 6, 4),
        obstacles=(_box(-0.3, 3.0, 0.3, 3.6),),  # away from the paths; gives the scene routes
        max_steps=300,
    )


def test_side_by_side_lower_priority_waits_for_the_other():
    p = np.array([[0.0, RS], [0.0, -RS]])
    t = p + np.array([[0.5, -0.3], [0.5, 0.3]])  # each wants the other's side, both travel +x
    moves = np.array([[0.2, 0.0], [0.2, 0.0]])
    out = give_way_targets(p, t, [True, True], [5.0, 3.0], contact=2.1 * RS, reach=0.6, moves=moves, moving=0.1)
    np.testing.assert_array_equal(out[0], t[0])  # the longer route keeps its target
    assert out[1, 0] == 0.0 and out[1, 1] > p[1, 1]  # the other aims straight at it: its cell holds it
    # a robot that does not move ahead (held by an obstacle or a third robot) is not waited for
    held = give_way_targets(p, t, [True, True], [5.0, 3.0], contact=2.1 * RS, reach=0.6, moves=0 * moves, moving=0.1)
    np.testing.assert_array_equal(held, t)
    # not in contact, or not both rows: unchanged
    np.testing.assert_array_equal(give_way_targets(p, t, [True, False], [5.0, 3.0], contact=2.1 * RS, reach=0.6), t)
    far = p * 3
    np.testing.assert_array_equal(give_way_targets(far, t, [True, True], [5.0, 3.0], contact=2.1 * RS, reach=0.6), t)


def test_head_on_both_turn_right_unless_into_an_obstacle():
    p = np.array([[-RS, 0.0], [RS, 0.0]])
    t = np.array([[3.0, 0.0], [-3.0, 0.0]])
    out = give_way_targets(p, t, [True, True], [1.0, 1.0], contact=2.1 * RS, reach=0.6)
    assert out[0, 1] < 0 and out[1, 1] > 0  # robot 0 (heading +x) turns to -y, robot 1 (heading -x) to +y
    # an obstacle below robot 0: its turn is dropped, robot 1 still turns
    ws = Scenario(
        name="o", starts=[[-3, 1], [3, 1]], goals=[[3, 1], [-3, 1]], safety_radius=RS,
        workspace=_box(-5, -5, 5, 5), obstacles=(_box(-1, -1.0, 1, -0.45),),
    )  # fmt: skip
    router = Router(ws)
    obs = inflated_obstacles(router.ws, 0.0)
    out = give_way_targets(p, t, [True, True], [1.0, 1.0], contact=2.1 * RS, reach=0.6, obstacles=obs)
    np.testing.assert_array_equal(out[0], t[0])
    assert out[1, 1] > 0


def test_side_by_side_swap_is_fast_with_giving_way():
    sc = _pair(1.0)
    free_flow = np.linalg.norm(np.subtract(sc.goals, sc.starts), axis=1).max() / (sc.max_speed * sc.dt)
    on = simulate(sc)
    off = simulate(sc, deadlock=dict(give_way=False))
    assert on.metrics["success"] and on.metrics["collisions"] == 0
    assert on.metrics["steps"] <= free_flow + 10  # 49 steps for 41
    assert on.metrics["steps"] + 10 <= off.metrics["steps"]  # 69 without: they slid along each other


def test_shortcut_sight_keeps_clearance_from_corners():
    # a robot at (-2, 0) on its way to w0 = (0, 1.2) sees w1 = (2, 0) past an obstacle corner with the
    # margin only; with sight clearance it keeps w0 until the shortcut keeps clearance / 2
    sc = Scenario(
        name="corner", starts=[[-2.0, 0.0]], goals=[[2.0, 0.0]], safety_radius=RS,
        workspace=_box(-4, -4, 4, 4), obstacles=(_box(-0.5, -2.0, 0.5, -1.25 * RS),),
    )  # fmt: skip
    router = Router(sc)
    router._wp = np.array([[[0.0, 1.2], [2.0, 0.0]]])
    router._reg = np.zeros((1, 2), dtype=np.int64)
    router._last = np.array([1])
    router.leg[:] = 0
    router.update([[-2.0, 0.0]], sight=0.5 * RS)
    assert router.leg[0] == 0
    router.update([[-2.0, 0.0]])
    assert router.leg[0] == 1


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_giving_way_keeps_robots_in_their_cells(seed):
    rng = np.random.default_rng(seed)
    ys = (np.arange(6) - 2.5) * 2.05 * RS  # a touching column
    starts = np.column_stack([-3.0 + rng.uniform(0, 0.02, 6), ys])
    goals = np.column_stack([np.full(6, 3.0), rng.permutation(ys)])
    sc = Scenario(
        name="swap", starts=starts, goals=goals, safety_radius=RS, workspace=_box(-5, -5, 5, 5),
        obstacles=(_box(-0.4, 1.6, 0.4, 2.4), _box(-0.4, -2.4, 0.4, -1.6)),
    )  # fmt: skip
    assert_steps_stay_in_cells(Simulator(sc), 40, RS, label=seed)
