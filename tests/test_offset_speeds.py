"""The right offset's speed candidates (RVO's sampled velocities: speeds x angles).

Oracles: the kernel's choice has the least RVO penalty ``w / t + |s - v|`` of a
brute-force search over every candidate velocity (van den Berg, Lin & Manocha
2008, section 5); with no slower speed it is the heading-only rule (bit-identical).
Safety: slowed targets lie within one step and the controller still moves inside
the buffered Voronoi cell, so every step of geometric, mpc and ilqr stays in its
cell (Zhou et al. 2017, Lemma 1). Liveness: waiting is bounded, a robot that lets
a crossing neighbour pass is never flagged stuck, and unseen square crossings arrive.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, scenarios, simulate
from bvcnav.navigation.flow import first_conflict_times, right_offset_angles_until, right_offset_velocities

from .stepchecks import assert_steps_stay_in_cells

KW = dict(clearance=0.6, max_angle=np.pi / 3, n_angles=4, k_neighbours=16)
HORIZON = 20.0
SPEEDS = np.array([0.75, 0.5, 0.25, 0.0])
W = 0.4


def _crowd(seed: int, n: int):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.5, 1.5, (n, 2))
    steps = rng.normal(size=(n, 2))
    steps *= 0.2 / np.linalg.norm(steps, axis=1, keepdims=True)
    vel = rng.normal(size=(n, 2)) * 0.1
    return p, steps, vel, np.ones(n, dtype=bool)


def _costs(p, steps, vel, i, w, speeds):
    """(S, C) RVO penalty of every candidate ``u R(-a) s_i`` of robot ``i`` (all other robots at their last steps)."""
    angles = np.linspace(0.0, KW["max_angle"], KW["n_angles"] + 1)
    others = [j for j in range(len(p)) if j != i]
    out = np.empty((len(speeds), len(angles)))
    for k, u in enumerate(speeds):
        for c_, a in enumerate(angles):
            c, s = np.cos(a), np.sin(a)
            v = u * (np.array([[c, s], [-s, c]]) @ steps[i])
            t = first_conflict_times(p[others] - p[i], vel[others] - v, KW["clearance"], HORIZON).min()
            conflict = 0.0 if t > HORIZON else (np.inf if t <= 0 else w / t)
            out[k, c_] = np.linalg.norm(steps[i] - v) + conflict
    return angles, out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 12))
def test_the_chosen_velocity_has_the_least_penalty_of_a_brute_force_search(seed, n):
    p, steps, vel, active = _crowd(seed, n)
    h = np.full(n, HORIZON)
    a, u = right_offset_velocities(p, steps, vel, active, h, penalty=W, speeds=SPEEDS, **KW)
    cand = np.concatenate([[1.0], SPEEDS])
    for i in range(n):
        angles, cost = _costs(p, steps, vel, i, W, cand)
        k = int(np.flatnonzero(cand == u[i])[0])
        c = int(np.argmin(np.abs(angles - a[i])))
        best = cost.min()
        if np.isfinite(best):
            assert cost[k, c] == pytest.approx(best, rel=1e-9, abs=1e-12)
        else:  # every candidate conflicts now: straight on at full speed
            assert (a[i], u[i]) == (0.0, 1.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), n=st.integers(2, 12))
def test_without_slower_speeds_or_with_waiting_used_up_the_rule_is_the_heading_only_one(seed, n):
    p, steps, vel, active = _crowd(seed, n)
    h = np.full(n, HORIZON)
    want = right_offset_angles_until(p, steps, vel, active, h, penalty=W, **KW)
    for speeds, floor in (([], 0.0), (SPEEDS, 1.0)):
        a, u = right_offset_velocities(p, steps, vel, active, h, penalty=W, speeds=speeds, min_speed=floor, **KW)
        np.testing.assert_array_equal(a, want)
        np.testing.assert_array_equal(u, 1.0)


def test_a_robot_cut_off_by_a_crossing_neighbour_waits_for_it():
    # robot 0 heads east; robot 1 crosses its line northwards just ahead: every heading of robot 0 at
    # full speed conflicts soon, standing still lets robot 1 pass
    p = np.array([[0.0, 0.0], [0.45, -0.45]])
    steps = np.array([[0.2, 0.0], [0.0, 0.2]])
    _, u = right_offset_velocities(p, steps, steps, np.array([True, False]), np.full(2, HORIZON), penalty=W,
                                   speeds=SPEEDS, **KW)  # fmt: skip
    assert u[0] < 1.0
    _, cost = _costs(p, steps, steps, 0, W, np.concatenate([[1.0], SPEEDS]))
    assert cost[1:].min() < cost[0].min()  # a slower candidate beats every full-speed heading


def test_waiting_is_bounded_and_never_flagged_stuck():
    # The waiting rule alone: with the open carrot's head-on rules two robots of (20, 0) that are
    # not waiting (slowed 0 steps when flagged) are flagged as a head-on pair after 2 stalled steps, by design.
    opt = DeadlockOptions(offset_speeds=4, offset_wait_steps=3, open_carrot_steps=0.0)
    for sc in (scenarios.crowdnav_square(20, seed=0), scenarios.crowdnav_square(10, seed=1)):
        sim = bvcnav.Simulator(sc, deadlock=opt)
        nav = sim._nav
        slowed = 0
        for _ in range(sc.max_steps):
            sim.step()
            assert (nav._slowed_steps <= opt.offset_wait_steps).all()
            slowed += int((nav.offset_speed < 1).sum())
            if sim.done:
                break
        res = sim.result()
        assert res.metrics["success"] and res.metrics["collisions"] == 0
        assert slowed > 0  # the rule did slow someone down
        assert res.metrics["robots_ever_stuck"] == 0


coords = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(4, 10),
    seed=st.integers(0, 2**16),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_slowed_targets_keep_every_robot_in_its_cell(n, seed, controller):
    sc = scenarios.crowdnav_square(n, seed=seed)
    sim = bvcnav.Simulator(sc, controller=controller, deadlock=DeadlockOptions(offset_speeds=4))
    assert_steps_stay_in_cells(sim, 6, sc.safety_radius, label=controller)


def test_steps_of_slowed_robots_stay_in_their_cells():
    """The case the rule is for (robot 19 gives way to robot 14): robots do slow, and stay in their cells."""
    sc = scenarios.crowdnav_square(20, seed=0)
    sim = bvcnav.Simulator(sc, deadlock=DeadlockOptions(offset_speeds=4))
    slowed = 0
    for _ in range(12):
        assert_steps_stay_in_cells(sim, 1, sc.safety_radius)
        slowed += int((sim._nav.offset_speed < 1.0).sum())
    assert slowed > 0


@pytest.mark.parametrize("n, seed", [(20, 4), (30, 6)])
def test_square_crossings_on_unseen_seeds_arrive_with_speed_candidates(n, seed):
    sc = scenarios.crowdnav_square(n, seed=seed)
    res = simulate(sc, deadlock=DeadlockOptions(offset_speeds=4))
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    bound = np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1).max() / (sc.max_speed * sc.dt)
    assert res.metrics["steps"] <= 2.0 * bound


@pytest.mark.parametrize(
    "bad",
    [dict(offset_speeds=-1), dict(offset_speeds=17), dict(offset_speeds=1.5), dict(offset_wait_steps=0)],
)  # fmt: skip
def test_speed_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.offset_"):
        DeadlockOptions(**bad)


def test_speed_candidates_are_fractions():
    p, steps, vel, active = _crowd(0, 3)
    with pytest.raises(ValueError, match="speeds"):
        right_offset_velocities(p, steps, vel, active, np.full(3, HORIZON), penalty=W, speeds=[1.5], **KW)
