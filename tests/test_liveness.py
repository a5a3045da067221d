"""Liveness rules of the navigation layer: predictive right offset and right-offset via points.

Safety: the rules only move targets, so every BVC controller still lands each
robot inside its own cell. Progress: symmetric scenes finish sooner and
without robots getting stuck.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, scenarios, simulate
from bvcnav.navigation import Navigator
from bvcnav.navigation.flow import first_conflict_times, right_offset_angles, via_points

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
#: Controllers whose step must stay in the cell (bare baselines carry no guarantee).
BVC_CONTROLLERS = [c for c in bvcnav.available_controllers() if c in ("geometric", "mpc", "ilqr") or "+shield" in c]
RULES = [
    DeadlockOptions(),
    DeadlockOptions(right_offset=True, via_offset=False),
    DeadlockOptions(right_offset=False, via_offset=True, via_min_crowd=2),
]


coords = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
points = st.lists(st.tuples(coords, coords), min_size=2, max_size=5)


@pytest.mark.parametrize("controller", BVC_CONTROLLERS)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(starts=points, seed=st.integers(0, 2**16), rules=st.sampled_from(RULES), steps=st.integers(1, 3))
def test_new_rules_keep_every_robot_in_its_cell(controller, starts, seed, rules, steps):
    p = np.array(starts, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(d.min() >= 2 * RS + 1e-6)
    goals = -p[np.random.default_rng(seed).permutation(len(p))] * 1.5  # crossing swaps: conflicts predicted
    gd = np.linalg.norm(goals[:, None] - goals[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(gd.min() >= 2 * RS + 1e-6)
    sim = bvcnav.Simulator(Scenario(name="prop", starts=p, goals=goals, safety_radius=RS), controller, deadlock=rules)
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)


@settings(max_examples=50, deadline=None)
@given(
    d=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    r=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
    c=st.floats(0.1, 2.0),
)
def test_first_conflict_time_matches_sampling(d, r, c):
    d, r = np.array(d), np.array(r)
    t = first_conflict_times(d, r, c, 10.0)
    ts = np.linspace(0, 10, 20001)
    close = np.linalg.norm(d + ts[:, None] * r, axis=1) < c
    if np.linalg.norm(d) < c:
        assert t == (0.0 if d @ r < 0 else np.inf)
    elif close.any():
        assert abs(t - ts[np.argmax(close)]) <= 1e-3 + 1e-9
    else:
        assert t == np.inf or abs(np.linalg.norm(d + t * r) - c) < 1e-6  # tangent within the sampling gap


def test_head_on_pair_both_turn_clockwise():
    p = np.array([[-2.0, 0.0], [2.0, 0.0]])
    steps = np.array([[0.2, 0.0], [-0.2, 0.0]])
    a = right_offset_angles(
        p, steps, steps, np.ones(2, bool), clearance=0.6, horizon=20, max_angle=np.pi / 3, n_angles=4, k_neighbours=4
    )
    assert (a > 0).all() and a[0] == a[1]


def test_via_points_of_a_ring_turn_every_robot_right_onto_a_wide_circle():
    sc = scenarios.circle(100, perturbation=0.0, center_radius=None)
    v = via_points(sc.starts, sc.goals, 1.0, 0.9, 4)
    assert np.isfinite(v).all()
    u = np.asarray(sc.goals) - sc.starts
    off = v - sc.starts
    assert ((u[:, 0] * off[:, 1] - u[:, 1] * off[:, 0]) < 0).all()  # every via point right of the path
    radius = np.linalg.norm(v, axis=1)
    # 100 robots spaced by the clearance on that circle: circumference >= 100 * 0.9 m
    assert radius.min() >= 100 * 0.9 / (2 * np.pi) - 0.5


def test_lone_robot_gets_no_via_point_and_no_offset():
    sc = Scenario(name="one", starts=[[0.0, 0.0], [5.0, 5.0]], goals=[[3.0, 0.0], [5.0, 8.0]])
    nav = Navigator(sc, DeadlockOptions())
    assert np.isnan(nav.via).all()
    # no offset: each target lies on the straight line to the goal (the open carrot pulls it to
    # open_carrot_steps ahead on that line, bvcnav.navigation.open_carrot)
    p, g = np.asarray(sc.starts), np.asarray(sc.goals)
    a, rel = nav.targets(p) - p, g - p
    np.testing.assert_allclose(a[:, 0] * rel[:, 1] - a[:, 1] * rel[:, 0], 0.0, atol=1e-12)
    assert (np.einsum("ij,ij->i", a, rel) > 0).all()
    assert np.array_equal(Navigator(sc, DeadlockOptions(open_carrot_steps=0.0)).targets(p), sc.goals)


@pytest.mark.parametrize("name", ["head_on", "circle_sym_16"])
def test_symmetric_scenes_finish_without_anyone_stuck(name):
    if name == "head_on":
        sc = Scenario(name=name, starts=[[-3.0, 0.0], [3.0, 0.0]], goals=[[3.0, 0.0], [-3.0, 0.0]])
    else:
        sc = scenarios.circle(16, radius=4.0, perturbation=0.0, center_radius=None)
    res = simulate(sc)
    m = res.metrics
    assert m["success"] and m["collisions"] == 0 and m["robots_ever_stuck"] == 0
    off = simulate(sc, deadlock=dict(right_offset=False, via_offset=False)).metrics
    assert m["steps"] < off["steps"]


def test_circle_100_makespan_within_1_75_of_straight_line():
    sc = scenarios.circle(100, center_radius=None)
    m = simulate(sc).metrics
    bound = np.linalg.norm(np.asarray(sc.goals) - sc.starts, axis=1).max() / sc.max_speed
    assert m["success"] and m["collisions"] == 0
    assert m["makespan_s"] <= 1.75 * bound  # 1.67 measured; ORCA 1.50 on the same scene


@pytest.mark.parametrize(
    "bad",
    [
        dict(offset_clearance_rs=2.0),
        dict(offset_max_deg=120.0),
        dict(via_gap_steps=0.0),
        dict(offset_angles=0),
        dict(yield_radius_rs=-1.0),
        dict(right_offset=1),
    ],
)
def test_new_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock."):
        DeadlockOptions(**bad)


def test_lengths_scale_with_the_safety_radius():
    base = scenarios.random(10, seed=1)
    big = base.replace(
        starts=np.asarray(base.starts) * 10,
        goals=np.asarray(base.goals) * 10,
        safety_radius=2.0,
        workspace=np.asarray(base.workspace) * 10,
    )
    a, b = Navigator(base, DeadlockOptions()), Navigator(big, DeadlockOptions())
    assert b._yield_radius == pytest.approx(10 * a._yield_radius)
    assert b._yield_distance == pytest.approx(10 * a._yield_distance)


def _right_offset_reference(p, steps, velocities, active, clearance, horizon, max_angle, n_angles, k_neighbours):
    """The array form of the rule (the compiled kernel must choose the same angles)."""
    from scipy.spatial import cKDTree

    from bvcnav.navigation.flow import first_conflict_times

    n = len(p)
    out = np.zeros(n)
    idx = np.flatnonzero(active)
    k = min(k_neighbours, n - 1)
    reach = clearance + horizon * (np.linalg.norm(steps[idx], axis=1).max() + np.linalg.norm(velocities, axis=1).max())
    dist, nb = cKDTree(p).query(p[idx], k=k + 1, distance_upper_bound=reach)
    dist, nb = dist[:, 1:], nb[:, 1:]
    valid = np.isfinite(dist)
    nb = np.where(valid, nb, 0)
    d = p[nb] - p[idx, None, :]
    angles = np.linspace(0.0, max_angle, n_angles + 1)
    c, s = np.cos(angles), np.sin(angles)
    si = steps[idx]
    cand = np.stack([c * si[:, :1] + s * si[:, 1:], -s * si[:, :1] + c * si[:, 1:]], axis=-1)
    r = velocities[nb][:, None, :, :] - cand[:, :, None, :]
    t = np.where(valid[:, None, :], first_conflict_times(d[:, None], r, clearance, horizon), np.inf).min(axis=2)
    free = t > horizon
    out[idx] = angles[np.where(free.any(axis=1), np.argmax(free, axis=1), np.argmax(t, axis=1))]
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(2, 60))
def test_compiled_right_offset_chooses_the_reference_angles(seed, n):
    from bvcnav.navigation.flow import right_offset_angles

    rng = np.random.default_rng(seed)
    p = rng.uniform(-3, 3, (n, 2))
    steps = rng.normal(0, 0.2, (n, 2))
    vel = rng.normal(0, 0.2, (n, 2))
    active = rng.random(n) < 0.8
    if not active.any():
        active[0] = True
    args = dict(clearance=0.6, horizon=20.0, max_angle=np.pi / 3, n_angles=4, k_neighbours=8)
    got = right_offset_angles(p, steps, vel, active, **args)
    want = _right_offset_reference(p, steps, vel, active, 0.6, 20.0, np.pi / 3, 4, 8)
    np.testing.assert_array_equal(got, want)
