"""The grid-binned segment kernel gives exactly the all-polygons kernel's answer.

Validation and routing test every roadmap leg against every grown obstacle
(:func:`bvcnav.geometry.convex.segments_clear`); with many obstacles the kernel
bins them in a uniform grid and tests each segment only against those along it.
A wrong bin would let a route through a wall, so the two kernels are compared on
random obstacle fields, segments ending on obstacle corners and edges, and
degenerate polygons (hypothesis).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from bvcnav.geometry import convex
from bvcnav.geometry.segment_kernels import polygon_boxes, segments_clear_grid_kernel, segments_clear_kernel


def _halfplanes(polys, pad=2):
    """Padded ``A (K, E, 2)``, ``c (K, E)`` of CCW convex polygons (rows ``0 . x <= 1`` after each)."""
    e = max(len(p) for p in polys) + pad
    A, c = np.zeros((len(polys), e, 2)), np.ones((len(polys), e))
    for k, p in enumerate(polys):
        d = np.roll(p, -1, axis=0) - p
        n = np.column_stack([d[:, 1], -d[:, 0]])  # outward for CCW
        A[k, : len(p)] = n
        c[k, : len(p)] = np.einsum("ij,ij->i", n, p)
    return A, c


def _field(rng, k, size):
    polys = []
    for _ in range(k):
        centre = rng.uniform(0, size, 2)
        pts = centre + rng.normal(0, rng.uniform(0.05, 0.08 * size), (rng.integers(3, 9), 2))
        hull = ConvexHull(pts)
        polys.append(pts[hull.vertices])  # CCW
    return polys


def _segments(rng, polys, size, n):
    a = rng.uniform(-0.1 * size, 1.1 * size, (n, 2))
    b = a + rng.normal(0, rng.choice([0.05, 0.3, 1.0]) * size, (n, 2))
    corners = np.concatenate(polys)
    i = rng.integers(0, len(corners), (n // 2, 2))
    mid = 0.5 * (corners + np.roll(corners, -1, axis=0))  # edge midpoints (and chords between polygons)
    j = rng.integers(0, len(mid), n // 4)
    return np.concatenate([a, corners[i[:, 0]], mid[j]]), np.concatenate([b, corners[i[:, 1]], corners[j]])


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 120),
    size=st.sampled_from([1.0, 40.0, 3e4]),
    offset=st.sampled_from([0.0, 5e5]),
    eps=st.sampled_from([0.0, 1e-9, 1e-6]),
)
def test_grid_kernel_equals_the_all_polygons_kernel(seed, k, size, offset, eps):
    rng = np.random.default_rng(seed)
    polys = _field(rng, k, size)
    a, b = _segments(rng, polys, size, 400)
    A, c = _halfplanes([p + offset for p in polys])  # far from the origin too (UTM-size coordinates)
    a, b = a + offset, b + offset
    ref = segments_clear_kernel(a, b, A, c, eps)
    got = segments_clear_grid_kernel(a, b, A, c, polygon_boxes(A, c), eps)
    assert np.array_equal(got, ref)
    assert (~ref).any() or k < 3  # the fields block some segments: the test has teeth


def test_boxes_hold_every_polygon_and_degenerate_ones_are_always_tested():
    rng = np.random.default_rng(3)
    polys = _field(rng, 30, 10.0)
    A, c = _halfplanes(polys)
    boxes = polygon_boxes(A, c)
    for p, box in zip(polys, boxes):
        assert (p >= box[:2]).all() and (p <= box[2:]).all()
    # a half-plane alone (unbounded) and an empty polygon get infinite boxes: tested for every segment
    A2 = np.concatenate([A, np.array([[[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]] + [[0.0, 0.0]] * (A.shape[1] - 3)])])
    c2 = np.concatenate([c, np.array([[-100.0] + [1.0] * (A.shape[1] - 1)])])  # x <= -100
    boxes2 = polygon_boxes(A2, c2)
    assert np.isinf(boxes2[-1]).all()
    a = np.array([[-200.0, 5.0], [0.0, 0.0]])
    b = np.array([[-150.0, 5.0], [1.0, 1.0]])
    ref = segments_clear_kernel(a, b, A2, c2, 0.0)
    got = segments_clear_grid_kernel(a, b, A2, c2, boxes2, 0.0)
    assert np.array_equal(got, ref) and not got[0]  # the far segment hits the half-plane


def test_segments_clear_uses_the_grid_for_many_polygons_with_the_same_answer(monkeypatch):
    rng = np.random.default_rng(5)
    polys = _field(rng, 80, 30.0)
    A, c = _halfplanes(polys)
    a, b = _segments(rng, polys, 30.0, 3000)
    grid = convex.segments_clear(a, b, A, c)
    monkeypatch.setattr(convex, "_GRID_MIN_POLYGONS", 10**9)  # the all-polygons kernel
    plain = convex.segments_clear(a, b, A, c)
    monkeypatch.setattr(convex, "_KERNEL_SIZE", 10**18)  # the array form
    array_form = convex.segments_clear(a, b, A, c)
    assert np.array_equal(grid, plain) and np.array_equal(grid, array_form)
    assert (~grid).any() and grid.any()
