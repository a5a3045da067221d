"""The geometric controller's ``step="reachable"`` and ``"direct"`` rules: safe, within the step, optimal, progress."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.distance import pdist
from shapely.geometry import Point, Polygon

from bvcnav import compute_cells, scenarios, simulate
from bvcnav.controllers import make_controller
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.polygon import polygon_halfplanes

from .test_cells import collision_free
from .test_geometric import step_cases


@pytest.mark.parametrize("rule", ["reachable", "direct"])
@settings(max_examples=60, deadline=None)
@given(case=step_cases())
def test_reachable_step_keeps_pairs_apart_inside_cells_and_within_the_step(rule, case):
    pts, targets, rs, max_step = case
    cells = compute_cells(pts, rs)
    nxt, _ = geometric_step(cells, pts, targets, max_step, rule)
    assert pdist(nxt).min() >= 2 * rs - 1e-9
    assert np.all(np.linalg.norm(nxt - pts, axis=1) <= max_step * (1 + 1e-12))
    for c, q in zip(cells.as_list(), nxt):
        assert Polygon(c).buffer(1e-9).contains(Point(q))


def _closest_reachable_reference(poly, p, t, max_step):
    """SLSQP's point of ``poly ∩ disc(p, max_step)`` closest to ``t``."""
    A, b = polygon_halfplanes(poly)
    return minimize(
        lambda x: np.sum((x - t) ** 2),
        p.copy(),
        jac=lambda x: 2 * (x - t),
        constraints=[
            {"type": "ineq", "fun": lambda x: b - A @ x, "jac": lambda x: -A},
            {"type": "ineq", "fun": lambda x: max_step**2 - np.sum((x - p) ** 2), "jac": lambda x: -2 * (x - p)},
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 30), st.floats(0.02, 1.0))
def test_reachable_step_is_the_closest_reachable_point(seed, n, max_step):
    """No point of cell ∩ disc(p, max_step) is closer to the target (SLSQP reference)."""
    rng = np.random.default_rng(seed)
    rs = 0.2
    pts = collision_free(n, rng, side=3 * rs * np.sqrt(n) * 2, rs=rs)
    targets = rng.uniform(-6, 6, size=(n, 2))
    cells = compute_cells(pts, rs)
    nxt, _ = geometric_step(cells, pts, targets, max_step, "reachable")
    zhou, _ = geometric_step(cells, pts, targets, max_step)
    for i, poly in enumerate(cells.as_list()):
        p, t = pts[i], targets[i]
        ref = _closest_reachable_reference(poly, p, t, max_step)
        got = np.linalg.norm(nxt[i] - t)
        assert got <= np.linalg.norm(ref.x - t) + 1e-6
        # never farther from the target than Zhou's step (which is in the same set)
        assert got <= np.linalg.norm(zhou[i] - t) + 1e-9


def test_reachable_step_goes_straight_where_zhou_slides():
    """Behind a neighbour moving the same way, the straight step is in the cell: take it."""
    rs = 0.3
    pts = np.array([[0.0, 0.0], [1.036, 0.693]])  # robot 1 ahead and to the left, 1.25 m away
    targets = np.array([[9.5, 1.7], [9.0, 0.693]])
    cells = compute_cells(pts, rs)
    zhou, _ = geometric_step(cells, pts, targets, 0.25)
    heading = targets[0] / np.linalg.norm(targets[0])
    for rule in ("reachable", "direct"):
        nxt, _ = geometric_step(cells, pts, targets, 0.25, rule)
        assert np.allclose(nxt[0], 0.25 * heading)  # straight at the goal, full step
        assert np.linalg.norm(nxt[0] - targets[0]) < np.linalg.norm(zhou[0] - targets[0]) - 0.05


@settings(max_examples=40, deadline=None)
@given(case=step_cases())
def test_direct_step_is_the_straight_step_if_in_the_cell_else_zhous(case):
    """``direct``: the full step at the target where it is in the cell, Zhou's step everywhere else."""
    pts, targets, rs, max_step = case
    cells = compute_cells(pts, rs)
    nxt, _ = geometric_step(cells, pts, targets, max_step, "direct")
    zhou, _ = geometric_step(cells, pts, targets, max_step)
    reach, _ = geometric_step(cells, pts, targets, max_step, "reachable")
    for i, poly in enumerate(cells.as_list()):
        if np.allclose(nxt[i], zhou[i], rtol=0, atol=1e-9):
            continue
        # not Zhou's step: the straight one, in the cell, and the closest reachable point
        rel = targets[i] - pts[i]
        assert np.allclose(nxt[i], pts[i] + rel * max_step / np.linalg.norm(rel), rtol=0, atol=1e-9)
        assert Polygon(poly).buffer(1e-9).contains(Point(nxt[i]))
        assert np.allclose(nxt[i], reach[i], rtol=0, atol=1e-9)


def test_unknown_step_rule_is_a_one_line_error():
    with pytest.raises(ValueError, match="step: expected one of 'zhou', 'reachable'"):
        make_controller("geometric", step="ray")
    with pytest.raises(ValueError, match="step: expected one of"):
        geometric_step(compute_cells(np.zeros((1, 2)), 0.1), np.zeros((1, 2)), np.ones((1, 2)), 0.1, "ray")


@pytest.mark.parametrize(("rule", "seed"), [("reachable", 3), ("reachable", 4), ("direct", 5), ("direct", 6)])
def test_reachable_rule_finishes_crowdnav_square_crossings_safely(rule, seed):
    sc = scenarios.crowdnav_square(12, seed=seed)
    res = simulate(sc, make_controller("geometric", step=rule))
    m = res.metrics
    assert m["success"] and m["collisions"] == 0
    bound = np.max(np.linalg.norm(sc.goals - sc.starts, axis=1)) / sc.max_speed
    assert m["makespan_s"] <= 1.6 * bound
