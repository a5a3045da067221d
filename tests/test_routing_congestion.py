"""Congestion-aware routing, keep-right lanes and obstacle-wall passages.

Safety: the new rules only choose targets, so every BVC controller (geometric,
mpc, orca+shield) still lands each robot inside the cell it started the step in
(hypothesis over random obstacle scenes). Progress: a small Blocks-like scene
(four groups of four crossing to the opposite corners) finishes with zero
collisions; the router spreads a stream over two equal corridors; a robot per
side crosses a one-lane gap between an obstacle and the workspace wall.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.congestion import LoadGrid, sample_segments
from bvcnav.navigation.lanes import keep_right
from bvcnav.navigation.passages import find_passages
from bvcnav.navigation.routing import Router

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "orca+shield") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """z of the cross product of two 2D vectors (> 0: counter-clockwise turn)."""
    return float(a[0] * b[1] - a[1] * b[0])


def _mini_blocks(per_side: int = 2, scale: float = 0.1) -> Scenario:
    """RVO2's Blocks scaled by ``scale`` (r_s = 2 m * scale): 4 groups of per_side**2 to the opposite corner."""
    s = scale
    blocks = [_box(10 * s, 10 * s, 40 * s, 40 * s) * np.array(q) for q in ((1, 1), (-1, 1), (1, -1), (-1, -1))]
    blocks = [b if _turn(b[1] - b[0], b[2] - b[1]) > 0 else b[::-1] for b in blocks]
    starts = []
    for i in range(per_side):
        for j in range(per_side):
            a, b = (55 + 10 * i) * s, (55 + 10 * j) * s
            starts += [(a, b), (-a, b), (a, -b), (-a, -b)]
    starts = np.array(starts)
    return Scenario(
        name="mini_blocks",
        starts=starts,
        goals=-starts,
        dt=0.25,
        safety_radius=2.0 * s,
        max_speed=1.0 * s,
        goal_tolerance=2.0 * s,
        max_steps=3000,
        workspace=_box(-150 * s, -150 * s, 150 * s, 150 * s),
        obstacles=tuple(blocks),
    )


def _two_corridors(n: int = 12) -> Scenario:
    """A box with one block in the middle: two equal corridors above and below it."""
    k = np.arange(n)  # a grid just above the axis: every shortest path goes over the top
    starts = np.column_stack([-7.5 - 0.5 * (k % 3), 0.1 + 0.5 * (k // 3)])
    goals = starts * np.array([-1.0, 1.0])
    return Scenario(
        name="two_corridors",
        starts=starts,
        goals=goals,
        safety_radius=RS,
        workspace=_box(-10, -5, 10, 5),
        obstacles=(_box(-2, -3, 2, 3),),
    )


def test_router_spreads_a_stream_over_two_equal_corridors():
    sc = _two_corridors()
    plain = Router(sc)
    spread = Router(sc, congestion=8.0, congestion_cell=5 * RS)

    def above(r):
        return np.array([any(w[1] > 0 and abs(w[0]) <= 3 for w in route[:-1]) for route in r.routes])

    assert above(plain).mean() >= 0.9  # shortest paths: one corridor
    share = above(spread).mean()
    assert 0.3 <= share <= 0.7, share
    # every congested leg still lies in its region and misses the obstacles (it is a roadmap leg)
    for i, route in enumerate(spread.routes):
        pts = np.vstack([sc.starts[i][None], route])
        w, _ = spread.roadmap.connect(pts[:-1], pts[1:], exact=True, pairwise=True)
        assert np.isfinite(w).all()


def test_heading_conflict_costs_more_than_following():
    grid = LoadGrid([-5, -5], [5, 5], 1.0)
    grid.add(np.array([[-4.0, 0.2]]), np.array([[4.0, 0.2]]))  # one robot going +x
    from bvcnav.navigation.congestion import _Sampled

    # 0.8 m inside one loaded cell (n = 1): along, across, against the planned heading
    seg = _Sampled(np.array([[0.1, 0.5], [0.5, 0.1]]), np.array([[0.9, 0.5], [0.5, 0.9]]), grid)
    fw, bw = seg.costs(grid, factor=1.0, kappa=0.2)
    same, crossing, opposite = fw[0], fw[1], bw[0]
    np.testing.assert_allclose([same, crossing, opposite], [0.8 * 0.2, 0.8 * 0.6, 0.8 * 1.0], rtol=1e-9)


def test_sample_segments_pieces_sum_to_lengths():
    a, b = np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([[3.0, 4.0], [1.0, 1.0]])
    seg, pts, ln = sample_segments(a, b, 0.7)
    np.testing.assert_allclose(np.bincount(seg, ln), [5.0, 0.0])
    assert (ln <= 0.7 + 1e-12).all() and len(pts) == len(seg)


def test_small_blocks_scene_all_arrive_with_zero_collisions():
    r = simulate(_mini_blocks())
    m = r.metrics
    assert m["success"] and m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9


def test_keep_right_moves_waypoints_right_and_keeps_legs_clear():
    sc = _two_corridors(2)
    r = Router(sc)
    start = np.asarray(sc.starts[0])
    route = r.routes[0]
    moved = keep_right(route, start, RS, r.roadmap)
    np.testing.assert_allclose(moved[-1], route[-1])  # the goal stays
    pts = np.vstack([start[None], moved])
    assert np.isfinite(r.roadmap.connect(pts[:-1], pts[1:], pairwise=True)[0]).all()
    assert not np.allclose(moved[:-1], route[:-1])  # over the top: the right side is away from the block


def _wall_gap(k: int, gap_rs: float = 3.0, starts=None) -> Scenario:
    """One obstacle hanging from the top wall of a box, leaving a gap of gap_rs * r_s to the bottom wall."""
    ws = _box(-5, -2, 5, 2)
    wall = _box(-0.5, -2 + gap_rs * RS, 0.5, 2)
    ys = -2 + 0.5 * gap_rs * RS + 0.6 + np.arange(k) * 0.6
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    return Scenario(
        name=f"wall_gap_{k}",
        starts=np.concatenate([west, east]) if starts is None else starts,
        goals=np.concatenate([east, west]),
        safety_radius=RS,
        max_steps=3000,
        workspace=ws,
        obstacles=(wall,),
    )


def test_a_gap_between_an_obstacle_and_the_wall_is_a_passage():
    sc = _wall_gap(1)
    (p,) = find_passages(sc.obstacles, RS, 4 * RS, walls=sc.workspace)
    assert p.width == pytest.approx(3 * RS)
    assert find_passages(sc.obstacles, RS, 4 * RS) == []  # between obstacles only: none
    assert find_passages(_wall_gap(1, gap_rs=7.0).obstacles, RS, 4 * RS, walls=sc.workspace) == []


@pytest.mark.parametrize("k", [1, 2])
def test_robots_cross_a_one_lane_gap_at_the_wall(k):
    sim = bvcnav.Simulator(_wall_gap(k))
    assert sim._nav.passages is not None
    m = sim.run().metrics
    assert m["success"] and m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), warmup=st.integers(0, 20), steps=st.integers(1, 3), lane=st.sampled_from([0.0, 1.0]))
def test_congestion_routes_keep_every_robot_in_its_cell(controller, seed, warmup, steps, lane):
    """Random obstacle scenes, congestion routes (and lanes): each step lands inside the cell it started in."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(rng.integers(1, 4)):
        c = rng.uniform(-3, 3, 2)
        h = rng.uniform(0.3, 1.0, 2)
        obstacles.append(_box(c[0] - h[0], c[1] - h[1], c[0] + h[0], c[1] + h[1]))
    n = int(rng.integers(4, 10))
    pts = rng.uniform(-4.6, 4.6, (2 * n, 2))
    starts, goals = pts[:n], pts[n:]
    assume(_min_pair(starts) >= 2 * RS + 1e-3 and _min_pair(goals) >= 2 * RS + 1e-3)
    try:
        sc = Scenario(
            name="random_obstacles",
            starts=starts,
            goals=goals,
            safety_radius=RS,
            workspace=_box(-5, -5, 5, 5),
            obstacles=tuple(obstacles),
        )
    except ValueError:  # a start inside an obstacle, an unreachable goal, overlapping obstacles
        assume(False)
    opts = DeadlockOptions(route_congestion=8.0, route_lane_rs=lane)
    sim = bvcnav.Simulator(sc, controller, deadlock=opts)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)


@pytest.mark.parametrize(
    "bad", [{"route_congestion": -1.0}, {"route_cell_rs": 0.0}, {"route_same_direction": 1.5}, {"route_passes": 0}]
)
def test_route_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.route"):
        DeadlockOptions(**bad)
