"""The right offset in dense crowds: RVO penalty and priority by remaining distance (flow.py, "Crowds").

Oracle: the penalised angle equals a brute-force argmin of ``w / t + |s - R(-a) s|``
over the candidate angles with :func:`first_conflict_times` (all pairs).
Safety: the rules only move targets, so one step keeps every robot in its cell.
Progress: dense random crowds finish close to the straight-line bound.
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
KW = dict(clearance=0.6, horizon=20.0, max_angle=np.pi / 3, n_angles=4)
OLD_RULE = dict(offset_penalty_steps=0.0, offset_priority_steps=np.inf, offset_reciprocal_steps=0.0)


def _penalised_reference(p, steps, vel, active, w, rank=None, margin=np.inf, reciprocal=0.0):
    """Every pair, every angle: argmin of w / t + |s - R(-a) s| (smallest angle on ties)."""
    r = np.zeros(len(p)) if rank is None else rank
    angles = np.linspace(0.0, KW["max_angle"], KW["n_angles"] + 1)
    out = np.zeros(len(p))
    for i in np.flatnonzero(active):
        others = [j for j in range(len(p)) if j != i and (rank is None or rank[j] >= rank[i] - margin)]
        costs = []
        for a in angles:
            c, s = np.cos(a), np.sin(a)
            rot = np.array([[c, s], [-s, c]])  # R(-a)
            turned = rot @ steps[i]
            turns = [reciprocal > 0 and active[j] and abs(r[j] - r[i]) <= reciprocal for j in others]
            moves = np.array([rot @ steps[j] if tj else vel[j] for j, tj in zip(others, turns)]).reshape(-1, 2)
            t = first_conflict_times(p[others] - p[i], moves - turned, KW["clearance"], KW["horizon"])
            t_min = t.min(initial=np.inf)
            conflict = 0.0 if t_min > KW["horizon"] else (np.inf if t_min <= 0 else w / t_min)
            costs.append(np.linalg.norm(steps[i] - turned) + conflict)
        out[i] = angles[int(np.argmin(costs))]
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 9), w=st.sampled_from([0.1, 0.4, 1.0]))
def test_penalised_angles_match_the_brute_force_argmin(seed, n, w):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-2.0, 2.0, (n, 2))
    steps = rng.uniform(-0.2, 0.2, (n, 2))
    vel = steps + rng.uniform(-0.05, 0.05, (n, 2))
    active = rng.random(n) < 0.8
    rank = rng.uniform(0, 3, n)
    # k_neighbours = n - 1: the kernel sees every pair, like the reference
    got = right_offset_angles(p, steps, vel, active, k_neighbours=n - 1, penalty=w, **KW)
    np.testing.assert_allclose(got, _penalised_reference(p, steps, vel, active, w), atol=1e-12)
    kw = dict(k_neighbours=n - 1, penalty=w, rank=rank, rank_margin=0.5, **KW)
    got = right_offset_angles(p, steps, vel, active, **kw)
    np.testing.assert_allclose(got, _penalised_reference(p, steps, vel, active, w, rank, 0.5), atol=1e-12)
    got = right_offset_angles(p, steps, vel, active, reciprocal=0.4, **kw)
    want = _penalised_reference(p, steps, vel, active, w, rank, 0.5, reciprocal=0.4)
    np.testing.assert_allclose(got, want, atol=1e-12)
    # a penalty per robot: rows without one keep the smallest conflict-free angle
    per = np.where(rng.random(n) < 0.5, w, 0.0)
    got = right_offset_angles(p, steps, vel, active, k_neighbours=n - 1, penalty=per, **KW)
    plain = right_offset_angles(p, steps, vel, active, k_neighbours=n - 1, **KW)
    want = np.where(per > 0, _penalised_reference(p, steps, vel, active, w), plain)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_a_far_conflict_buys_a_small_turn_an_imminent_one_a_large_one():
    steps = np.array([[0.2, 0.0], [-0.2, 0.0]])
    args = dict(k_neighbours=1, penalty=1.0, **KW)
    far = right_offset_angles(np.array([[-3.0, 0.0], [3.0, 0.0]]), steps, steps, np.ones(2, bool), **args)
    near = right_offset_angles(np.array([[-1.0, 0.0], [1.0, 0.0]]), steps, steps, np.ones(2, bool), **args)
    assert (far > 0).all() and (near > far).all()
    assert far[0] == far[1] and near[0] == near[1]  # the same rule for both: both turn right


def test_a_reciprocal_pair_turns_earlier_and_less():
    p = np.array([[-2.0, 0.0], [2.0, 0.0]])
    steps = np.array([[0.2, 0.0], [-0.2, 0.0]])
    args = dict(k_neighbours=1, penalty=1.0, **KW)
    alone = right_offset_angles(p, steps, steps, np.ones(2, bool), **args)
    both = right_offset_angles(p, steps, steps, np.ones(2, bool), reciprocal=0.1, **args)
    # both turning by the same small angle is seen to clear the conflict
    assert (both > 0).all() and (both < alone).all() and both[0] == both[1]


def test_the_robot_with_less_far_to_go_turns_the_other_keeps_its_line():
    p = np.array([[-2.0, 0.0], [2.0, 0.0]])
    steps = np.array([[0.2, 0.0], [-0.2, 0.0]])
    rank = np.array([10.0, 3.0])  # robot 0 has 10 m to go, robot 1 3 m
    a = right_offset_angles(
        p, steps, steps, np.ones(2, bool), k_neighbours=1, penalty=1.0, rank=rank, rank_margin=2.0, **KW
    )
    assert a[0] == 0.0 and a[1] > 0
    # within the margin both turn (a symmetric ring keeps its roundabout)
    a = right_offset_angles(
        p, steps, steps, np.ones(2, bool), k_neighbours=1, penalty=1.0, rank=rank, rank_margin=8.0, **KW
    )
    assert (a > 0).all()


coords = st.floats(-1.5, 1.5, allow_nan=False, allow_infinity=False)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    starts=st.lists(st.tuples(coords, coords), min_size=3, max_size=8),
    seed=st.integers(0, 2**16),
    steps=st.integers(1, 4),
)
def test_crowd_rules_keep_every_robot_in_its_cell(starts, seed, steps):
    p = np.array(starts, dtype=float)
    d = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(d.min() >= 2 * RS + 1e-6)
    goals = -p[np.random.default_rng(seed).permutation(len(p))] * 2.0  # crossing swaps, unequal distances
    gd = np.linalg.norm(goals[:, None] - goals[None], axis=2)[np.triu_indices(len(p), 1)]
    assume(gd.min() >= 2 * RS + 1e-6)
    rules = DeadlockOptions(offset_penalty_steps=2.0, offset_priority_steps=1.0)
    sim = bvcnav.Simulator(Scenario(name="crowd", starts=p, goals=goals, safety_radius=RS), deadlock=rules)
    assert_steps_stay_in_cells(sim, steps, RS, label="geometric")


@pytest.mark.parametrize("seed", [0, 1])
def test_dense_random_crowd_finishes_near_the_straight_line_bound(seed):
    sc = scenarios.random(100, seed=seed)
    bound = np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1).max() / (sc.max_speed * sc.dt)
    res = simulate(sc)
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    # 1.44 / 1.37 x the bound with the previous rule (smallest free angle, no priority)
    assert res.metrics["steps"] <= 1.25 * bound


def test_crowd_rules_speed_up_small_dense_crowds():
    # 50 robots in an 8 m box (1.3 m^2 each), four seeds: the total makespan drops (335 -> 290 steps).
    # The crowd rules alone (the open carrot off in both runs): with the carrot on, which keeps
    # robots on their lines until contact, the default runs take 284 steps and the old rule 269
    # (docs/liveness_square.md).
    new, old = 0, 0
    for seed in range(4):
        sc = scenarios.random(50, seed=seed, box=8.0)
        a = simulate(sc, deadlock=dict(open_carrot_steps=0.0))
        b = simulate(sc, deadlock=dict(OLD_RULE, open_carrot_steps=0.0))
        assert a.metrics["success"] and a.metrics["collisions"] == 0
        new, old = new + a.metrics["steps"], old + b.metrics["steps"]
    assert new < 0.9 * old


@pytest.mark.parametrize("bad", [dict(offset_penalty_steps=-1.0), dict(offset_priority_steps=float("nan"))])
def test_crowd_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.offset_p"):
        DeadlockOptions(**bad)
