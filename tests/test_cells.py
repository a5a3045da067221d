"""Buffered Voronoi cells against an independent all-pairs oracle (shapely)."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from bvcnav import buffered_voronoi_cells, compute_cells
from bvcnav.cells import open_plane_bounds
from bvcnav.geometry.neighbours import SMALL_N, voronoi_neighbours
from bvcnav.geometry.polygon import polygon_area

RS = 0.2


def oracle_cells(points, rs, clip):
    """The spec's method: clip the region by all N-1 half-planes with shapely."""
    cells = []
    big = 1e6
    for i, p in enumerate(points):
        poly = clip
        for j, q in enumerate(points):
            if i == j:
                continue
            d = q - p
            dist = np.linalg.norm(d)
            n = d / dist
            c = n @ p + 0.5 * dist - rs  # n . x <= c
            # a large box on the allowed side of the line n . x = c
            t = np.array([-n[1], n[0]])
            base = n * c
            half = Polygon([base + big * t, base - big * t, base - big * t - big * n, base + big * t - big * n])
            poly = poly.intersection(half)
        cells.append(poly)
    return cells


def collision_free(n, rng, side, rs=RS):
    """n points in [-side, side]^2, pairwise >= 2.002 rs, by rejection sampling."""
    pts = np.empty((0, 2))
    for _ in range(200 * n):
        if len(pts) == n:
            return pts
        q = rng.uniform(-side, side, 2)
        if len(pts) == 0 or np.min(np.linalg.norm(pts - q, axis=1)) >= 2 * rs * 1.001:
            pts = np.vstack([pts, q])
    raise RuntimeError(f"could not place {n} robots in a {2 * side} m box")


def assert_cells_equal(cells, oracle, tol=1e-6):
    for i, (c, o) in enumerate(zip(cells, oracle)):
        if o.is_empty or o.area < 1e-12:
            assert len(c) == 0 or polygon_area(c) < 1e-9, f"cell {i} should be empty"
            continue
        assert len(c) >= 3, f"cell {i} is empty but the oracle's is not"
        assert polygon_area(c) > 0, f"cell {i} is not CCW"
        # Hausdorff distance (for convex polygons it bounds the area difference by
        # perimeter x distance); not GEOS's symmetric difference, whose overlay of two
        # polygons equal to 1e-16 can return garbage
        gap = shapely.hausdorff_distance(Polygon(c), o)
        assert gap < tol, f"cell {i} differs from the oracle by {gap} m"


@pytest.mark.parametrize("n", [1, 2, 3, 5, 30, 120])
def test_equals_all_pairs_oracle_random(n):
    rng = np.random.default_rng(n)
    pts = collision_free(n, rng, side=0.8 * np.sqrt(n) + 1)
    ws = np.array([[-10.0, -9.0], [11.0, -10.0], [12.0, 10.0], [-9.0, 11.0]]) * (1 + np.sqrt(n) / 5)
    cells = buffered_voronoi_cells(pts, RS, ws)
    assert len(cells) == n
    assert_cells_equal(cells, oracle_cells(pts, RS, Polygon(ws)))


def test_open_plane_uses_documented_box():
    pts = collision_free(60, np.random.default_rng(7), side=5)
    cells = buffered_voronoi_cells(pts, RS)
    b = open_plane_bounds(pts)
    assert_cells_equal(cells, oracle_cells(pts, RS, box(*b[0], *b[2])))


def test_workspace_orientation_does_not_matter():
    pts = collision_free(20, np.random.default_rng(3), side=3)
    ws = np.array([[-5.0, -5], [5, -5], [5, 5], [-5, 5]])
    a = buffered_voronoi_cells(pts, RS, ws)
    b = buffered_voronoi_cells(pts, RS, ws[::-1])
    for x, y in zip(a, b):
        assert Polygon(x).hausdorff_distance(Polygon(y)) < 1e-12


@pytest.mark.parametrize(
    "name,points",
    [
        ("one", np.array([[0.3, -0.2]])),
        ("two", np.array([[0.0, 0.0], [1.0, 0.5]])),
        ("collinear", np.stack([np.linspace(-20, 20, 80), 0.5 * np.linspace(-20, 20, 80) + 1], axis=1)),
        (
            "perfect circle",
            6 * np.stack([np.cos(np.arange(64) * 2 * np.pi / 64), np.sin(np.arange(64) * 2 * np.pi / 64)], 1),
        ),
        ("far apart", np.array([[0.0, 0.0], [1e4, 0.0], [0.0, 1e4], [5e3, 5e3 + 1]])),
        ("square grid", np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 2)),
    ],
)
def test_degenerate_inputs(name, points):
    cells = buffered_voronoi_cells(points, RS)
    b = open_plane_bounds(points)
    assert_cells_equal(cells, oracle_cells(points, RS, box(*b[0], *b[2])))
    for p, c in zip(points, cells):
        assert Polygon(c).buffer(1e-9).contains(shapely.Point(p))


BACKENDS = ["qhull", "triangle"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_delaunay_backends_prune_and_stay_exact_for_large_n(backend):
    pts = collision_free(SMALL_N * 4, np.random.default_rng(11), side=7)
    ptr, _idx = voronoi_neighbours(pts, backend)
    assert np.diff(ptr).mean() < 8  # pruned: not all pairs
    b = open_plane_bounds(pts)
    cells = compute_cells(pts, RS, neighbours=backend).as_list()
    assert_cells_equal(cells, oracle_cells(pts, RS, box(*b[0], *b[2])))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind", ["collinear", "perfect circle", "grid"])
def test_delaunay_backends_on_degenerate_inputs_match_all_pairs(backend, kind):
    n = 150
    if kind == "collinear":
        pts = np.stack([np.linspace(-40, 40, n), np.full(n, 2.0)], axis=1)
    elif kind == "perfect circle":
        a = 2 * np.pi * np.arange(n) / n
        pts = 30 * np.stack([np.cos(a), np.sin(a)], axis=1)
    else:
        pts = np.stack(np.meshgrid(np.arange(15.0), np.arange(10.0)), -1).reshape(-1, 2)
    fast = compute_cells(pts, RS, neighbours=backend)
    ref = compute_cells(pts, RS, neighbours="all_pairs")
    assert np.array_equal(fast.counts, ref.counts)
    for a, b in zip(fast.as_list(), ref.as_list()):  # same polygon, maybe another first vertex
        assert shapely.hausdorff_distance(Polygon(a), Polygon(b)) < 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_duplicate_robots_get_empty_cells(backend):
    pts = collision_free(SMALL_N + 20, np.random.default_rng(5), side=6)
    pts = np.vstack([pts, pts[3]])
    cells = compute_cells(pts, RS, neighbours=backend).as_list()
    assert len(cells[3]) == 0 and len(cells[-1]) == 0


def test_bad_input_messages():
    with pytest.raises(ValueError, match="positions"):
        buffered_voronoi_cells(np.array([[0.0, np.nan]]), RS)
    with pytest.raises(ValueError, match="safety_radius"):
        buffered_voronoi_cells(np.zeros((2, 2)) + [[0, 0], [1, 1]], -1.0)
    with pytest.raises(ValueError, match="not convex"):
        buffered_voronoi_cells(np.zeros((1, 2)), RS, [[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]])


@st.composite
def configurations(draw):
    n = draw(st.integers(1, 70))
    seed = draw(st.integers(0, 2**32 - 1))
    spread = draw(st.floats(1.6, 3.0))
    rs = draw(st.floats(0.05, 0.5))
    pts = collision_free(n, np.random.default_rng(seed), side=spread * rs * np.sqrt(n) * 2 + rs, rs=rs)
    return pts, rs


@settings(max_examples=40, deadline=None)
@given(configurations())
def test_each_robot_in_own_cell_and_cells_2rs_apart(conf):
    pts, rs = conf
    cells = compute_cells(pts, rs)
    polys = [Polygon(c) for c in cells.as_list()]
    for p, poly in zip(pts, polys):
        assert not poly.is_empty
        assert poly.buffer(1e-9).contains(shapely.Point(p))
    tree = shapely.STRtree(polys)
    for i, poly in enumerate(polys):
        for j in tree.query(poly.buffer(2 * rs)):
            if j != i:
                assert poly.distance(polys[j]) >= 2 * rs - 1e-9


@settings(max_examples=25, deadline=None)
@given(configurations(), st.floats(-np.pi, np.pi), st.floats(-50, 50), st.floats(-50, 50))
def test_cells_equivariant_under_rigid_motion_and_permutation(conf, angle, tx, ty):
    pts, rs = conf
    ws = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * (np.abs(pts).max() + 3)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    perm = np.random.default_rng(len(pts)).permutation(len(pts))
    move = lambda x: x @ rot.T + [tx, ty]  # noqa: E731
    base = buffered_voronoi_cells(pts, rs, ws)
    moved = buffered_voronoi_cells(move(pts)[perm], rs, move(ws))
    scale = 1.0 + np.abs(move(ws)).max()
    for k, i in enumerate(perm):
        assert (len(base[i]) == 0) == (len(moved[k]) == 0)
        if len(base[i]) == 0:
            continue
        # Hausdorff distance, not the area of a symmetric difference: GEOS's overlay of two
        # polygons equal to 1e-16 can return garbage (seen: both 14.39 m^2, "difference" 28.8)
        a, b = Polygon(move(base[i])), Polygon(moved[k])
        assert a.hausdorff_distance(b) <= 1e-9 * scale


def test_per_robot_base_polygons_clip_each_cell_separately():
    pts = collision_free(60, np.random.default_rng(21), side=5)
    left = np.array([[-20.0, -20], [0.5, -20], [0.5, 20], [-20, 20]])
    right = np.array([[-0.5, -20.0], [20, -20], [20, 20], [-0.5, 20]])
    use_left = pts[:, 0] < 0
    verts = np.concatenate([left if u else right for u in use_left])
    offsets = np.arange(0, 4 * len(pts) + 1, 4)
    cells = compute_cells(pts, RS, base_polygons=(verts, offsets)).as_list()
    ref_left, ref_right = oracle_cells(pts, RS, Polygon(left)), oracle_cells(pts, RS, Polygon(right))
    expected = [ref_left[i] if u else ref_right[i] for i, u in enumerate(use_left)]
    assert_cells_equal(cells, expected)
