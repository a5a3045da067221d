"""Safety and progress of the geometric controller and the closest-point kernel."""

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial.distance import pdist
from shapely.geometry import Point, Polygon

from bvcnav import closest_points, compute_cells, scenarios, simulate
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.polygon import polygon_halfplanes

from .test_cells import collision_free


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(3, 9))
def test_closest_point_matches_generic_qp(seed, n):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    poly = np.stack([np.cos(ang), np.sin(ang)], 1) * rng.uniform(0.5, 3)
    if Polygon(poly).area < 1e-3:
        return
    target = rng.normal(scale=3, size=2)
    from bvcnav.cells import Cells

    cells = Cells(poly, np.array([0, n]), np.zeros(2, np.int64), np.zeros(0, np.int64))
    got, inside = closest_points(cells, target[None])
    A, b = polygon_halfplanes(poly)
    ref = minimize(
        lambda x: np.sum((x - target) ** 2),
        np.zeros(2),
        jac=lambda x: 2 * (x - target),
        constraints=[{"type": "ineq", "fun": lambda x: b - A @ x, "jac": lambda x: -A}],
        method="SLSQP",
        options={"ftol": 1e-14},
    )
    assert np.linalg.norm(got[0] - ref.x) < 1e-5
    assert inside[0] == Polygon(poly).buffer(1e-12).contains(Point(target))


@st.composite
def step_cases(draw):
    n = draw(st.integers(2, 80))
    seed = draw(st.integers(0, 2**32 - 1))
    rs = draw(st.floats(0.05, 0.4))
    dense = draw(st.floats(1.6, 3.0))
    rng = np.random.default_rng(seed)
    pts = collision_free(n, rng, side=dense * rs * np.sqrt(n) * 2, rs=rs)
    targets = rng.uniform(-10, 10, size=(n, 2))
    step = draw(st.floats(0.01, 5.0))
    return pts, targets, rs, step


@settings(max_examples=80, deadline=None)
@given(step_cases())
def test_one_step_keeps_all_pairs_2rs_apart_and_inside_cells(case):
    pts, targets, rs, max_step = case
    cells = compute_cells(pts, rs)
    nxt, _ = geometric_step(cells, pts, targets, max_step)
    assert pdist(nxt).min() >= 2 * rs - 1e-9
    assert np.all(np.linalg.norm(nxt - pts, axis=1) <= max_step + 1e-12)
    for c, q in zip(cells.as_list(), nxt):
        assert Polygon(c).buffer(1e-9).contains(Point(q))


def test_touching_robots_stay_safe_over_thousands_of_steps():
    """The numerical trap from the background note: rounding must not erode safety."""
    rng = np.random.default_rng(0)
    n = 40
    pts = collision_free(n, rng, side=2.5)
    rs = 0.2
    worst = np.inf
    for k in range(3000):
        targets = -pts + rng.normal(scale=0.1, size=pts.shape) if k % 400 < 200 else pts[::-1] * 1.0
        cells = compute_cells(pts, rs)
        pts, _ = geometric_step(cells, pts, targets, 0.2)
        worst = min(worst, pdist(pts).min())
    assert worst >= 2 * rs - 1e-9


def test_robot_moves_straight_to_free_target():
    sc = scenarios.Scenario(name="free", starts=[[0.0, 0.0]], goals=[[3.0, 4.0]])
    res = simulate(sc)
    assert res.metrics["success"]
    assert res.metrics["steps"] == 25  # 5 m at 1 m/s with dt = 0.2
    assert abs(res.metrics["path_length_ratio"] - 1.0) < 1e-9


def test_workspace_polygon_respected():
    sc = scenarios.random(30, seed=2)
    res = simulate(sc, max_steps=200)
    assert res.metrics["workspace_violations"] == 0
    inside = shapely.contains_xy(Polygon(sc.workspace).buffer(1e-9), res.positions[..., 0], res.positions[..., 1])
    assert inside.all()
