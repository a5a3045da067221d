"""The carrot of mixed fleets (``DeadlockOptions.fleet_carrot_steps``, ``navigation.fleet``).

Progress: a large slow robot with a robot of its class a few metres ahead and
to its left, both going the same way, slid along the far edge of their shared
cell boundary (the closest point of its wide cell to a goal 30 m away), 1.11x
its straight line; with a carrot ten of its own steps ahead it keeps its line.
A seeded mixed crossing not used to choose the parameter arrives sooner.
Safety: the rule only moves targets, so every robot ends each step in the cell
it started it in and pairs stay ``>= r_i + r_j`` apart, for every controller
(hypothesis over mixed configurations).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import scenarios
from bvcnav.navigation.fleet import own_carrot_targets
from bvcnav.scenarios.model import ScenarioError

from .stepchecks import inside


def _parallel_pair() -> bvcnav.Scenario:
    """Two robots of radius 0.6 m at 0.5 m/s travelling east 2.5 m apart (one ahead), and a small fast one."""
    return bvcnav.Scenario(
        name="parallel",
        starts=[[0, 0], [3, 2.5], [0, -6]],
        goals=[[30, 0], [33, 2.5], [0, 6]],
        radii=[0.6, 0.6, 0.15],
        speeds=[0.5, 0.5, 1.5],
        safety_radius=0.15,
        max_steps=1000,
    )


def test_carrot_targets_are_at_most_reach_along_the_line():
    p = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    t = np.array([[10.0, 0.0], [1.0, 1.5], [2.0, 9.0]])
    frozen = t.copy()
    frozen.setflags(write=False)
    out = own_carrot_targets(p.astype(np.float32), frozen, [True, True, False], [2.0, 2.0, 2.0])
    assert np.allclose(out, [[2.0, 0.0], [1.0, 1.5], [2.0, 9.0]], atol=1e-6)  # near and excluded kept
    assert np.array_equal(frozen, t)


def test_large_slow_robot_keeps_its_line_behind_a_robot_ahead():
    on = bvcnav.simulate(_parallel_pair())
    off = bvcnav.simulate(_parallel_pair(), deadlock=dict(fleet_carrot_steps=0.0))
    length = [np.linalg.norm(np.diff(r.positions[:, 0], axis=0), axis=1).sum() / 30 for r in (on, off)]
    assert on.metrics["success"] and on.metrics["collisions"] == 0
    assert length[0] < 1.01 < 1.05 < length[1]  # 1.00 against 1.11 of its straight line
    assert on.metrics["steps"] < off.metrics["steps"]  # 300 against 334


def test_unseen_mixed_crossing_arrives_sooner_with_the_carrot():
    sc = scenarios.mixed(24, seed=11)  # not a seed the parameter was chosen on
    on = bvcnav.simulate(sc)
    off = bvcnav.simulate(sc, deadlock=dict(fleet_carrot_steps=0.0))
    assert on.metrics["success"] and on.metrics["collisions"] == 0
    assert on.metrics["steps"] <= off.metrics["steps"]


def test_uniform_fleets_are_unchanged():
    sc = scenarios.random(12, seed=3)
    a = bvcnav.simulate(sc, max_steps=60)
    b = bvcnav.simulate(sc, max_steps=60, deadlock=dict(fleet_carrot_steps=0.0))
    assert np.array_equal(a.positions, b.positions)


def _mixed(seed: int, n: int):
    rng = np.random.default_rng(seed)
    radii = rng.choice([0.15, 0.3, 0.6], n)
    pts: list = []
    while len(pts) < n:
        c = rng.uniform(-5, 5, 2)
        if all(np.linalg.norm(c - q) >= 1.02 * (radii[len(pts)] + radii[j]) for j, q in enumerate(pts)):
            pts.append(c)
    starts = np.array(pts)
    goals = starts + rng.uniform(-30, 30, (n, 2))  # far goals: the carrot is active for everyone
    return starts, goals, radii, rng.choice([0.5, 1.0, 1.5], n)


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 10),
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_carrot_steps_stay_in_cells_for_every_controller(seed, n, controller):
    starts, goals, radii, speeds = _mixed(seed, n)
    try:
        sc = bvcnav.Scenario(name="mix", starts=starts, goals=goals, radii=radii, speeds=speeds, safety_radius=0.6)
    except ScenarioError:
        return  # goals too close for these radii: not a scenario
    sim = bvcnav.Simulator(sc, controller)
    need = radii[:, None] + radii[None]
    for _ in range(4):
        before = sim.cells
        after = np.array(sim.step())
        for i in range(n):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, after[i]), (seed, i)
        d = np.linalg.norm(after[:, None] - after[None], axis=2)
        assert np.all(d[np.triu_indices(n, 1)] >= need[np.triu_indices(n, 1)] - 1e-9)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), "3"])
def test_fleet_carrot_steps_is_validated(bad):
    with pytest.raises(ValueError, match="deadlock.fleet_carrot_steps"):
        bvcnav.DeadlockOptions(fleet_carrot_steps=bad)
