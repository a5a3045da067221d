"""Yield at crossings (navigation.crossing_yield): the later of two crossing robots passes behind.

Progress: SteerBench's blind crossing (``surprise``, seed 5) is no slower than ORCA by more than
10 % with the rule (19.6 s for RVO2; 26.9 s without the rule: both robots meet in the junction
and press against each other). Safety: the rule only pulls targets in, so every step stays in the
robot's buffered Voronoi cell for each BVC controller (hypothesis over crossing flows).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator, simulate
from bvcnav.navigation.crossing_yield import crossing_yield_targets
from bvcnav.scenarios import steerbench_surprise

from .stepchecks import assert_steps_stay_in_cells

RS = 0.3
STEP = 0.2
KW = dict(safety_radius=RS, gap=STEP, reach=20 * STEP, step=STEP)


def _crossing():
    """Robot 0 heads east to the origin 2.0 m away, robot 1 north to it from 2.3 m."""
    p = np.array([[-2.0, 0.0], [0.0, -2.3]])
    t = np.array([[5.0, 0.0], [0.0, 5.0]])
    moves = np.array([[STEP, 0.0], [0.0, STEP]])
    return p, t, moves


def test_the_later_robot_slows_and_the_earlier_keeps_its_target():
    p, t, moves = _crossing()
    out, yielding = crossing_yield_targets(p, t, [True, True], moves=moves, moving=0.5 * STEP, **KW)
    assert yielding.tolist() == [False, True]
    np.testing.assert_array_equal(out[0], t[0])
    c = 2 * RS + STEP  # sin theta = 1
    ahead = out[1] - p[1]
    # pulled in along its own direction, never past the zone's near edge, slower than full speed
    assert ahead[0] == pytest.approx(0.0) and 0 <= ahead[1] <= 2.3 - c
    assert ahead[1] < STEP


def test_near_parallel_pairs_and_a_stopped_leader_are_left_alone():
    p, t, moves = _crossing()
    out, yielding = crossing_yield_targets(p, t, [True, True], moves=np.zeros((2, 2)), moving=0.5 * STEP, **KW)
    assert not yielding.any() and np.array_equal(out, t)  # the leader does not move: nobody waits for it
    head_on = np.array([[-2.0, 0.0], [2.3, 0.1]])
    out, yielding = crossing_yield_targets(head_on, head_on[::-1], [True, True], **KW)
    assert not yielding.any()
    out, yielding = crossing_yield_targets(p, t, [True, False], moves=moves, **KW)
    assert not yielding.any()  # robot 1 is not the rule's (parked, waiting on purpose)


def test_inputs_are_not_modified_and_any_array_like_works():
    p, t, moves = _crossing()
    p32, t32 = p.astype(np.float32), t.astype(np.float32)
    p32.setflags(write=False)
    t32.setflags(write=False)
    out, yielding = crossing_yield_targets(p32, t32.tolist(), [True, True], moves=moves, moving=0.1, **KW)
    assert yielding[1] and np.array_equal(t32, t.astype(np.float32))
    ref, _ = crossing_yield_targets(p, t, [True, True], moves=moves, moving=0.1, **KW)
    np.testing.assert_allclose(out, ref, atol=1e-6)


@pytest.mark.parametrize("controller", ["geometric", "ilqr"])
def test_blind_crossing_is_within_ten_percent_of_orca(controller):
    sc = steerbench_surprise(seed=5)
    orca_makespan = 19.6  # RVO2 with Menge's parameters (benchmarks/steerbench_suite.py)
    on = simulate(sc, controller, deadlock={"crossing_yield": True}).metrics
    assert on["success"] and on["collisions"] == 0
    assert on["makespan_s"] <= 1.1 * orca_makespan


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_yielding_keeps_robots_in_their_cells(controller, seed):
    rng = np.random.default_rng(seed)
    # four flows of two robots each converge on the origin from four sides, jittered
    d = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    along = np.repeat(rng.uniform(1.2, 2.5, 4), 2) + np.tile([0.0, 2.5 * RS], 4)
    lateral = np.tile(rng.uniform(-0.3, 0.3, 4).repeat(2), 1)
    dd = np.repeat(d, 2, axis=0)
    perp = np.column_stack([-dd[:, 1], dd[:, 0]])
    starts = dd * along[:, None] + perp * lateral[:, None]
    goals = -dd * (along[:, None] + 1.0) + perp * lateral[:, None]
    sc = Scenario(name="crossing", starts=starts, goals=goals, safety_radius=RS, workspace=_box(-5, -5, 5, 5))
    sim = Simulator(sc, controller, deadlock={"crossing_yield": True})
    assert_steps_stay_in_cells(sim, 25, RS, label=(controller, seed))


@pytest.mark.parametrize(
    "field, value", [("crossing_yield_sin", 0.0), ("crossing_yield_reach_steps", 0.0), ("crossing_yield_gap_steps", -1)]
)
def test_bad_options_name_the_field(field, value):
    from bvcnav import DeadlockOptions

    with pytest.raises(ValueError, match=field):
        DeadlockOptions(**{field: value})
