"""The open carrot: robots clear of contact aim a few steps ahead, not at a goal metres away.

Safety: only targets change, so every step of geometric, mpc and ilqr stays in the
buffered Voronoi cell it started in and pairs stay >= 2 r_s apart (Zhou et al. 2017,
Theorem 1). Progress: sparse CrowdNav square crossings no longer slide along the
edges of far neighbours and arrive within 1.12x the straight-line bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, scenarios, simulate
from bvcnav.navigation.open_carrot import open_carrot_targets, straight_conflict_free

from .stepchecks import assert_steps_stay_in_cells

CARROT = DeadlockOptions(open_carrot_steps=2.0)


def _straight_steps(sc) -> float:
    """Fewest steps in which the farthest robot can come within the goal tolerance."""
    far = np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1).max()
    return float(np.ceil((far - sc.goal_tolerance) / (sc.max_speed * sc.dt)))


def _conflict_oracle(d, r, c, h) -> bool:
    """Brute force over a fine grid of t in [0, h]: closer than c at some t (already inside: only if closing)."""
    if d @ d < c * c:
        return bool(d @ r < 0)
    t = np.linspace(0.0, h, 20001)
    return bool((np.linalg.norm(d[None] + t[:, None] * r[None], axis=1) < c * (1 - 1e-6)).any())


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(1, 9),
    horizon=st.sampled_from([0.0, 2.0, 6.0]),
    parked_horizon=st.sampled_from([0.0, 4.0, 10.0]),
)
def test_carrots_lie_on_the_line_to_the_target_and_only_for_robots_whose_straight_step_is_free(
    seed, n, horizon, parked_horizon
):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.5, 1.5, (n, 2))
    t = p + rng.normal(size=(n, 2)) * rng.uniform(0.1, 5.0, (n, 1))
    w = rng.normal(size=(n, 2)) * 0.1
    rows = rng.random(n) < 0.7
    parked = rng.random(n) < 0.3
    reach, clearance, step = 0.5, 0.7, 0.2
    p_in, t_in = p.copy(), t.copy()
    out = open_carrot_targets(
        p.astype(np.float32).tolist(), t[::1], rows, w, reach, clearance, horizon, step,
        parked=parked.tolist(), parked_horizon=parked_horizon,
    )  # fmt: skip
    np.testing.assert_array_equal(p, p_in)  # inputs untouched
    np.testing.assert_array_equal(t, t_in)
    p32 = p.astype(np.float32).astype(float)
    for i in range(n):
        rel = t[i] - p32[i]
        d = np.linalg.norm(rel)
        s_i = rel * min(d, step) / d
        h = [max(horizon, parked_horizon) if parked[j] else horizon for j in range(n)]
        free = not any(_conflict_oracle(p32[j] - p32[i], w[j] - s_i, clearance, h[j]) for j in range(n) if j != i)
        if rows[i] and d > reach and free:
            assert np.linalg.norm(out[i] - p32[i]) == pytest.approx(reach, rel=1e-6)
            a = out[i] - p32[i]
            assert a[0] * rel[1] - a[1] * rel[0] == pytest.approx(0.0, abs=1e-6 * d)  # on the line to the target
            assert a @ rel > 0
        elif not (rows[i] and d > reach):
            np.testing.assert_array_equal(out[i], t[i])


def test_straight_conflict_free_looks_ahead_the_horizon_only():
    # robot 0 heads east at 0.2 m per step; robot 1 stands 1 m ahead on its line, robot 2 far behind
    p = np.array([[0.0, 0.0], [1.0, 0.0], [-5.0, 0.0]])
    s = np.array([[0.2, 0.0], [0.0, 0.0], [0.0, 0.0]])
    free_short = straight_conflict_free(p, s, np.zeros((3, 2)), clearance=0.5, horizon=2.0)
    free_long = straight_conflict_free(p, s, np.zeros((3, 2)), clearance=0.5, horizon=4.0)
    assert free_short[0] and not free_long[0]  # reaches 0.5 m of robot 1 after 2.5 steps
    assert straight_conflict_free(p, s, np.zeros((3, 2)), 0.5, 4.0, rows=[False, True, True]).all()  # 1, 2 stand
    assert straight_conflict_free(p[:1], s[:1], np.zeros((1, 2)), 0.5, 4.0).all()


def test_parked_robots_are_looked_for_over_the_parked_horizon():
    # robot 1 parked 2 m ahead on robot 0's line: no conflict within 2 steps, one within 10
    p = np.array([[0.0, 0.0], [2.0, 0.0]])
    s = np.array([[0.2, 0.0], [0.0, 0.0]])
    w = np.zeros((2, 2))
    assert straight_conflict_free(p, s, w, 0.5, 2.0)[0]
    assert straight_conflict_free(p, s, w, 0.5, 2.0, parked=[False, False], parked_horizon=10.0)[0]
    assert not straight_conflict_free(p, s, w, 0.5, 2.0, parked=[False, True], parked_horizon=10.0)[0]
    assert straight_conflict_free(p, s, w, 0.5, 2.0, parked=[False, True], parked_horizon=5.0)[0]


def test_the_carrot_is_on_by_default_and_off_at_zero():
    sc = scenarios.crowdnav_square(5, seed=1)
    on, off = simulate(sc).metrics, simulate(sc, deadlock=DeadlockOptions(open_carrot_steps=0.0)).metrics
    assert DeadlockOptions().open_carrot_steps == 2.0
    assert on["success"] and on["collisions"] == 0 and off["success"]
    assert on["steps"] < off["steps"]  # 41 vs 47 steps (ORCA 40, straight-line bound 38)


@pytest.mark.parametrize("attempts, released", [(1, True), (2, False)])
def test_detours_are_released_on_the_first_attempt_only(attempts, released):
    # a lone robot on a right-hand detour with its way ahead open: released on its first attempt;
    # a later attempt without progress in between runs its escalated detour out
    from bvcnav.navigation.navigator import Navigator

    sc = bvcnav.Scenario(name="two", starts=[[0.0, 0.0], [5.0, 5.0]], goals=[[3.0, 0.0], [5.0, 8.0]])
    nav = Navigator(sc, DeadlockOptions())
    nav.detour_left[0], nav.rotating[0], nav.attempts[0] = 7, True, attempts
    p = np.asarray(sc.starts, dtype=float)
    nav._head_on_pass(p, np.asarray(sc.goals, dtype=float), np.zeros(2, dtype=bool))
    assert nav.detour_left[0] == (0 if released else 7)
    nav = Navigator(sc, DeadlockOptions(open_carrot_release_attempts=0))  # 0: always released
    nav.detour_left[0], nav.rotating[0], nav.attempts[0] = 7, True, attempts
    nav._head_on_pass(p, np.asarray(sc.goals, dtype=float), np.zeros(2, dtype=bool))
    assert nav.detour_left[0] == 0


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(4, 12),
    seed=st.integers(0, 2**16),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_carrot_targets_keep_every_robot_in_its_cell(n, seed, controller):
    sc = scenarios.crowdnav_square(n, seed=seed)
    sim = bvcnav.Simulator(sc, controller=controller, deadlock=CARROT)
    assert_steps_stay_in_cells(sim, 6, sc.safety_radius, label=controller)


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
def test_steps_of_robots_on_carrots_stay_in_their_cells(controller):
    """Robots do take carrots (the rule is active), and stay in their cells."""
    sc = scenarios.crowdnav_square(5, seed=1)
    sim = bvcnav.Simulator(sc, controller=controller, deadlock=CARROT)
    pulled = 0
    for _ in range(8):
        goals = np.asarray(sim.targets) - np.asarray(sim.positions)
        pulled += int((np.linalg.norm(goals, axis=1) < 2.0 * sc.max_speed * sc.dt + 1e-9).sum())
        assert_steps_stay_in_cells(sim, 1, sc.safety_radius, label=controller)
    assert pulled > 0


@pytest.mark.parametrize("n, seeds", [(5, range(8)), (10, [2, 5, 7])])
def test_sparse_square_crossings_arrive_within_1_12x_the_straight_line_bound(n, seeds):
    # without the carrot: (5, 1) 47 steps for a bound of 38, (5, 6) 55 / 48, (5, 7) 43 / 36, (10, 2)
    # 47 / 34, (10, 5) 44 / 39, (10, 7) 47 / 38 (robots slid along the cell edges of neighbours
    # 2-3 m away, 30-50 degrees off their lines); with it at most 1.105x
    for seed in seeds:
        sc = scenarios.crowdnav_square(n, seed=seed)
        res = simulate(sc, deadlock=CARROT)
        assert res.metrics["success"] and res.metrics["collisions"] == 0, seed
        assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
        assert res.metrics["steps"] <= 1.12 * _straight_steps(sc), (seed, res.metrics["steps"], _straight_steps(sc))


@pytest.mark.parametrize(
    "bad",
    [
        dict(open_carrot_steps=-1.0),
        dict(open_carrot_gap_steps=float("inf")),
        dict(open_carrot_horizon_steps=-2.0),
        dict(open_carrot_parked_steps=float("nan")),
        dict(open_carrot_release_attempts=1.5),
        dict(open_carrot_release_attempts=-1),
    ],
)
def test_carrot_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.open_carrot_"):
        DeadlockOptions(**bad)


def test_rows_must_match_the_robots():
    with pytest.raises(ValueError, match="rows"):
        open_carrot_targets(np.zeros((2, 2)), np.ones((2, 2)), [True], np.zeros((2, 2)), 0.5, 0.9, 0.0, 0.2)


@pytest.mark.parametrize(
    "make",
    [lambda: scenarios.mixed(12, seed=0), lambda: scenarios.obstacles(8, 3, seed=0), lambda: scenarios.circle(12)],
)
def test_scenes_outside_the_scope_move_exactly_as_without_the_carrot(make):
    # mixed fleets (their own carrot), routed scenes (route carrots) and a circle with a center region
    sc = make()
    runs = []
    for opt in (CARROT, DeadlockOptions(open_carrot_steps=0.0)):
        sim = bvcnav.Simulator(sc, deadlock=opt)
        for _ in range(15):
            sim.step()
        runs.append(np.array(sim.positions))
    np.testing.assert_array_equal(runs[0], runs[1])
