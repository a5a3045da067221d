"""Roundabout rings that fit (navigation/ring_fit.py).

Safety: the rule only chooses which robots follow a roundabout path (targets), so every
step of geometric, mpc and ilqr keeps each robot in its buffered Voronoi cell and every
pair ``>= r_i + r_j`` apart (Zhou et al. 2017, Theorem 1).
Progress: a dense ring of mixed radii (Menge's circle, scaled down) swaps in under 2x its
straight-line time in two roundabout lanes; on one capped roundabout it took 4.4-5.3x.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, scenarios, simulate
from bvcnav.navigation.navigator import Navigator
from bvcnav.navigation.ring_fit import lane_counts, ring_slowdowns, ring_spacing, ring_speed_fractions, via_offsets

from .stepchecks import inside


def dense_ring(n: int, seed: int, spacing: float = 0.54, jitter: float = 0.0, max_steps: int = 1500) -> Scenario:
    """Menge's circle at its own density (``spacing`` m between neighbours) for ``n`` robots of radius 0.15-0.25 m."""
    rng = np.random.default_rng(seed)
    radius = n * spacing / (2 * np.pi)
    a = 2 * np.pi * np.arange(n) / n + jitter * rng.uniform(-1, 1, n) / n
    starts = radius * np.c_[np.cos(a), np.sin(a)]
    radii = rng.uniform(0.15, 0.25, n)
    return Scenario(
        name="dense_ring",
        starts=starts,
        goals=-starts,
        dt=0.1,
        safety_radius=float(radii.min()),
        max_speed=1.3,
        goal_tolerance=0.1,
        max_steps=max_steps,
        radii=radii,
    )


def straight_steps(sc: Scenario) -> float:
    return float(np.linalg.norm(np.asarray(sc.goals) - sc.starts, axis=1).max() / (sc.max_speed * sc.dt))


def test_ring_spacing_and_speed_fractions():
    assert ring_spacing(0.2, 2.0, 0.1) == pytest.approx(0.6)
    assert ring_spacing(0.1, 2.0, 0.1, radii=np.array([0.1, 0.3], dtype=np.float32)) == pytest.approx(0.6)
    # a disc of the full radius: full speed; capped to 0.8 of it: (0.48 - 0.4) / 0.2 = 0.4
    f = ring_speed_fractions([3.0, 2.4, 1.0], [3.0, 3.0, 0.0], 0.6, 0.4, 0.1)
    assert f == pytest.approx([1.0, 0.4, 1.0])
    assert ring_slowdowns([1.0, 1.0], [2.0, 2.0], [1.0, 1.0], [1.0, 0.0]).tolist() == [0.0, np.inf]


def test_via_offsets_accept_any_array_like_without_changing_it():
    s = np.array([[0.0, 0.0], [0.0, 1.0]])
    g = np.array([[4.0, 0.0], [0.0, 5.0]])
    v = np.array([[2.0, -1.5], [np.nan, np.nan]])
    for arr in (s, g, v):
        arr.setflags(write=False)
    b = via_offsets(s, g, v)
    assert b.tolist() == [1.5, 0.0]  # 1.5 m to the right of the first line; no via point
    assert via_offsets(s.tolist(), g.astype(np.float32), v[:, ::1]).tolist() == [1.5, 0.0]


def test_dense_mixed_ring_alternates_two_lanes_uniform_circle_keeps_its_paths():
    sc = dense_ring(32, 0)
    nav = Navigator(sc, DeadlockOptions())
    assert nav.paths is not None and nav._path_active.all()
    rho = nav.paths.radius
    # neighbours on the ring alternate between the outer lane and one full-speed spacing inside it
    spacing = 2 * np.mean(sc.radii) + 2 * sc.max_speed * sc.dt
    assert np.allclose(rho[0::2], rho[0]) and np.allclose(rho[1::2], rho[1])
    assert abs(abs(rho[0] - rho[1]) - spacing) < 1e-9
    # one lane: too slow, the robots keep their via points instead
    one = Navigator(sc, DeadlockOptions(roundabout_lanes=1))
    assert not one._path_active.any() and one._via_active.all()
    off = Navigator(sc, DeadlockOptions(roundabout_max_slowdown=np.inf))
    assert off._path_active.all() and np.allclose(off.paths.radius, off.paths.radius[0])
    # Guo & Zuo's circle: its disc is not capped, every robot keeps its roundabout unchanged
    circle = scenarios.circle(100, perturbation=0.1, seed=0, center_radius=None)
    a = Navigator(circle, DeadlockOptions())
    b = Navigator(circle, DeadlockOptions(roundabout_max_slowdown=np.inf))
    assert a.paths is not None and b.paths is not None and a._path_active.all()
    assert (a._path_active == b._path_active).all() and (a.paths.radius == b.paths.radius).all()


def test_lane_counts_fill_inner_lanes_only_as_needed():
    rho = np.array([7.7, 7.7, 7.7, 1.0], dtype=np.float32)
    rho.setflags(write=False)
    # one 7.7 m lane holds 73 robots at 0.66 m, two hold 140; a 1 m disc has no room inside
    assert lane_counts(rho, [60, 100, 400, 100], 0.66, 3).tolist() == [1, 2, 3, 1]
    assert rho.tolist() == np.float32([7.7, 7.7, 7.7, 1.0]).tolist()


@pytest.mark.parametrize("seed", [0, 3])
def test_dense_mixed_ring_swaps_in_under_twice_its_straight_line(seed):
    sc = dense_ring(32, seed)
    res = simulate(sc)
    m = res.metrics
    assert m["success"] and m["collisions"] == 0
    assert m["min_normalised_distance"] >= 1 - 1e-9
    # 185 / 222 steps on one capped roundabout (4.4x / 5.3x the bound); 109 / 108 on via
    # points (2.6x); 68 / 70 in two lanes (1.6x)
    assert m["steps"] <= 2.0 * straight_steps(sc)


def test_slowdown_limit_is_validated():
    with pytest.raises(ValueError, match="deadlock.roundabout_max_slowdown"):
        DeadlockOptions(roundabout_max_slowdown=-0.5)
    with pytest.raises(ValueError, match="deadlock.roundabout_max_slowdown"):
        DeadlockOptions(roundabout_max_slowdown=float("nan"))


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(8, 18),
    seed=st.integers(0, 2**16),
    spacing=st.floats(0.5, 0.6),
    jitter=st.floats(0.0, 0.3),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
    steps=st.integers(1, 3),
)
def test_ring_rule_keeps_every_robot_in_its_cell(n, seed, spacing, jitter, controller, steps):
    sc = dense_ring(n, seed, spacing=spacing, jitter=jitter)
    sim = bvcnav.Simulator(sc, controller=controller)
    r = np.asarray(sc.radii)
    need = (r[:, None] + r[None])[np.triu_indices(n, 1)]
    for _ in range(steps):
        before = sim.cells
        nxt = np.array(sim.step())
        for i in range(n):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, nxt[i]), (controller, i)
        d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2)[np.triu_indices(n, 1)]
        assert (d >= need - 1e-9).all(), controller


def test_crowd_labels_join_close_crowd_points_and_keep_far_ones_apart():
    from bvcnav.navigation.ring_fit import crowd_labels

    m = np.zeros((2000, 2))  # a symmetric ring: every crowd point at the centre (one square, no N^2 pairs)
    m[1000:] = [[10.0, 0.0]]
    m[1999] = [10.3, 0.2]  # within the clearance of the second crowd, across a square edge
    m.setflags(write=False)
    label = crowd_labels(m, 0.5)
    assert len(np.unique(label[:1000])) == 1 and len(np.unique(label[1000:])) == 1
    assert label[0] != label[1000]
