"""The navigation layer does not depend on the scene's length scale or origin.

A scene scaled by ``L`` (every length and the speed; ``dt`` unchanged) is the same scene in units
of ``r_s`` and ``max_speed dt``: every length of the navigation layer (roadmap clearance, load
grid, detour slack, lanes, passages, tolerances of exact ties) is in those units
(docs/deadlock.md, "Scale"), so the geometric controller must plan the same routes (divided by
``L``), take the same number of steps and keep every executed step in its buffered Voronoi cell
(Zhou et al. 2017, Lemma 1; pairs ``>= 2 r_s`` apart, Theorem 1) at any scale and offset.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bvcnav import Simulator
from bvcnav.navigation.length_quanta import in_quanta, length_quantum
from bvcnav.scenarios import Scenario

from .stepchecks import inside, min_pair


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def swap_round_block() -> Scenario:
    """Two 3 x 3 blocks of robots swap round a square obstacle (routes along a lattice tie)."""
    g = (np.arange(3) - 1.0) * 0.8
    block = np.array([(x, y) for x in g for y in g])
    starts = np.r_[block + [-4.0, 0.0], block + [4.0, 0.0]]
    goals = np.r_[block + [4.0, 0.0], block + [-4.0, 0.0]]
    return Scenario(
        name="swap_round_block",
        starts=starts,
        goals=goals,
        workspace=_rect(-6.0, -3.0, 6.0, 3.0),
        obstacles=(_rect(-0.8, -0.8, 0.8, 0.8),),
        erode=True,
        max_steps=600,
    )


def one_lane_door() -> Scenario:
    """Two rooms joined by a door 3 r_s wide (one robot at a time); 3 robots each way."""
    ws = _rect(-5.0, -3.0, 5.0, 3.0)
    walls = (_rect(-0.5, -3.0, 0.5, -0.3), _rect(-0.5, 0.3, 0.5, 3.0))
    ys = (np.arange(3) - 1.0) * 0.8
    west, east = np.column_stack([np.full(3, -3.5), ys]), np.column_stack([np.full(3, 3.5), ys])
    return Scenario(
        name="one_lane_door",
        starts=np.r_[west, east],
        goals=np.r_[east, west],
        workspace=ws,
        obstacles=walls,
        max_steps=800,
    )


def two_way_tunnel() -> Scenario:
    """Two rooms joined by a tunnel 5 r_s wide and 4 m long; 4 robots each way (keep-right lanes)."""
    st = np.array([[-5.5, -1.0], [-5.5, 1.0], [-3.8, -1.0], [-3.8, 1.0]])
    gl = st + [8.8, 0.0]
    return Scenario(
        name="two_way_tunnel",
        starts=np.r_[st, gl],
        goals=np.r_[gl, st],
        workspace=_rect(-7.0, -2.5, 7.0, 2.5),
        obstacles=(_rect(-2.0, -2.5, 2.0, -0.5), _rect(-2.0, 0.5, 2.0, 2.5)),
        erode=True,
        max_steps=800,
    )


def scaled(sc: Scenario, L: float, offset: float = 0.0) -> Scenario:
    """``sc`` with every length times ``L`` and every coordinate shifted by ``offset`` (m)."""

    def f(a):
        return None if a is None else np.asarray(a) * L + offset

    kw = dict(
        starts=f(sc.starts),
        goals=f(sc.goals),
        workspace=f(sc.workspace),
        safety_radius=sc.safety_radius * L,
        max_speed=sc.max_speed * L,
        goal_tolerance=sc.goal_tolerance * L,
    )
    if sc.obstacles:
        kw["obstacles"] = tuple(f(o) for o in sc.obstacles)
    return dataclasses.replace(sc, **kw)


def _run(sc: Scenario, L: float, offset: float):
    """Routes (in the unscaled frame), steps to arrival; asserts every step stays in its cell."""
    sim = Simulator(sc, "geometric")
    routes = [(np.asarray(r) - offset) / L for r in sim._nav.router.routes]
    rs = sc.safety_radius
    while not sim.done:
        before = sim.cells
        nxt = np.array(sim.step())
        for i in range(len(nxt)):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, nxt[i], 1e-9 * (1 + abs(offset))), (sc.name, L, offset, i)
        assert min_pair(nxt) >= 2 * rs * (1 - 1e-9), (sc.name, L, offset)
    res = sim.result()
    assert res.metrics["reached"] == sc.n_robots, (sc.name, L, offset)
    return routes, res.steps


SCENES = {"swap_round_block": swap_round_block, "one_lane_door": one_lane_door, "two_way_tunnel": two_way_tunnel}
SCALES = [(0.01, 0.0), (0.05, 0.0), (5.0, 0.0), (100.0, 0.0), (1.0, 1e5), (100.0, 1e5)]


@pytest.mark.parametrize("name", list(SCENES))
def test_geometric_navigation_does_not_depend_on_scale_or_offset(name):
    base = SCENES[name]()
    ref_routes, ref_steps = _run(base, 1.0, 0.0)
    size = float(np.ptp(base.workspace, axis=0).max())
    for L, offset in SCALES:
        routes, steps = _run(scaled(base, L, offset), L, offset)
        where = f"{name} at scale {L:g}, offset {offset:g}"
        assert steps == ref_steps, where
        for r, q in zip(routes, ref_routes):
            assert r.shape == q.shape, where
            tol = 1e-9 * size * (1 + offset / L)  # the offset's rounding, in the unscaled frame
            assert np.abs(r - q).max() <= tol, where


def test_route_costs_tie_exactly_in_quanta_at_any_scale():
    # two collinear paths of the same length: in metres their float sums differ by the rounding of
    # the scale; in whole quanta of the unit they are equal (ties broken by node order)
    for L in (0.01, 0.05, 1.0, 5.0, 100.0):
        q = length_quantum(0.2 * L)
        a = in_quanta([1.2 * L, 2.6 * L], q).sum()
        b = in_quanta([3.8 * L], q).sum()
        assert a == b
        assert in_quanta(np.inf, q) == np.inf
    assert length_quantum(0.0) == 0.0
