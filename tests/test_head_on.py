"""Head-on stalls (navigation.head_on): early flags, detour release; targets only, never the cells."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import DeadlockOptions, Scenario, Simulator, scenarios, simulate
from bvcnav.navigation.head_on import head_on_state

from .stepchecks import assert_steps_stay_in_cells

HEAD_ON = DeadlockOptions(head_on_stall_steps=2, detour_release=True)


def test_head_on_state_flags_a_pressing_pair_only():
    p = np.array([[0.0, 0.0], [0.6, 0.0], [5.0, 0.0]])
    nominal = np.array([[3.0, 0.0], [-3.0, 0.0], [9.0, 0.0]])
    stalled = np.array([2, 2, 2])
    early, free = head_on_state(p, nominal, stalled, np.zeros(3, int), np.zeros(3, bool), contact=0.65, min_stall=2)
    assert early.tolist() == [True, True, False]
    assert free.tolist() == [False, False, True]
    # same heading (a follower): no head-on stall
    none, idle = np.zeros(3, int), np.zeros(3, bool)
    early, _ = head_on_state(p, nominal[[0, 0, 2]], stalled, none, idle, contact=0.65, min_stall=2)
    assert not early.any()
    # one not stalled long enough: not yet
    early, _ = head_on_state(p, nominal, [2, 1, 2], np.zeros(3, int), np.zeros(3, bool), contact=0.65, min_stall=2)
    assert not early.any()


def test_head_on_pair_is_flagged_after_head_on_stall_steps():
    starts, goals = [[0.0, 0.0], [0.4 + 1e-6, 0.0]], [[3.0, 0.0], [-3.0, 0.0]]
    sc = Scenario(name="pair", starts=starts, goals=goals, safety_radius=0.2)
    from bvcnav.navigation import Navigator

    nav = Navigator(sc, HEAD_ON)
    p = np.asarray(sc.starts, dtype=float)
    for _ in range(2):
        nav.update(p, p)
    assert (nav.detour_left > 0).all()  # both turned right after 2 steps, not stall_steps = 10
    assert nav.metrics()["robots_ever_stuck"] == 2


@pytest.mark.parametrize("n,seed", [(20, 5), (30, 7)])
def test_unseen_crowdnav_squares_arrive_safely(n, seed):
    sc = scenarios.crowdnav_square(n, seed=seed)
    m = simulate(sc, deadlock=HEAD_ON).metrics
    assert m["success"] and m["collisions"] == 0
    assert m["min_distance"] >= 2 * sc.safety_radius - 1e-9
    bound = np.linalg.norm(sc.goals - sc.starts, axis=1).max() / (sc.max_speed * sc.dt)
    assert m["steps"] <= 2.0 * bound  # progress: within twice the straight line


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), controller=st.sampled_from(["geometric", "mpc", "ilqr"]))
def test_head_on_rules_never_move_a_robot_outside_its_cell(seed, controller):
    sc = scenarios.crowdnav_square(6, seed=seed)
    sim = Simulator(sc, controller, deadlock=HEAD_ON)
    assert_steps_stay_in_cells(sim, 12, sc.safety_radius, label=(seed, controller))


def test_options_are_validated():
    with pytest.raises(ValueError, match="deadlock.head_on_stall_steps"):
        DeadlockOptions(head_on_stall_steps=-1)
    with pytest.raises(ValueError, match="deadlock.head_on_gap_steps"):
        DeadlockOptions(head_on_gap_steps=float("inf"))
