"""The right offset's opt-in rules: hysteresis, crossing neighbours passed behind, roundabout followers.

Oracles: with every rule off the angles are those of the default kernel
(bit-identical); hysteresis keeps an angle only within its margin of the best
penalty (brute force over the candidates); a crossing neighbour that reaches
the crossing first and moves to the robot's right turns it counter-clockwise.
Safety: the rules only move targets, so every step of geometric, mpc and ilqr
stays in its buffered Voronoi cell (Zhou et al. 2017, Lemma 1).
Progress: CrowdNav square crossings (unseen seeds) all arrive.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, scenarios, simulate
from bvcnav.navigation.flow import first_conflict_times, right_offset_angles

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
KW = dict(clearance=0.6, horizon=20.0, max_angle=np.pi / 3, n_angles=4, k_neighbours=8)
RULES = dict(offset_on_paths=True, offset_behind_deg=45.0, offset_hysteresis_steps=0.5)


def _crowd(seed: int, n: int):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-2, 2, (n, 2))
    steps = rng.normal(size=(n, 2))
    steps *= 0.2 / np.linalg.norm(steps, axis=1, keepdims=True)
    vel = rng.normal(size=(n, 2)) * 0.1
    return p, steps, vel, np.ones(n, dtype=bool)


def _costs(p, steps, vel, i, w):
    """(C,) RVO penalty of every candidate angle of robot ``i`` (all other robots, last steps)."""
    angles = np.linspace(0.0, KW["max_angle"], KW["n_angles"] + 1)
    others = [j for j in range(len(p)) if j != i]
    out = []
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        turned = np.array([[c, s], [-s, c]]) @ steps[i]
        t = first_conflict_times(p[others] - p[i], vel[others] - turned, KW["clearance"], KW["horizon"]).min()
        conflict = 0.0 if t > KW["horizon"] else (np.inf if t <= 0 else w / t)
        out.append(np.linalg.norm(steps[i] - turned) + conflict)
    return angles, np.array(out)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 9))
def test_rules_off_give_the_default_angles(seed, n):
    p, steps, vel, active = _crowd(seed, n)
    a = right_offset_angles(p, steps, vel, active, penalty=0.4, **KW)
    b = right_offset_angles(p, steps, vel, active, penalty=0.4, previous=np.full(n, np.pi / 3), hysteresis=0.0, **KW)
    np.testing.assert_array_equal(a, b)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 9), h=st.sampled_from([0.05, 0.2, 1.0]))
def test_hysteresis_keeps_the_previous_angle_only_within_its_margin(seed, n, h):
    p, steps, vel, active = _crowd(seed, n)
    w = 0.4
    prev = np.random.default_rng(seed).integers(0, KW["n_angles"] + 1, n) * KW["max_angle"] / KW["n_angles"]
    a = right_offset_angles(p, steps, vel, active, penalty=w, previous=prev, hysteresis=h, **KW)
    fresh = right_offset_angles(p, steps, vel, active, penalty=w, **KW)
    for i in range(n):
        angles, cost = _costs(p, steps, vel, i, w)
        k_prev = int(np.argmin(np.abs(angles - prev[i])))
        best = cost.min()
        if np.isfinite(best) and cost[k_prev] <= best + h - 1e-12:
            assert a[i] == pytest.approx(prev[i])
        elif not np.isfinite(best) or cost[k_prev] > best + h + 1e-12:
            assert a[i] == pytest.approx(fresh[i])


def test_a_crossing_neighbour_that_arrives_first_is_passed_behind():
    # robot 0 heads east; robot 1 comes from its left (north), crossing southwards, and reaches the crossing first
    p = np.array([[0.0, 0.0], [1.0, 0.8]])
    steps = np.array([[0.2, 0.0], [0.0, -0.2]])
    vel = steps.copy()
    off = right_offset_angles(p, steps, vel, np.array([True, False]), penalty=0.4, **KW)
    on = right_offset_angles(p, steps, vel, np.array([True, False]), penalty=0.4, behind_deg=45.0, **KW)
    assert off[0] >= 0 and on[0] < 0  # counter-clockwise: towards where robot 1 comes from
    # mirrored (robot 1 from the right, northwards): the right offset already passes behind it
    q = p * [1, -1]
    s = steps * [1, -1]
    mirrored = right_offset_angles(q, s, s, np.array([True, False]), penalty=0.4, behind_deg=45.0, **KW)
    assert mirrored[0] >= 0


def test_a_head_on_pair_keeps_right_with_behind_on():
    p = np.array([[0.0, 0.0], [1.5, 0.05]])
    steps = np.array([[0.2, 0.0], [-0.2, 0.0]])
    a = right_offset_angles(p, steps, steps, np.ones(2, dtype=bool), penalty=0.4, behind_deg=45.0, **KW)
    b = right_offset_angles(p, steps, steps, np.ones(2, dtype=bool), penalty=0.4, **KW)
    np.testing.assert_array_equal(a, b)  # not a crossing: both keep right, as without the rule
    assert (a > 0).all()


coords = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    starts=st.lists(st.tuples(coords, coords), min_size=3, max_size=7),
    seed=st.integers(0, 2**16),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_offset_rules_keep_every_robot_in_its_cell(starts, seed, controller):
    p = np.array(starts, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(d.min() >= 2 * RS + 1e-6)
    goals = -p[np.random.default_rng(seed).permutation(len(p))] * 2.0
    gd = np.linalg.norm(goals[:, None] - goals[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(gd.min() >= 2 * RS + 1e-6)
    sc = Scenario(name="crowd", starts=p, goals=goals, safety_radius=RS)
    sim = bvcnav.Simulator(sc, controller=controller, deadlock=DeadlockOptions(**RULES))
    assert_steps_stay_in_cells(sim, 3, RS, label=controller)


@pytest.mark.parametrize("n, seed", [(20, 3), (30, 5)])
def test_square_crossings_on_unseen_seeds_arrive_with_the_rules(n, seed):
    sc = scenarios.crowdnav_square(n, seed=seed)
    res = simulate(sc, deadlock=DeadlockOptions(offset_on_paths=True, offset_behind_deg=45.0))
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    bound = np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1).max() / (sc.max_speed * sc.dt)
    # measured: 55 steps (1.22 x the bound) and 91 (2.01 x; ORCA 73) with the rules
    assert res.metrics["steps"] <= 2.2 * bound


@pytest.mark.parametrize(
    "bad", [dict(offset_hysteresis_steps=-1.0), dict(offset_behind_deg=90.0), dict(offset_behind_deg=float("nan"))]
)
def test_offset_rule_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.offset_"):
        DeadlockOptions(**bad)
