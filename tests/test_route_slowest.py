"""The slowest congestion-aware detour takes the shortest route; mixed fleets predicted at their own speeds.

Progress: in ``scenarios.obstacles(40, 12, seed=2)`` the congestion assignment
sent one robot on a route 1.28x its straight line, 159 free-flow steps, the
slowest of all routes; the run took 158 steps (ORCA on the same routes 136).
That robot is re-planned with the congestion weight halved until it is not the
slowest: 144 steps. A slow robot in a mixed fleet is predicted by the right offset at its own step ``v_i dt``.
Safety: both rules only choose targets, so every robot ends each step in the cell
it started it in (hypothesis).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator, scenarios, simulate
from bvcnav.navigation.fleet import own_offset_steps
from bvcnav.navigation.routing import Router

from .stepchecks import assert_steps_stay_in_cells, inside


def _length(start, route):
    return float(np.linalg.norm(np.diff(np.vstack([start, route]), axis=0), axis=1).sum())


def test_obstacle_crowd_slowest_detour_takes_its_shortest_route():
    sc = scenarios.obstacles(40, 12, seed=2)
    on = Router(sc, congestion=8.0, congestion_cell=1.0, slowest_bound=True)
    off = Router(sc, congestion=8.0, congestion_cell=1.0)
    short = Router(sc)
    starts = np.asarray(sc.starts)
    t_off = np.array([_length(s, r) for s, r in zip(starts, off.routes)])
    t_on = np.array([_length(s, r) for s, r in zip(starts, on.routes)])
    t_short = np.array([_length(s, r) for s, r in zip(starts, short.routes)])
    i = int(np.argmax(t_off))
    assert t_off[i] > t_short[i] + 1.0  # the congestion route of the slowest robot is a detour
    assert t_on[i] < t_off[i]  # re-planned with less congestion weight: shorter
    others = np.delete(np.arange(sc.n_robots), i)
    np.testing.assert_allclose(t_on[others], t_off[others])  # nobody else's route changed
    assert t_on.max() < t_off.max()  # the predicted makespan drops


def test_obstacle_crowd_seed_2_finishes_sooner():
    sc = scenarios.obstacles(40, 12, seed=2)
    on = simulate(sc)
    off = simulate(sc, deadlock=dict(route_slowest_bound=False))
    assert on.metrics["success"] and on.metrics["collisions"] == 0
    assert on.metrics["steps"] <= 150  # 144 measured (ORCA 136 on the same routes)
    assert on.metrics["steps"] + 8 <= off.metrics["steps"]  # 158 without


def test_own_offset_steps_uniform_is_identity_and_mixed_uses_each_speed():
    rel = np.array([[3.0, 0.0], [0.0, 0.05], [-4.0, 3.0]])
    steps = rel * (np.minimum(np.hypot(*rel.T), 0.3) / np.hypot(*rel.T))[:, None]
    hz = np.minimum(20.0, np.hypot(*rel.T) / 0.3)
    s, h = own_offset_steps(rel, steps, hz, np.full(3, 0.3), 20.0)
    assert s is steps and h is hz  # one speed: the same arrays
    s, h = own_offset_steps(rel, steps, hz, np.array([0.3, 0.1, 0.1]), 20.0)
    np.testing.assert_allclose(np.hypot(*s.T), [0.3, 0.05, 0.1])
    np.testing.assert_allclose(s[2] / np.linalg.norm(s[2]), rel[2] / 5.0)  # same direction
    np.testing.assert_allclose(h, [10.0, 0.5, 20.0])  # time to the target at the own speed, at most H


def test_slow_pair_head_on_in_a_mixed_fleet_passes():
    # two large slow robots head on, a small fast one far away (so the fleet is mixed)
    sc = Scenario(
        name="slow_head_on",
        starts=[[-4.0, 0.0], [4.0, 0.0], [0.0, 8.0]],
        goals=[[4.0, 0.0], [-4.0, 0.0], [0.0, 9.0]],
        safety_radius=0.15,
        max_speed=1.5,
        radii=np.array([0.6, 0.6, 0.15]),
        speeds=np.array([0.5, 0.5, 1.5]),
        max_steps=400,
    )
    res = simulate(sc)
    free_flow = 8.0 / (0.5 * sc.dt)
    assert res.metrics["success"] and res.metrics["collisions"] == 0
    assert res.metrics["steps"] <= 1.35 * free_flow


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 10))
def test_mixed_fleet_steps_stay_in_cells(seed, n):
    sc = scenarios.mixed(n, seed)
    sim = Simulator(sc)
    r = sc.robot_radii
    for _ in range(15):
        before = sim.cells
        nxt = np.array(sim.step())
        for i in range(len(nxt)):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, nxt[i])
        d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2) - r[:, None] - r[None]
        assert d[np.triu_indices(len(nxt), 1)].min() >= -1e-9


@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_obstacle_crowd_with_slowest_bound_steps_stay_in_cells(seed):
    sc = scenarios.obstacles(12, 6, seed)
    sim = Simulator(sc, deadlock=dict(route_slowest_bound=True))
    assert_steps_stay_in_cells(sim, 20, sc.safety_radius)
