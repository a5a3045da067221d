"""Dense goal packings: spread out, then contract on one shared scale (bvcnav.navigation.packing).

Safety: the rule only moves targets, so every BVC controller still lands each
robot inside its own cell, also while a packing contracts. Progress: packings
filled from outside and a touching-grid permutation finish (they jammed
before), and the contraction's next targets lie in the members' own cells.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, compute_cells, simulate
from bvcnav.navigation import Navigator
from bvcnav.navigation.packing import CONTRACT, Packings, packing_components

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import inside as _inside
from .stepchecks import min_pair as _min_pair

RS = 0.2
BVC_CONTROLLERS = [c for c in bvcnav.available_controllers() if c in ("geometric", "mpc", "ilqr") or "+shield" in c]


def _grid(side: int, pitch: float) -> np.ndarray:
    g = (np.arange(side) - (side - 1) / 2) * pitch
    return np.array([(x, y) for x in g for y in g])


@pytest.mark.parametrize("controller", BVC_CONTROLLERS)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    pitch=st.floats(2.0 * RS + 1e-6, 2.9 * RS),
    side=st.integers(2, 3),
    seed=st.integers(0, 2**16),
    jitter=st.floats(0.0, 0.3),
    steps=st.integers(1, 4),
)
def test_packing_rule_keeps_every_robot_in_its_cell(controller, pitch, side, seed, jitter, steps):
    """Starts near the spread copy (the contraction begins at once), goals a permuted packing."""
    goals = _grid(side, pitch)
    rng = np.random.default_rng(seed)
    goals = goals[rng.permutation(len(goals))]
    k = 6 * RS / pitch
    starts = k * goals + rng.uniform(-jitter, jitter, goals.shape) * RS
    assume(_min_pair(starts) >= 2 * RS + 1e-6)
    sim = bvcnav.Simulator(Scenario(name="pack", starts=starts, goals=goals, safety_radius=RS), controller)
    assert sim._nav.packings is not None
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)


@settings(max_examples=40, deadline=None)
@given(pitch=st.floats(2.0 * RS + 1e-6, 3.9 * RS), side=st.integers(2, 5), scale=st.floats(1.0, 3.0))
def test_next_contraction_targets_lie_in_the_members_cells(pitch, side, scale):
    """The liveness argument of the contraction: members exactly at scale s can all take the next step."""
    goals = _grid(side, pitch)
    plan = Packings(
        goals,
        safety_radius=RS,
        step=0.2,
        goal_tolerance=0.05,
        gap=4 * RS,
        spread=6 * RS,
        min_robots=4,
        tolerance=0.01,
    )
    plan.phase[:] = CONTRACT
    plan.scale[:] = scale
    assume((scale - 1) * plan.radius[0] > 0.05 / 2)  # not the final move to the goals (module docstring)
    at = plan.targets(goals)
    plan.update(at)  # everyone on target: the scale drops
    nxt = plan.targets(goals)
    assert plan.scale[0] < scale
    assert np.linalg.norm(nxt - at, axis=1).max() <= 0.2 + 1e-12  # at most one step
    cells = compute_cells(at, RS)
    for i in range(len(goals)):
        assert _inside(cells.cell(i), nxt[i], tol=1e-7), i


def test_packing_components_join_goals_closer_than_the_gap():
    goals = np.concatenate([_grid(2, 0.5), _grid(2, 0.5) + 10.0, [[30.0, 0.0], [30.5, 0.0]]])
    label = packing_components(goals, gap=0.8, min_robots=4)
    assert set(label[:4]) == {0} and set(label[4:8]) == {1} and (label[8:] == -1).all()


def _ring(n: int, radius: float) -> np.ndarray:
    a = np.arange(n) * 2 * np.pi / n
    return radius * np.column_stack([np.cos(a), np.sin(a)])


def _sorted_ring(goals: np.ndarray, radius: float) -> np.ndarray:
    starts = _ring(len(goals), radius)
    out = np.empty_like(starts)
    out[np.argsort(np.arctan2(goals[:, 1], goals[:, 0]))] = starts
    return out


@pytest.mark.parametrize("with_rule", [True, False])
def test_grid_packed_from_a_ring_finishes_only_with_the_rule(with_rule):
    goals = _grid(6, 2.2 * RS)
    sc = Scenario(
        name="grid_pack",
        starts=_sorted_ring(goals, 6.0),
        goals=goals,
        safety_radius=RS,
        max_steps=600 if with_rule else 400,
    )
    # without: the navigator before both rules (make way alone also finishes it, in 166 steps)
    opts = DeadlockOptions() if with_rule else DeadlockOptions(packing=False, make_way=False)
    res = simulate(sc, deadlock=opts)
    assert res.metrics["collisions"] == 0
    assert res.metrics["success"] is with_rule


def test_touching_grid_transpose_finishes():
    starts = _grid(5, 2 * RS + 1e-6)
    sc = Scenario(name="transpose", starts=starts, goals=starts[:, ::-1].copy(), safety_radius=RS, max_steps=600)
    res = simulate(sc)
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    assert res.metrics["min_distance"] >= 2 * RS - 1e-9


def test_spread_points_stay_in_a_convex_workspace():
    goals = _grid(4, 2.2 * RS)
    half = 1.3  # caps k at (1.3 - r_s) / 0.66 = 1.67 < 6 r_s / p; k p still opens gaps (>= pack_gap_rs r_s)
    ws = half * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    sc = Scenario(name="boxed", starts=goals * 1.0 + 0.0, goals=goals, safety_radius=RS, workspace=ws)
    nav = Navigator(sc, DeadlockOptions())
    spread = nav.nominal_targets()
    assert nav.packings is not None and 1 < nav.packings.spread[0] < 6 * RS / (2.2 * RS)
    assert (np.abs(spread) <= half - RS + 1e-9).all()


def test_set_goals_to_a_packing_mid_run_finishes():
    """Navigator.retarget plans the packing of the new goals."""
    goals = _grid(4, 2.2 * RS)
    starts = _ring(16, 4.0)
    sim = bvcnav.Simulator(Scenario(name="later", starts=starts, goals=-starts, safety_radius=RS, max_steps=800))
    for _ in range(5):
        sim.step()
    sim.set_goals(goals)
    assert sim._nav.packings is not None
    res = sim.run()
    assert res.metrics["success"] and res.metrics["collisions"] == 0


@pytest.mark.parametrize(
    "bad", [dict(pack_gap_rs=2.0), dict(pack_spread_rs=1.0), dict(pack_min_robots=0), dict(packing=1)]
)
def test_packing_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock."):
        DeadlockOptions(**bad)


@pytest.mark.parametrize("kind", ["hex", "transpose"])
def test_ilqr_lands_in_dense_packings(kind):
    """iLQR's barrier stops plans ~0.01 m short of a target; the landing step lets packings contract and finish."""
    rs = 0.2
    if kind == "hex":
        pts = [(q + 0.5 * r, r * np.sqrt(3) / 2) for q in range(-2, 3) for r in range(-2, 3) if abs(q + r) <= 2]
        goals = 2.2 * rs * np.array(pts)
        a = np.linspace(0.0, 2 * np.pi, len(goals), endpoint=False)
        starts = 4.0 * np.column_stack([np.cos(a), np.sin(a)])
        starts = starts[np.argsort(np.argsort(np.arctan2(goals[:, 1], goals[:, 0])))]
    else:
        starts = _grid(4, 2 * rs + 1e-6)
        goals = starts[:, ::-1].copy()
    sc = Scenario(name=f"ilqr_{kind}", starts=starts, goals=goals, safety_radius=rs, max_steps=1500)
    r = simulate(sc, controller="ilqr")
    m = r.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_distance"] >= 2 * rs - 1e-9
