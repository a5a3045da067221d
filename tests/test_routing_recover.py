"""Route following: going back a leg on lost sight (``Router.update``), carrots (``Router.carrot_targets``).

Progress: in four rooms joined by two-lane doors (6 r_s), every robot arrives
within a few steps of its route's free-flow time and none is ever stuck.
Before, a follower that switched to the leg beyond a door on sight, then was
pushed behind the door post, pressed against the wall for ``stall_steps``
(24 steps late); and robots aiming at waypoints metres away slid diagonally
off their routes along the cell edges shared with neighbours (up to 7 steps
late; the makespan was 1.15x ORCA's, now 1.02x).
Safety of the base polygon: going back keeps each robot inside the region of
its leg (hypothesis over positions in a two-region scene with an obstacle),
so the cell guarantee (:mod:`bvcnav.workspace`) holds across the switch.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.congestion import router_options
from bvcnav.navigation.routing import Router

RS = 0.2


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _four_rooms(seed: int = 0) -> Scenario:
    """Four 5 m rooms (2 x 2), walls 0.4 m thick, one door 6 r_s wide in each wall; 3 robots per room cross."""
    L, h, m, w = 5.0, 0.2, 2.5, 6 * RS
    walls = (
        _box(-L, -h, -m - w / 2, h),
        _box(-m + w / 2, -h, m - w / 2, h),
        _box(m + w / 2, -h, L, h),
        _box(-h, -L, h, -m - w / 2),
        _box(-h, -m + w / 2, h, -h),
        _box(-h, h, h, m - w / 2),
        _box(-h, m + w / 2, h, L),
    )
    offs = np.array([[-0.8, -0.8], [0.8, -0.8], [0.0, 0.8]])
    centres = np.array([[-m, -m], [m, -m], [m, m], [-m, m]])
    rng = np.random.default_rng(seed)
    starts = np.concatenate([c + offs for c in centres]) + rng.uniform(-0.01, 0.01, (12, 2))
    goals = np.concatenate([-c + offs for c in centres])
    return Scenario(
        name="four_rooms",
        starts=starts,
        goals=goals,
        safety_radius=RS,
        max_steps=400,
        workspace=_box(-L, -L, L, L),
        obstacles=walls,
    )


def _door_wall() -> Scenario:
    """A 10 m box split by a wall at x = 0 with a door 6 r_s wide at y in [-0.6, 0.6]; one robot west to east."""
    return Scenario(
        name="door_wall",
        starts=[[-3.0, 2.0]],
        goals=[[3.0, -2.0]],
        safety_radius=RS,
        workspace=_box(-5, -5, 5, 5),
        obstacles=(_box(-0.2, 0.6, 0.2, 5.0), _box(-0.2, -5.0, 0.2, -0.6)),
    )


def test_a_robot_out_of_sight_of_its_waypoint_aims_at_the_previous_one_again():
    sc = _door_wall()
    r = Router(sc)
    assert len(r.routes[0]) == 3  # the near door post, the far one, the goal
    r.leg[:] = 1  # heading for the far post ...
    behind_post = np.array([[-0.6, 1.5]])  # ... but pushed north of the near one: the wall hides it
    switched = r.update(behind_post)
    assert switched[0] and r.leg[0] == 0
    assert np.allclose(r.targets()[0], r.routes[0][0])
    # a robot that sees its waypoint never goes back (here it even sees the goal and moves on)
    r.leg[:] = 1
    r.update(np.array([[-0.6, 0.3]]))
    assert r.leg[0] >= 1
    # a robot that sees neither waypoint keeps its leg too
    r.leg[:] = 2
    r.update(np.array([[-3.0, 3.0]]))
    assert r.leg[0] == 2
    # off: the robot keeps the hidden waypoint
    r3 = Router(sc, recover=False)
    r3.leg[:] = 1
    r3.update(behind_post)
    assert r3.leg[0] == 1


def test_robots_cross_two_lane_doors_between_rooms_near_free_flow():
    sc = _four_rooms(0)
    r = Router(sc, **router_options(DeadlockOptions(), sc))  # the routes the navigator follows
    step = sc.max_speed * sc.dt
    free_flow = np.array(
        [np.linalg.norm(np.diff(np.vstack([s, w]), axis=0), axis=1).sum() for s, w in zip(sc.starts, r.routes)]
    )
    res = simulate(sc)
    m = res.metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["robots_ever_stuck"] == 0
    d = np.linalg.norm(res.positions - np.asarray(sc.goals)[None], axis=2)
    arrival = np.argmax(d <= sc.goal_tolerance, axis=0)
    # far targets: up to 7 steps late; without going back a leg one robot stood at a door post: 24
    assert (arrival - free_flow / step).max() <= 5


def test_a_carrot_stays_on_the_segment_to_a_visible_waypoint_and_hidden_ones_stay_far():
    sc = _door_wall()
    r = Router(sc)
    p = np.array([[-3.0, 2.0], [-0.6, 1.5], [-3.0, 2.0]])
    t = np.array([[-0.6, 0.2], [0.6, -0.2], [-0.6, 0.2]])  # seen; hidden behind the wall; not a route target
    reach = 2 * sc.max_speed * sc.dt
    out = r.carrot_targets(p, t, np.array([True, True, False]), reach)
    assert np.isclose(np.linalg.norm(out[0] - p[0]), reach)
    d = (t[0] - p[0]) / np.linalg.norm(t[0] - p[0])
    assert np.allclose(out[0], p[0] + reach * d)
    assert np.array_equal(out[1:], t[1:])
    near = r.carrot_targets(p[:1], p[:1] + [[0.1, 0.0]], [True], reach)  # closer than reach: unchanged
    assert np.allclose(near, p[:1] + [[0.1, 0.0]])


def _two_regions_with_obstacle() -> Scenario:
    """An L of two overlapping convex regions with a block in the corner overlap."""
    return Scenario(
        name="l_rooms",
        starts=[[-3.0, 0.0]],
        goals=[[0.0, 3.0]],
        safety_radius=RS,
        regions=(_box(-4, -1, 1, 1), _box(-1, -1, 1, 4)),
        obstacles=(_box(-0.2, -0.2, 0.2, 0.2),),
    )


@settings(max_examples=60, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-3.9, 0.9), st.floats(-0.9, 3.9)), min_size=1, max_size=6),
    legs=st.lists(st.integers(0, 8), min_size=6, max_size=6),
)
def test_going_back_a_leg_keeps_each_robot_inside_its_base_region(pts, legs):
    sc = _two_regions_with_obstacle()
    p = np.array(pts, dtype=float)
    r = Router(sc)
    ws = r.ws
    inside = ws.in_regions(p)
    blocked = r.roadmap._blocked_points(p)
    keep = inside.any(axis=1) & ~blocked
    p = p[keep]
    if not len(p):
        return
    n = len(p)
    # n copies of robot 0's route, each robot on some leg whose region holds it
    r.routes = [r.routes[0]] * n
    r.leg_regions = [r.leg_regions[0]] * n
    r._tables()
    r.leg = np.zeros(n, dtype=np.int64)
    last = r._last
    for i in range(n):
        ok = [k for k in range(last[i] + 1) if ws.in_regions(p[i : i + 1])[0, r._reg[i, k]]]
        if not ok:
            return
        r.leg[i] = ok[legs[i] % len(ok)]
    r.update(p)
    assert ws.in_regions(p)[np.arange(n), r.region].all()
