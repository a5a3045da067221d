"""Roundabout paths around predicted crowds, and the target-limited conflict look-ahead.

Safety: the rules only move targets, so BVC controllers still land every robot
inside the cell it started the step in. Progress: a ring swap finishes near
its path length, the intersection is not slowed by the look-ahead.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, scenarios, simulate
from bvcnav.navigation import Navigator
from bvcnav.navigation.flow import right_offset_angles, right_offset_angles_until, roundabout_paths, via_points

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
#: Low crowd thresholds so that two to five robots already get roundabout paths.
SMALL_CROWDS = DeadlockOptions(via_min_crowd=2, roundabout_min_crowd=2)


coords = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
points = st.lists(st.tuples(coords, coords), min_size=2, max_size=5)


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(starts=points, seed=st.integers(0, 2**16), steps=st.integers(1, 4), bounded=st.booleans())
def test_roundabout_targets_keep_every_robot_in_its_cell(controller, starts, seed, steps, bounded):
    p = np.array(starts, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(d.min() >= 2 * RS + 1e-6)
    goals = -p[np.random.default_rng(seed).permutation(len(p))] * 1.5  # crossing swaps: crowds predicted
    gd = np.linalg.norm(goals[:, None] - goals[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(gd.min() >= 2 * RS + 1e-6)
    ws = [[-4.0, -4.0], [4.0, -4.0], [4.0, 4.0], [-4.0, 4.0]] if bounded else None
    sc = Scenario(name="prop", starts=p, goals=goals, safety_radius=RS, workspace=ws)
    sim = bvcnav.Simulator(sc, controller, deadlock=SMALL_CROWDS)
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)


def test_ring_paths_go_round_the_crowd_counter_clockwise_outside_its_disc():
    sc = scenarios.circle(60, radius=12.0, perturbation=0.0, center_radius=None)
    s, g = np.asarray(sc.starts), np.asarray(sc.goals)
    c = 2 * RS + 2.5 * 0.2
    paths = roundabout_paths(s, g, via_points(s, g, 1.0, c, 4), radius_scale=0.8)
    assert paths.active.all()
    rows = np.arange(len(s))
    rho = paths.radius
    # 60 robots spaced 0.8 c on that circle
    assert rho.min() >= 0.8 * 60 * c / (2 * np.pi) - 1e-9
    sig = np.linspace(0, 1, 400)[:, None] * paths.length[None]
    pts = np.stack([paths.point(si, rows) for si in sig])  # (400, N, 2)
    np.testing.assert_allclose(pts[0], s, atol=1e-9)
    np.testing.assert_allclose(pts[-1], g, atol=1e-9)
    assert (np.linalg.norm(np.diff(pts, axis=0), axis=2) <= paths.length / 399 + 1e-9).all()  # continuous
    assert (np.linalg.norm(pts - paths.centre, axis=2) >= rho - 1e-9).all()  # never inside the disc
    a, b = pts[1:-1] - pts[:-2], pts[2:] - pts[1:-1]
    turn = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    assert (turn >= -1e-9).all()  # counter-clockwise: the crowd stays on the left
    ds, dg = np.linalg.norm(s - paths.centre, axis=1), np.linalg.norm(g - paths.centre, axis=1)
    want = np.sqrt(ds**2 - rho**2) + np.sqrt(dg**2 - rho**2) + rho * (np.pi - np.arccos(rho / ds) - np.arccos(rho / dg))
    np.testing.assert_allclose(paths.length, want, rtol=1e-9)
    for si in sig[::37]:
        np.testing.assert_allclose(paths.project(paths.point(si, rows), rows), si, atol=1e-6)


def test_paths_that_would_leave_the_workspace_fall_back_to_via_points():
    # A hallway 6 r_s wide: no roundabout fits, the robots keep their via points.
    w = 6 * RS
    x = np.array([4.6, 4.1])
    starts = np.concatenate([np.column_stack([-x, [-0.3, 0.3]]), np.column_stack([x, [0.3, -0.3]])])
    goals = np.concatenate([np.column_stack([x, [-0.3, 0.3]]), np.column_stack([-x, [0.3, -0.3]])])
    sc = Scenario(
        name="hall", starts=starts, goals=goals, workspace=[[-5, -w / 2], [5, -w / 2], [5, w / 2], [-5, w / 2]]
    )
    nav = Navigator(sc, DeadlockOptions(via_min_crowd=2, roundabout_min_crowd=2))
    assert not nav._path_active.any()


def test_circle_40_finishes_near_its_path_length():
    sc = scenarios.circle(40, radius=8.0, seed=1, center_radius=None)
    m = simulate(sc).metrics
    bound = np.linalg.norm(np.asarray(sc.goals) - sc.starts, axis=1).max() / sc.max_speed
    assert m["success"] and m["collisions"] == 0 and m["robots_ever_stuck"] == 0
    # measured 1.22-1.23 (seeds 0-2; the path is 1.21x the diameter), 1.67-1.80 before the roundabout
    assert m["makespan_s"] <= 1.35 * bound


def test_intersection_is_not_slowed_by_conflicts_past_the_center_region():
    sc = scenarios.intersection()
    m = simulate(sc).metrics
    assert m["success"] and m["collisions"] == 0
    assert m["steps"] <= 45  # 40 measured; 51 when the look-ahead ran past the region's rim


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 40))
def test_equal_horizons_give_the_plain_right_offset(seed, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3, 3, (n, 2))
    steps = rng.normal(0, 0.2, (n, 2))
    vel = rng.normal(0, 0.2, (n, 2))
    active = rng.random(n) < 0.8
    args = dict(clearance=0.6, max_angle=np.pi / 3, n_angles=4, k_neighbours=8)
    want = right_offset_angles(p, steps, vel, active, horizon=20.0, **args)
    got = right_offset_angles_until(p, steps, vel, active, np.full(n, 20.0), **args)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("bad", [dict(roundabout_gap_steps=0.0), dict(roundabout_max_fraction=1.0), dict(roundabout=1)])
def test_roundabout_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.roundabout"):
        DeadlockOptions(**bad)
