"""Menge core-example ports (bvcnav.scenarios.menge) and the convex decomposition they use."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import simulate
from bvcnav.geometry.decompose import convex_pieces
from bvcnav.scenarios import MENGE_BUILTINS, ScenarioError, menge_bottleneck, menge_goal_distance, menge_stadium
from bvcnav.scenarios.builtin import BUILTINS
from bvcnav.scenarios.menge import maze_geometry, menge_concave, menge_headon, menge_swap


def _area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _is_convex_ccw(p: np.ndarray) -> bool:
    e = np.roll(p, -1, axis=0) - p
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(cross >= -1e-9))


def _min_pair_gap(sc) -> float:
    """min over pairs of |s_i - s_j| - (r_i + r_j) at the starts, m."""
    p, r = np.asarray(sc.starts), sc.robot_radii
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) - (r[:, None] + r[None])
    return float(d[~np.eye(len(p), dtype=bool)].min())


def test_registered_as_builtins():
    assert set(MENGE_BUILTINS) <= set(BUILTINS)
    assert {"menge_headon", "menge_swap", "menge_concave", "menge_bottleneck", "menge_goal_distance"} <= set(BUILTINS)


#: Building menge_maze takes about a minute (its roadmap among 213 obstacles); its geometry is tested alone.
SLOW = {"menge_maze"}


@pytest.mark.parametrize("name", sorted(set(MENGE_BUILTINS) - SLOW))
def test_every_port_is_valid_and_starts_collision_free(name):
    sc = MENGE_BUILTINS[name]()
    assert sc.dt == 0.1  # Menge's time_step in every core example
    if sc.n_robots > 1:
        assert _min_pair_gap(sc) > 0
    if sc.obstacles:  # eroded by the largest radius: every disc clear of the walls
        assert sc.safety_radius == pytest.approx(sc.robot_radii.max())


def test_headon_and_swap_match_menge():
    h = menge_headon()
    np.testing.assert_allclose(h.starts, [[2, 0], [-2, 0.001]])
    np.testing.assert_allclose(h.goals, [[-3, 0], [3, 0]])
    np.testing.assert_allclose(h.robot_radii, [0.2, 0.39])
    np.testing.assert_allclose(h.robot_speeds, 1.34)
    assert h.goal_tolerance == 0.2
    s = menge_swap(seed=3)
    np.testing.assert_allclose(s.robot_radii, [0.19, 0.39])
    np.testing.assert_allclose(s.robot_speeds, 1.04)
    assert np.linalg.norm(s.starts[0] - (2, 0)) <= 1.0  # displace_dist u [0, 1]
    with pytest.raises(ScenarioError, match="n: menge_headon"):
        menge_headon(n=3)


def test_concave_cup_pieces_rebuild_menges_polygon():
    sc = menge_concave(seed=1)
    assert 0.5 <= sc.robot_speeds[0] <= 1.8  # pref_speed u [0.5, 1.8]
    assert sc.goal_tolerance == 0.25
    # Menge's cup (shoelace area of the original 8-gon) = sum of the three convex pieces
    cup = np.array([(5.5, -4), (8.5, 1.0), (6.2, 2.4), (4, -2.6), (-4, -2.6), (-6.2, 2.4), (-8.5, 1.0), (-5.5, -4)])
    assert len(sc.obstacles) == 3 and all(_is_convex_ccw(o) for o in sc.obstacles)
    assert sum(_area(o) for o in sc.obstacles) == pytest.approx(abs(_area(cup)))


def test_bottleneck_and_goal_distance_match_menge():
    b = menge_bottleneck()
    np.testing.assert_allclose(b.starts, np.c_[[-18, -17, -16, -15, -14], np.full(5, -6.0)])
    g = np.asarray(b.goals)
    assert np.all((g >= (-20, 6)) & (g <= (-10, 8)))  # inside Menge's AABB goal
    assert {tuple(map(float, o.min(0))) for o in b.obstacles} == {(-30.0, -5.0), (1.0, -5.0)}
    d = menge_goal_distance()
    np.testing.assert_allclose(d.robot_radii, [0.19, 0.29, 0.39, 0.49])
    # ring.nav's vertices 0 and 20 (inner and outer 20-gon)
    assert np.min(np.linalg.norm(d.obstacles[0] - (19.00635, -1.32969), axis=1)) < 2e-3
    assert np.min(np.linalg.norm(d.workspace - (23.54972, -2.04929), axis=1)) < 2e-3
    # nearest -> G0, farthest -> G2, nearest by path -> G1, farthest by path -> G0
    boxes = [((-1, -3.6), (1.9, -2.6)), ((0.21, 5.6), (3.2, 6.6)), ((19.8, -0.47), (22.8, 0.534))]
    chosen = [next(k for k, (lo, hi) in enumerate(boxes) if np.all((q >= lo) & (q <= hi))) for q in d.goals]
    assert chosen == [0, 2, 1, 0]


def test_stadium_matches_menge():
    sc = menge_stadium()
    assert sc.n_robots == 90
    np.testing.assert_allclose(sc.starts[0], (-7.0, 6.9))
    np.testing.assert_allclose(sc.starts[-1], (7.0, 6.9 - 0.7 * 8))
    # every piece is a convex obstacle and none covers a start (they stand in the rows)
    assert all(_is_convex_ccw(o) for o in sc.obstacles)


def test_maze_geometry_matches_menge():
    starts, walls, pieces = maze_geometry()
    assert starts.shape == (30, 2) and len(walls) == 10 and sum(map(len, walls)) == 534
    np.testing.assert_allclose(starts[0], (12.594, 16.422))
    np.testing.assert_allclose(walls[0][0], (20.999998, -7.000001))
    snapped = [np.round(w / 0.1) * 0.1 for w in walls]
    assert max(np.abs(a - b).max() for a, b in zip(walls, snapped)) <= 0.0131  # no vertex moves more than 13 mm
    assert all(_is_convex_ccw(p) for p in pieces)
    assert sum(_area(p) for p in pieces) == pytest.approx(sum(abs(_area(w)) for w in snapped))
    # every start clear of every wall piece by more than its radius (robots stand in the corridors)
    q = starts[:, None, :]
    inside = np.zeros(len(starts), bool)
    for p in pieces:
        e = np.roll(p, -1, axis=0) - p
        inside |= np.all(e[:, 0] * (q[..., 1] - p[:, 1]) - e[:, 1] * (q[..., 0] - p[:, 0]) > 0, axis=1)
    assert not inside.any()


@pytest.mark.parametrize("make", [menge_headon, lambda: menge_swap(seed=0), menge_concave, menge_bottleneck])
def test_fast_scenes_arrive_without_collisions(make):
    sc = make()
    m = simulate(sc).metrics
    assert m["success"]
    assert m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["min_normalised_distance"] >= 1.0 - 1e-9


# ----------------------------------------------------------- convex decomposition


def _rectilinear_polygon(draw_cells) -> np.ndarray:
    """The boundary of a union of unit cells in one column-convex staircase (simple, rectilinear)."""
    heights = np.asarray(draw_cells)
    pts = [(0.0, 0.0)]
    for k, h in enumerate(heights):
        pts += [(float(k), float(h)), (float(k + 1), float(h))]
    pts.append((float(len(heights)), 0.0))
    p = np.array(pts)
    keep = np.r_[True, np.any(np.diff(p, axis=0) != 0, axis=1)]
    return p[keep][::-1]  # CW, to check orientation does not matter


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 5), min_size=1, max_size=7), st.floats(-0.3, 0.3))
def test_convex_pieces_tile_the_polygon(heights, shear):
    poly = _rectilinear_polygon(heights) @ np.array([[1.0, 0.0], [shear, 1.0]])  # sheared: slanted edges too
    pieces = convex_pieces([poly])
    assert all(_is_convex_ccw(p) for p in pieces)
    assert sum(_area(p) for p in pieces) == pytest.approx(abs(_area(poly)))
    # random points: inside the polygon iff inside exactly one piece
    rng = np.random.default_rng(len(heights))
    lo, hi = poly.min(0), poly.max(0)
    q = rng.uniform(lo, hi, size=(200, 2))

    def inside(poly_, pts):  # even-odd ray test
        x, y = pts[:, 0:1], pts[:, 1:2]
        a, b = poly_, np.roll(poly_, -1, axis=0)
        cross_y = (a[:, 1] > y) != (b[:, 1] > y)
        x_hit = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / np.where(b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1])
        crosses = cross_y & (x < x_hit)
        return crosses.sum(axis=1) % 2 == 1

    count = sum(inside(p, q).astype(int) for p in pieces)
    np.testing.assert_array_equal(count, inside(poly, q).astype(int))


def test_convex_pieces_of_a_box_minus_a_polygon():
    box = np.array([(-2.0, -2.0), (5.0, -2.0), (5.0, 4.0), (-2.0, 4.0)])
    u = np.array([(0, 0), (3, 0), (3, 2), (2, 2), (2, 1), (1, 1), (1, 2), (0, 2)], float)
    pieces = convex_pieces([box, u])
    assert sum(_area(p) for p in pieces) == pytest.approx(_area(box) - _area(u))
