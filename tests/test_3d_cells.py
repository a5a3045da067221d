"""3D buffered cells: oracle (all pairs, Qhull's HalfspaceIntersection, a reference QP), degenerate inputs, safety."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import HalfspaceIntersection

from bvcnav.space3d.builtin import fibonacci_sphere
from bvcnav.space3d.cells import box_halfspaces, buffered_cells_3d, scale_z
from bvcnav.space3d.closest import EMPTY, SOLVED, project_polyhedron
from bvcnav.space3d.geometric import geometric_step_3d
from bvcnav.space3d.neighbours import SMALL_N_3D, voronoi_neighbours_3d

R = 0.2


def _spread(n: int, seed: int, side: float, min_sep: float, downwash: float = 1.0) -> np.ndarray:
    """n points in a cube, pairwise >= min_sep apart in the scaled metric (rejection sampling)."""
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        x = rng.uniform(-side, side, 3)
        if all(np.linalg.norm(scale_z(x - y, downwash)) >= min_sep for y in pts):
            pts.append(x)
    return np.array(pts)


def _oracle_halfspaces(p: np.ndarray, i: int, r: float, c: float, lo, hi):
    """All-pairs cell of robot i straight from the definition (q = S p), in real coordinates, A x <= b."""
    s = np.array([1.0, 1.0, 1.0 / c])
    q = p * s
    rows, rhs = [], []
    for j in range(len(p)):
        if j == i:
            continue
        d = q[j] - q[i]
        n = d / np.linalg.norm(d)
        # n . (S x - (q_i + q_j)/2) <= -r   <=>   (S n) . x <= n . (q_i + q_j)/2 - r
        rows.append(n * s)
        rhs.append(n @ (q[i] + q[j]) / 2 - r)
    a, b = box_halfspaces(lo, hi)
    return np.vstack([rows, a]), np.concatenate([rhs, b])


def _vertices(a: np.ndarray, b: np.ndarray, interior: np.ndarray) -> np.ndarray:
    return HalfspaceIntersection(np.column_stack([a, -b]), interior).intersections


def _reference_qp(a: np.ndarray, b: np.ndarray, g: np.ndarray) -> np.ndarray:
    import clarabel
    import scipy.sparse as sp

    s = clarabel.DefaultSettings()
    s.verbose = False
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(np.eye(3)), -g, sp.csc_matrix(a), b, [clarabel.NonnegativeConeT(len(b))], s
    ).solve()
    assert str(sol.status) in ("Solved", "AlmostSolved")
    return np.array(sol.x)


configs = st.tuples(
    st.integers(2, 40),  # robots
    st.integers(0, 2**31 - 1),  # seed
    st.sampled_from([1.0, 2.0, 0.5]),  # downwash
)


@settings(max_examples=25, deadline=None)
@given(configs)
def test_cells_equal_the_all_pairs_polyhedra(cfg):
    """Each cell (Delaunay neighbours + box) equals the all-pairs definition: vertices of each satisfy the other."""
    n, seed, c = cfg
    p = _spread(n, seed, 1.5 + 0.15 * n ** (1 / 3), 2 * R + 0.02, c)
    lo, hi = p.min(axis=0) - 1.0, p.max(axis=0) + 1.0
    cells = buffered_cells_3d(p, R, downwash=c, workspace=box_halfspaces(lo, hi), numerical_margin=0.0)
    for i in range(n):
        oa, ob = _oracle_halfspaces(p, i, R, c, lo, hi)
        ours = cells.vertices(i, (lo, hi))
        assert len(ours) >= 4
        assert (ours @ oa.T - ob).max() <= 1e-7  # ours inside the oracle's
        a, b = cells.halfspaces(i)
        theirs = _vertices(oa, ob, p[i])
        assert (theirs @ a.T - b).max() <= 1e-7  # the oracle's inside ours


@settings(max_examples=25, deadline=None)
@given(configs, st.integers(0, 2**31 - 1))
def test_closest_point_matches_a_reference_qp(cfg, tseed):
    n, seed, c = cfg
    p = _spread(n, seed, 1.5 + 0.15 * n ** (1 / 3), 2 * R + 0.02, c)
    lo, hi = p.min(axis=0) - 1.0, p.max(axis=0) + 1.0
    cells = buffered_cells_3d(p, R, downwash=c, workspace=box_halfspaces(lo, hi))
    g = np.random.default_rng(tseed).uniform(lo - 1, hi + 1, p.shape)
    x, ok = cells.closest_points(g)
    assert ok.all()
    assert cells.violation(x).max() <= 1e-10
    for i in range(min(n, 8)):
        a, b = cells.halfspaces(i)
        ref = _reference_qp(a, b, g[i])
        # ours is exact and feasible: no farther from the target than the interior-point
        # reference (up to its tolerance), and at the same point (the projection is unique)
        assert np.linalg.norm(x[i] - g[i]) <= np.linalg.norm(ref - g[i]) + 1e-6
        assert np.linalg.norm(x[i] - ref) <= 1e-4


def test_active_set_solver_on_random_polyhedra_vs_reference():
    """The exact dual active-set solver vs clarabel on random (possibly empty) polyhedra."""
    rng = np.random.default_rng(7)
    for _it in range(300):
        k = int(rng.integers(1, 25))
        a = rng.normal(size=(k, 3))
        a /= np.linalg.norm(a, axis=1)[:, None]
        h = rng.uniform(0.0, 1.0, k)
        g = rng.normal(size=3) * 3
        x = np.zeros(3)
        assert project_polyhedron(a, h, g, x) == SOLVED  # 0 is feasible
        assert (a @ x - h).max() <= 1e-10
        assert np.linalg.norm(x - _reference_qp(a, h, g)) <= 1e-5
    # an empty polyhedron: two opposite half-spaces leaving no room
    x = np.zeros(3)
    a = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    assert project_polyhedron(a, np.array([-0.5, -0.5]), np.zeros(3), x) == EMPTY


@settings(max_examples=40, deadline=None)
@given(configs, st.integers(0, 2**31 - 1), st.sampled_from([0.05, 0.2, 1.0]))
def test_one_step_keeps_every_pair_apart(cfg, tseed, step):
    """Zhou's Theorem 1 in 3D: after one geometric step all pairs stay >= 2 r_s in the scaled metric."""
    n, seed, c = cfg
    p = _spread(n, seed, 1.0 + 0.1 * n ** (1 / 3), 2 * R, c)  # touching pairs allowed
    g = np.random.default_rng(tseed).uniform(-3, 3, p.shape)
    cells = buffered_cells_3d(p, R, downwash=c)
    nxt, _held = geometric_step_3d(cells, g, step)
    q = scale_z(nxt, c)
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 2 * R
    assert np.linalg.norm(nxt - p, axis=1).max() <= step * (1 + 1e-12)


def _same_cells(p, c=1.0):
    """Cells from the neighbour search equal the all-pairs cells (closest points of random targets agree)."""
    n = len(p)
    allp = np.broadcast_to(np.arange(n), (n, n))[~np.eye(n, dtype=bool)].reshape(-1).astype(np.int64)
    ptr = np.arange(0, n * (n - 1) + 1, n - 1, dtype=np.int64)
    ours = buffered_cells_3d(p, R, downwash=c)
    ref = buffered_cells_3d(p, R, downwash=c, neighbour_graph=(ptr, allp))
    g = np.random.default_rng(1).uniform(-10, 10, p.shape)
    x, ok = ours.closest_points(g)
    y, ok2 = ref.closest_points(g)
    assert (ok == ok2).all()
    assert np.abs(x - y).max() <= 1e-9


@pytest.mark.parametrize(
    "name",
    ["coplanar", "collinear", "cospherical", "grid", "few", "cube_corners"],
)
def test_degenerate_inputs_give_the_all_pairs_cells(name):
    rng = np.random.default_rng(3)
    if name == "coplanar":  # one flight layer, N above the all-pairs threshold
        xy = _spread(60, 0, 4.0, 0.5)[:, :2]
        p = np.column_stack([xy, np.full(60, 1.5)])
    elif name == "collinear":
        p = np.column_stack([np.arange(40) * 0.5, np.arange(40) * 0.25, np.zeros(40)])
    elif name == "cospherical":
        p = fibonacci_sphere(200) * 5.0
    elif name == "grid":  # many co-spherical quadruples
        g = np.arange(4) * 0.6
        p = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    elif name == "few":
        p = rng.uniform(-1, 1, (4, 3)) * np.array([3, 3, 3]) + np.arange(4)[:, None]
    else:
        p = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    assert len(p) > SMALL_N_3D or name in ("few", "cube_corners")
    ptr, _idx = voronoi_neighbours_3d(np.ascontiguousarray(p))
    assert len(ptr) == len(p) + 1 and (np.diff(ptr) > 0).all()
    _same_cells(p)


def test_duplicate_robots_get_empty_cells_and_stay_put():
    p = _spread(40, 5, 3.0, 0.5)
    p[7] = p[3]
    cells = buffered_cells_3d(p, R)
    g = p + 1.0
    _, ok = cells.closest_points(g)
    assert not ok[3] and not ok[7]
    nxt, held = geometric_step_3d(cells, g, 0.2)
    assert (nxt[[3, 7]] == p[[3, 7]]).all() and held >= 2


def test_inputs_are_not_modified_and_any_array_like_works():
    p = _spread(30, 2, 2.0, 0.5).astype(np.float32)
    p.setflags(write=False)
    strided = np.asfortranarray(p)[::1]
    a = buffered_cells_3d(p, R)
    b = buffered_cells_3d(strided.tolist(), R)
    assert np.array_equal(a.offsets, b.offsets)
    with pytest.raises(ValueError, match=r"^positions: expected an array of shape \(N, 3\)"):
        buffered_cells_3d(np.zeros((4, 2)), R)
    with pytest.raises(ValueError, match="^downwash"):
        buffered_cells_3d(p, R, downwash=0.0)


def test_downwash_ellipsoids_are_separated_exactly():
    """Two robots stacked vertically need 2 c r_s; side by side 2 r_s (the scaled metric)."""
    c = 2.5
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0], [5.0, 0.0, 0.0], [5.5, 0.0, 0.0]])
    cells = buffered_cells_3d(p, R, downwash=c, numerical_margin=0.0)
    # stacked pair pulled together: they stop 2 c r_s apart vertically
    x, _ = cells.closest_points([[0, 0, 3.0], [0, 0, 0.0], [5.5, 0, 0], [5.0, 0, 0]])
    assert x[1, 2] - x[0, 2] == pytest.approx(2 * c * R)
    assert x[3, 0] - x[2, 0] == pytest.approx(2 * R)
