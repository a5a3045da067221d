"""Mixed fleets: cells for per-robot radii and weights against an all-pairs oracle (shapely)."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from bvcnav import compute_cells
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.neighbours import voronoi_neighbours
from bvcnav.geometry.polygon import polygon_area
from bvcnav.metrics import fleet_separation


def oracle_cells(points, radii, clip, weights=None, margin=1e-9, graph=None):
    """Clip ``clip`` by every other robot's half-plane (or only ``graph``'s), with shapely.

    Robot i's half-plane for j: ``n . (x - p_i) <= a_ij (d - r_i - r_j) - margin``,
    ``a_ij = w_i / (w_i + w_j)`` (1/2 without weights).
    """
    n = len(points)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    cells = []
    big = 1e6
    for i, p in enumerate(points):
        poly = clip
        others = range(n) if graph is None else graph[1][graph[0][i] : graph[0][i + 1]]
        for j in others:
            if i == j:
                continue
            d = points[j] - p
            dist = np.linalg.norm(d)
            u = d / dist
            a = w[i] / (w[i] + w[j])
            c = u @ p + a * (dist - radii[i] - radii[j]) - margin
            t = np.array([-u[1], u[0]])
            base = u * c
            half = Polygon([base + big * t, base - big * t, base - big * t - big * u, base + big * t - big * u])
            poly = poly.intersection(half)
        cells.append(poly)
    return cells


def mixed_fleet(n, rng, side, choices=(0.1, 0.2, 0.5), slack=1.001):
    """n robots with radii drawn from ``choices`` in [-side, side]^2, pairs >= slack (r_i + r_j) apart."""
    pts = np.empty((0, 2))
    radii = np.empty(0)
    for _ in range(400 * n):
        if len(pts) == n:
            return pts, radii
        q = rng.uniform(-side, side, 2)
        r = rng.choice(choices)
        if len(pts) == 0 or np.all(np.linalg.norm(pts - q, axis=1) >= slack * (radii + r)):
            pts = np.vstack([pts, q])
            radii = np.append(radii, r)
    raise RuntimeError(f"could not place {n} robots in a {2 * side} m box")


def assert_cells_equal(cells, oracle, tol=1e-6):
    for i, (c, o) in enumerate(zip(cells, oracle)):
        if o.is_empty or o.area < 1e-12:
            assert len(c) == 0 or polygon_area(c) < 1e-9, f"cell {i} should be empty"
            continue
        assert len(c) >= 3, f"cell {i} is empty but the oracle's is not"
        gap = shapely.hausdorff_distance(Polygon(c), o)
        assert gap < tol, f"cell {i} differs from the oracle by {gap} m"


def huge_among_small(n_small, rng, ratio):
    """One robot of radius 0.1 * ratio at the origin inside a ring crowd of radius-0.1 robots."""
    big = 0.1 * ratio
    pts = [np.zeros(2)]
    radii = [big]
    for _ in range(200 * n_small):
        if len(pts) == n_small + 1:
            break
        q = rng.uniform(-big - 3.0, big + 3.0, 2)
        r = 0.1
        if all(np.linalg.norm(q - p) >= 1.001 * (r + rp) for p, rp in zip(pts, radii)):
            pts.append(q)
            radii.append(r)
    return np.array(pts), np.array(radii)


@pytest.mark.parametrize("seed", range(4))
def test_mixed_radii_equal_all_pairs_oracle(seed):
    rng = np.random.default_rng(seed)
    pts, radii = mixed_fleet(80, rng, side=6.0)
    cells = compute_cells(pts, radii, neighbours="qhull")
    b = open_plane_bounds(pts)
    assert_cells_equal(cells.as_list(), oracle_cells(pts, radii, box(*b[0], *b[2])))


@pytest.mark.parametrize("ratio", [2, 5, 10])
def test_one_huge_robot_among_small_ones(ratio):
    rng = np.random.default_rng(ratio)
    pts, radii = huge_among_small(120, rng, ratio)
    ws = np.array([[-8.0, -8.0], [8.0, -8.0], [8.0, 8.0], [-8.0, 8.0]])
    cells = compute_cells(pts, radii, ws, neighbours="qhull")
    exact = oracle_cells(pts, radii, Polygon(ws))
    assert_cells_equal(cells.as_list(), exact)


def test_delaunay_pruning_alone_misses_binding_neighbours():
    """The adversarial inputs do need the completed candidates: Delaunay-only cells are too big."""
    misses = 0
    for ratio in (5, 10):
        pts, radii = huge_among_small(120, np.random.default_rng(ratio), ratio)
        ws = Polygon([(-8, -8), (8, -8), (8, 8), (-8, 8)])
        delaunay = oracle_cells(pts, radii, ws, graph=voronoi_neighbours(pts, "qhull"))
        exact = oracle_cells(pts, radii, ws)
        misses += sum(d.area > e.area + 1e-9 for d, e in zip(delaunay, exact))
    assert misses > 0


@pytest.mark.parametrize("seed", range(3))
def test_weighted_cells_equal_oracle(seed):
    rng = np.random.default_rng(10 + seed)
    pts, radii = mixed_fleet(60, rng, side=5.0)
    w = rng.choice([0.5, 1.0, 3.0], len(pts))
    cells = compute_cells(pts, radii, neighbours="qhull", weights=w)
    b = open_plane_bounds(pts)
    assert_cells_equal(cells.as_list(), oracle_cells(pts, radii, box(*b[0], *b[2]), weights=w))


def test_equal_radii_array_gives_bit_identical_cells():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-10, 10, (300, 2))
    a = compute_cells(pts, 0.2)
    b = compute_cells(pts, np.full(300, 0.2), weights=np.full(300, 2.5))
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.offsets, b.offsets)
    assert np.array_equal(a.neighbour_idx, b.neighbour_idx)


def test_radius_array_inputs_are_checked():
    p = np.array([[0.0, 0.0], [2.0, 0.0]])
    with pytest.raises(ValueError, match=r"safety_radius: expected a number or shape \(2,\)"):
        compute_cells(p, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"safety_radius\[1\]: expected a finite number >= 0"):
        compute_cells(p, [0.1, -0.2])
    with pytest.raises(ValueError, match=r"weights\[0\]: expected a number > 0"):
        compute_cells(p, 0.1, weights=[0.0, 1.0])
    r = np.array([0.1, 0.5])[::1]
    r.setflags(write=False)
    compute_cells(p, r)  # read-only input accepted, not modified
    assert r.tolist() == [0.1, 0.5]


@st.composite
def fleets(draw):
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**31))
    ratio = draw(st.sampled_from([1.0, 2.0, 4.0, 10.0]))
    rng = np.random.default_rng(seed)
    side = 0.6 * np.sqrt(n) * ratio * 0.1 + 1.0
    pts, radii = mixed_fleet(n, rng, side, choices=(0.1, 0.1 * ratio), slack=1.0 + 1e-6)
    weighted = draw(st.booleans())
    w = rng.choice([0.3, 1.0, 4.0], n) if weighted else None
    return pts, radii, w


@settings(max_examples=60, deadline=None)
@given(fleets())
def test_points_in_two_cells_stay_r_i_plus_r_j_apart(fleet):
    """Lemma 1 for mixed fleets: each robot is in its cell, and cells i, j are >= r_i + r_j apart."""
    pts, radii, w = fleet
    cells = compute_cells(pts, radii, weights=w).as_list()
    polys = [Polygon(c) for c in cells]
    for i, (p, poly) in enumerate(zip(pts, polys)):
        assert len(cells[i]) >= 3, "a collision-free robot got an empty cell"
        assert poly.buffer(1e-9).contains(shapely.Point(p))
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            assert polys[i].distance(polys[j]) >= radii[i] + radii[j] - 1e-9


@settings(max_examples=40, deadline=None)
@given(fleets(), st.integers(0, 2**31))
def test_one_geometric_step_keeps_mixed_fleet_safe(fleet, seed):
    pts, radii, w = fleet
    rng = np.random.default_rng(seed)
    targets = pts + rng.normal(0, 3.0, pts.shape)
    box_ = open_plane_bounds(pts, targets)
    cells = compute_cells(pts, radii, bounds=box_, weights=w)
    steps = rng.uniform(0.05, 2.0, len(pts))  # per-robot max_speed * dt
    nxt, _ = geometric_step(cells, pts, targets, steps)
    assert np.all(np.linalg.norm(nxt - pts, axis=1) <= steps + 1e-12)
    d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2)
    need = radii[:, None] + radii[None]
    iu = np.triu_indices(len(pts), 1)
    assert np.all(d[iu] >= need[iu] - 1e-9)
    sep = fleet_separation(nxt, radii)
    assert sep.collisions == 0 and sep.min_normalised >= 1 - 1e-9
    assert sep.min_normalised == pytest.approx(np.min(d[iu] / need[iu]), rel=1e-12)
