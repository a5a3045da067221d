"""The compiled neighbour searches of the flow rules give the results of the k-d tree code they replaced.

The references below are the previous implementations (SciPy's cKDTree),
kept verbatim: the right-offset angles must be identical, the via points too
(both only compare distances with the same arithmetic; a tie at exactly the
k-th distance or at exactly the clearance is the only place they may differ,
and none of these inputs has one unless constructed, as the grid cases are).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from bvcnav import scenarios
from bvcnav.navigation.flow import _offset_one, right_offset_angles, right_offset_angles_until, via_points
from bvcnav.threads import set_threads

OFFSET = dict(clearance=0.6, horizon=20.0, max_angle=np.pi / 3, n_angles=4, k_neighbours=8)


def _offset_reference(p, steps, velocities, active, *, clearance, horizon, max_angle, n_angles, k_neighbours):
    """right_offset_angles before the compiled grid: cKDTree k nearest, then the same per-robot rule."""
    n = len(p)
    out = np.zeros(n)
    idx = np.flatnonzero(active)
    if len(idx) == 0 or n < 2:
        return out
    k = min(k_neighbours, n - 1)
    speed = float(np.linalg.norm(steps[idx], axis=1).max(initial=0.0))
    vmax = float(np.linalg.norm(velocities, axis=1).max(initial=0.0))
    reach = clearance + horizon * (speed + vmax)
    dist, nb = cKDTree(p).query(p[idx], k=k + 1, distance_upper_bound=reach)
    dist, nb = dist[:, 1:], nb[:, 1:]
    angles = np.linspace(0.0, max_angle, n_angles + 1)
    c, s = np.cos(angles), np.sin(angles)
    for m, i in enumerate(idx):
        near = nb[m][np.isfinite(dist[m])].astype(np.int64)
        a = _offset_one(i, p, steps, velocities, near, len(near), c, s, clearance**2, horizon)
        out[i] = angles[a]
    return out


def _via_reference(starts, goals, speed, clearance, min_crowd, max_offset_fraction=0.5):
    """via_points before the compiled crowd count: one cKDTree per sample."""
    s = np.asarray(starts, dtype=float)
    g = np.asarray(goals, dtype=float)
    n = len(s)
    out = np.full((n, 2), np.nan)
    rel = g - s
    length = np.hypot(rel[:, 0], rel[:, 1])
    if n < min_crowd or length.max(initial=0.0) <= 0:
        return out
    u = rel / np.where(length > 0, length, 1.0)[:, None]
    dt = clearance / (2 * speed)
    times = np.arange(1, int(np.ceil(length.max() / speed / dt))) * dt
    best = np.zeros(n, dtype=np.int64)
    when = np.zeros(n)
    for t in times:
        q = s + np.minimum(speed * t, length)[:, None] * u
        moving = speed * t < length
        count = cKDTree(q[moving]).query_ball_point(q, clearance, return_length=True)
        better = moving & (count > best)
        best = np.where(better, count, best)
        when = np.where(better, t, when)
    has = best >= min_crowd
    b = np.minimum(best * clearance / (2 * np.pi), max_offset_fraction * length)
    right = np.column_stack([u[:, 1], -u[:, 0]])
    at = s + (speed * when)[:, None] * u
    out[has] = at[has] + b[has, None] * right[has]
    return out


def _crowd(n, rng, spacing):
    p = rng.uniform(0, spacing * np.sqrt(n), (n, 2))
    return p, rng.normal(0, 0.1, (n, 2)), rng.normal(0, 0.1, (n, 2))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 400), spacing=st.sampled_from([0.5, 1.4, 5.0, 40.0]))
def test_offset_angles_equal_the_kdtree_rule(seed, n, spacing):
    rng = np.random.default_rng(seed)
    p, steps, vel = _crowd(n, rng, spacing)
    active = rng.random(n) < 0.8
    got = right_offset_angles(p, steps, vel, active, **OFFSET)
    np.testing.assert_array_equal(got, _offset_reference(p, steps, vel, active, **OFFSET))
    assert np.all((got >= 0) & (got <= OFFSET["max_angle"] + 1e-12))


@pytest.mark.parametrize("threads", [1, None])
def test_offset_angles_equal_the_kdtree_rule_on_a_ring_and_a_large_crowd(threads):
    """A ring (the circle scene: neighbours on a curve) and 3,000 robots (threaded chunks)."""
    rng = np.random.default_rng(3)
    ring = scenarios.circle(400, radius=80.0, seed=0)
    p = np.array(ring.starts)
    to_goal = ring.goals - p
    steps = 0.2 * to_goal / np.linalg.norm(to_goal, axis=1, keepdims=True)
    cases = [(p, steps, rng.normal(0, 0.05, p.shape))]
    cases.append(_crowd(3000, rng, 1.4))
    set_threads(threads)
    try:
        for p, steps, vel in cases:
            active = np.ones(len(p), dtype=bool)
            got = right_offset_angles(p, steps, vel, active, **OFFSET)
            np.testing.assert_array_equal(got, _offset_reference(p, steps, vel, active, **OFFSET))
    finally:
        set_threads(None)


def test_offset_angles_on_a_grid_take_the_nearest_by_distance_then_index():
    """A square grid has many neighbours at exactly the same distance: the rule still sees the k nearest."""
    g = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0)), -1).reshape(-1, 2) * 0.7
    steps = np.tile([0.2, 0.0], (len(g), 1))
    vel = -steps
    got = right_offset_angles(g, steps, vel, np.ones(len(g), dtype=bool), **OFFSET)
    want = _offset_reference(g, steps, vel, np.ones(len(g), dtype=bool), **OFFSET)
    # head-on rows: everyone sees a conflict straight ahead and turns right by the same rule
    np.testing.assert_array_equal(got, want)
    assert (got > 0).mean() > 0.9


@pytest.mark.parametrize(
    "make",
    [
        lambda: scenarios.circle(100, seed=0),
        lambda: scenarios.random(300, seed=2),
        lambda: scenarios.cross(),
    ],
)
def test_via_points_equal_the_kdtree_crowd_count(make):
    sc = make()
    got = via_points(sc.starts, sc.goals, sc.max_speed, 0.9, 4)
    want = _via_reference(sc.starts, sc.goals, sc.max_speed, 0.9, 4)
    np.testing.assert_array_equal(got, want)
    has = ~np.isnan(got[:, 0])
    # a via point lies to the right of the straight path (a crossing crowd turns one way)
    u = sc.goals[has] - sc.starts[has]
    w = got[has] - sc.starts[has]
    assert np.all(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0] <= 1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(4, 150))
def test_via_points_equal_the_kdtree_crowd_count_on_random_crossings(seed, n):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-10, 10, (n, 2))
    g = rng.uniform(-10, 10, (n, 2))
    still = rng.random(n) < 0.1  # robots already at their goal are no part of a crowd
    g[still] = s[still]
    np.testing.assert_array_equal(via_points(s, g, 1.0, 0.9, 3), _via_reference(s, g, 1.0, 0.9, 3))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 300))
def test_carrot_and_passed_via_kernels_equal_the_array_code(seed, n):
    """The via-point carrot and the passed-via test, compiled, against the array code they replaced."""
    from bvcnav.navigation.flow import carrot_targets, passed_via_points

    rng = np.random.default_rng(seed)
    p, nominal, via = (rng.uniform(-5, 5, (n, 2)) for _ in range(3))
    home = rng.random(n) < 0.1  # targets at the robot itself: distance 0
    nominal[home] = p[home]
    rows = rng.random(n) < 0.6
    reach = float(rng.uniform(0.01, 3.0))
    rel = nominal[rows] - p[rows]
    d = np.hypot(rel[:, 0], rel[:, 1])
    want = nominal.copy()
    want[rows] = p[rows] + rel * np.where(d > reach, reach / np.where(d > 0, d, 1.0), 1.0)[:, None]
    got = carrot_targets(p, nominal, rows, reach)
    np.testing.assert_array_equal(got, want)
    # a carrot never lies farther than reach from its robot
    assert np.all(np.hypot(*(got[rows] - p[rows]).T) <= reach * (1 + 1e-12))
    act = np.flatnonzero(rows)
    past = np.einsum("ij,ij->i", p[act] - via[act], nominal[act] - via[act]) >= 0
    near = np.hypot(*(p[act] - via[act]).T) <= reach
    want_done = np.zeros(n, dtype=bool)
    want_done[act[near | past]] = True
    np.testing.assert_array_equal(passed_via_points(p, via, nominal, rows, reach), want_done)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(0, 500))
def test_workspace_violation_count_equals_points_in_polygon(seed, n):
    from bvcnav.geometry.polygon import count_outside_halfplanes, points_in_polygon, polygon_halfplanes

    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 7))
    poly = np.column_stack([np.cos(ang), np.sin(ang)]) * 3.0
    pts = rng.uniform(-4, 4, (n, 2))
    want = int((~points_in_polygon(pts, poly, 1e-9)).sum())
    assert count_outside_halfplanes(pts, *polygon_halfplanes(poly), 1e-9) == want


@pytest.mark.parametrize("spread", [0.0, 1e-12, 1e-6])
def test_offset_angles_of_robots_on_a_line_equal_the_kdtree_rule(spread):
    """A row of robots (a bounding box of no area) and a far-off pair: no search runs away."""
    rng = np.random.default_rng(5)
    n = 60
    p = np.column_stack([np.arange(n) * 0.9, rng.uniform(-spread, spread, n)])
    p[-2:] += [1e4, 0.0]  # beyond every robot's reach
    steps = np.tile([0.2, 0.0], (n, 1))
    steps[::2] *= -1
    vel = steps.copy()
    active = np.ones(n, dtype=bool)
    got = right_offset_angles(p, steps, vel, active, **OFFSET)
    np.testing.assert_array_equal(got, _offset_reference(p, steps, vel, active, **OFFSET))
    assert (got > 0).any()  # the head-on pairs turn


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 300), spacing=st.sampled_from([0.5, 1.4, 5.0]))
def test_offset_angles_with_a_look_ahead_per_robot_equal_the_kdtree_rule(seed, n, spacing):
    """Per-robot horizons (the look-ahead until each robot's target): each robot's angle is the k-d tree
    rule's with its own horizon (a neighbour beyond the shorter reach cannot conflict within it)."""
    rng = np.random.default_rng(seed)
    p, steps, vel = _crowd(n, rng, spacing)
    active = rng.random(n) < 0.8
    horizons = rng.choice([0.5, 3.0, 20.0], n)
    opts = {k: v for k, v in OFFSET.items() if k != "horizon"}
    got = right_offset_angles_until(p, steps, vel, active, horizons, **opts)
    want = np.zeros(n)
    for h in np.unique(horizons):
        group = active & (horizons == h)
        want[group] = _offset_reference(p, steps, vel, group, horizon=float(h), **opts)[group]
    np.testing.assert_array_equal(got, want)
