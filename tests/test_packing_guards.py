"""Dense goal packings cannot freeze a run (bvcnav.navigation.packing, "Three guards").

Progress: a packing next to a robot parked at its own goal, and a packing whose
spread the workspace caps near 1, both finish (they froze before); a stalled
packing is disbanded. Safety: a disbanded packing only hands its members their
goals back, so every BVC controller still lands each robot inside its own cell.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario, simulate
from bvcnav.navigation.packing import CONTRACT, DONE, Packings

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = ["geometric", "mpc", "ilqr"]


def _grid(side: int, pitch: float) -> np.ndarray:
    g = (np.arange(side) - (side - 1) / 2) * pitch
    return np.array([(x, y) for x in g for y in g])


def _plan(goals, workspace=None, **kw) -> Packings:
    opts = dict(safety_radius=RS, step=RS, goal_tolerance=0.05, gap=3 * RS, spread=6 * RS, min_robots=4)
    opts.update(tolerance=0.01, workspace=workspace, **kw)
    return Packings(np.asarray(goals, dtype=float), **opts)


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    t = 0.0 if d @ d == 0 else float(np.clip((q - a) @ d / (d @ d), 0.0, 1.0))
    return float(np.linalg.norm(q - a - t * d))


def test_crowdnav_square_packing_next_to_a_parked_robot_finishes():
    """9 robots of crowdnav_square(50, seed=22): a goal outside the packing sat next to a member's
    contraction path, the robot parked there kept the member off its target and the scale never
    dropped (2/9 in 400 steps before)."""
    starts = [[-4.258, 3.37], [-2.104, -3.968], [2.345, -2.784], [2.018, -4.233], [-1.771, 0.22]]
    starts += [[1.72, 1.751], [-2.968, -3.507], [-2.311, 2.249], [-3.876, -3.781]]
    goals = [[0.257, 0.553], [1.845, 4.148], [-0.938, -1.916], [-1.903, 0.688], [0.328, 1.427]]
    goals += [[-2.878, 0.702], [0.229, -0.289], [2.488, -1.588], [0.54, -1.031]]
    sc = Scenario(
        name="parked", starts=starts, goals=goals, dt=0.25, safety_radius=0.3, goal_tolerance=0.3, max_steps=250
    )
    m = simulate(sc).metrics
    assert m["success"] and m["collisions"] == 0, m


def test_goal_beside_a_contraction_path_joins_the_packing():
    """A ring of goals (pitch 2.9 r_s) spreads radially to about twice its radius; a goal on one
    member's path, halfway out, is > gap from every goal and > spread from every spread point
    (the spread copy alone does not see it) but sits on the path: it joins."""
    n, rho = 43, 4.0
    a = np.arange(n) * 2 * np.pi / n
    ring = rho * np.column_stack([np.cos(a), np.sin(a)])
    alone = _plan(ring)
    assert alone.n_packings == 1
    mid = (1 + alone.spread[0]) / 2 * rho
    beside = mid * np.array([np.cos(0.1 * RS / mid), np.sin(0.1 * RS / mid)])
    assert np.linalg.norm(alone.targets(ring) - beside, axis=1).min() > 6 * RS
    plan = _plan(np.concatenate([ring, [beside]]))
    assert plan.n_packings == 1 and (plan.member == 0).all()


@settings(max_examples=40, deadline=None)
@given(
    pitch=st.floats(2.0 * RS + 1e-6, 2.9 * RS),
    side=st.integers(2, 4),
    extra=st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=1, max_size=6),
)
def test_no_goal_outside_a_packing_lies_next_to_a_contraction_path(pitch, side, extra):
    """Planning invariant: every goal outside stays >= gap from every member's path g_i -> spread point,
    and every packing's spread copy opens gaps (k p >= gap)."""
    goals = np.concatenate([_grid(side, pitch), np.asarray(extra)])
    assume(_min_pair(goals) >= 2 * RS)
    plan = _plan(goals)
    assert (plan.spread * plan.pitch >= plan.gap * (1 - 1e-9)).all()
    for i in np.flatnonzero(plan.member >= 0):
        k = plan.member[i]
        a = goals[i]
        b = plan.centre[k] + plan.spread[k] * (a - plan.centre[k])
        for j in np.flatnonzero((plan.member < 0) & ~plan._closed):  # goals of a dissolved packing stay out
            assert _segment_distance(goals[j], a, b) >= plan.gap - 1e-9, (i, j)


def test_packing_the_workspace_caps_near_one_is_not_formed():
    """A grid filling its box: the spread copy cannot open a gap, so no packing holds anyone."""
    goals = _grid(4, 2.2 * RS)
    half = 1.5 * 2.2 * RS + RS + 1e-3
    ws = half * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    assert _plan(goals, ws).n_packings == 0
    assert _plan(goals).n_packings == 1  # the open plane lets it spread


def test_stalled_packings_are_disbanded():
    """Members that never move: spreading, then contracting, without progress for the patience window."""
    goals = _grid(3, 2.2 * RS)
    plan = _plan(goals, patience=1.0)
    window = plan.patience
    assert window == int(np.ceil(6 * RS / RS))
    still = goals + 5.0  # far from every spread point, and never moving
    for _ in range(window):  # the first update sets the baseline
        plan.update(still)
    assert plan.phase[0] != DONE and plan.disbanded == 0
    plan.update(still)
    assert plan.phase[0] == DONE and plan.disbanded == 1
    assert np.array_equal(plan.targets(goals * 0 + 7.0), goals * 0 + 7.0)  # members aim at their own targets
    assert not plan.holding(still).any()

    plan = _plan(goals, patience=1.0)
    plan.phase[:] = CONTRACT
    at = plan.targets(goals)
    plan.update(at)  # on target: the scale drops, progress
    stuck = plan.targets(goals) + [[0.0, 0.5 * RS]]  # one member held off its target
    for _ in range(window):
        plan.update(stuck)
    assert plan.phase[0] == DONE and not plan.contracting().any()


def test_a_moving_spread_is_not_disbanded():
    goals = _grid(3, 2.2 * RS)
    plan = _plan(goals, patience=1.0)
    spread = plan.targets(goals)
    for t in np.linspace(3.0, 0.0, 4 * plan.patience):  # every member closes in on its spread point
        plan.update(spread + t)
    assert plan.phase[0] == CONTRACT and plan.disbanded == 0


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(seed=st.integers(0, 2**16), jitter=st.floats(0.0, 0.3), steps=st.integers(1, 3))
def test_a_disbanded_packing_keeps_every_robot_in_its_cell(controller, seed, jitter, steps):
    """Mid-contraction the watchdog fires: the members' targets jump back to their goals."""
    rng = np.random.default_rng(seed)
    goals = _grid(3, 2.2 * RS)[rng.permutation(9)]
    starts = 2.0 * goals + rng.uniform(-jitter, jitter, goals.shape) * RS
    assume(_min_pair(starts) >= 2 * RS + 1e-6)
    sim = bvcnav.Simulator(Scenario(name="disband", starts=starts, goals=goals, safety_radius=RS), controller)
    plan = sim._nav.packings
    assert plan is not None
    plan.phase[:] = CONTRACT
    plan.patience = 1  # any step without a drop disbands it
    assert_steps_stay_in_cells(sim, steps + 1, RS, label=controller)
    assert plan.phase[0] == DONE or plan.scale[0] < plan.spread[0]
