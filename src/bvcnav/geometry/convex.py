"""Convex polygon algebra: clipping, erosion, offsets, intersections, segment tests.

Polygons are ``(M, 2)`` CCW vertex arrays in m; half-plane form ``A x <= b``
with outward unit normals ``A`` (:func:`bvcnav.geometry.polygon.polygon_halfplanes`).
Used by the workspace model (:mod:`bvcnav.workspace`), the router and the
scenario validation; the per-robot hot path is in numba kernels elsewhere.
"""

from __future__ import annotations

import numpy as np

from ..tolerances import INSIDE_TOL
from .polygon import polygon_area, polygon_halfplanes, vertex_tolerance

__all__ = [
    "erode_polygon",
    "offset_polygon",
    "capped_offset_halfplanes",
    "MITER_LIMIT",
    "intersect_convex",
    "halfplane_intersection",
    "segments_clear",
    "pad_halfplanes",
    "pad_vertices",
]


def _clip_numpy(poly: np.ndarray, n: np.ndarray, c: float) -> np.ndarray:
    """Clip a convex CCW polygon ``(M, 2)`` by ``n . x <= c`` (Sutherland-Hodgman)."""
    if len(poly) == 0:
        return poly
    s = poly @ n - c
    out = []
    m = len(poly)
    for k in range(m):
        k2 = (k + 1) % m
        if s[k] <= 0:
            out.append(poly[k])
        if (s[k] <= 0) != (s[k2] <= 0):
            t = s[k] / (s[k] - s[k2])
            out.append(poly[k] + t * (poly[k2] - poly[k]))
    return np.array(out, dtype=float).reshape(-1, 2)


def _clean(poly: np.ndarray) -> np.ndarray:
    """Drop repeated vertices; empty ``(0, 2)`` if fewer than 3 remain or no area.

    Absolute tolerances (:func:`~bvcnav.geometry.polygon.vertex_tolerance`, a
    few ulps of the coordinates), so a small polygon far from the origin keeps
    its vertices; "no area" means thinner than that tolerance.
    """
    if len(poly) == 0:
        return np.zeros((0, 2))
    tol = vertex_tolerance(poly)
    keep = np.max(np.abs(poly - np.roll(poly, 1, axis=0)), axis=1) > tol
    poly = poly[keep] if keep.any() else poly[:1]
    if len(poly) < 3:
        return np.zeros((0, 2))
    perimeter = float(np.linalg.norm(poly - np.roll(poly, 1, axis=0), axis=1).sum())
    if polygon_area(poly) <= tol * perimeter:
        return np.zeros((0, 2))
    return poly


def halfplane_intersection(A: np.ndarray, b: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The convex polygon ``{x in box : A x <= b}``.

    Parameters
    ----------
    A : (M, 2) array
    b : (M,) array, m
    box : (V, 2) CCW convex polygon that bounds the result, m

    Returns
    -------
    (K, 2) CCW polygon, m; ``(0, 2)`` when empty or degenerate.
    """
    poly = np.asarray(box, dtype=float)
    for n, c in zip(np.asarray(A, float), np.asarray(b, float)):
        poly = _clip_numpy(poly, n, c)
        if len(poly) == 0:
            break
    return _clean(poly)


def erode_polygon(vertices, distance: float) -> np.ndarray:
    """Convex polygon eroded by a disc: every edge moved inwards by ``distance``.

    Parameters
    ----------
    vertices : (M, 2) CCW convex polygon, m
    distance : float, m, >= 0

    Returns
    -------
    (K, 2) CCW polygon ``{x : dist(x, complement) >= distance}``, m; ``(0, 2)``
    if the polygon is too thin.

    Examples
    --------
    >>> sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    >>> erode_polygon(sq, 0.5).min(axis=0).tolist(), erode_polygon(sq, 0.5).max(axis=0).tolist()
    ([0.5, 0.5], [1.5, 1.5])
    """
    v = np.asarray(vertices, dtype=float)
    A, b = polygon_halfplanes(v)
    return halfplane_intersection(A, b - distance, v)


#: Default miter limit of :func:`offset_polygon` and :func:`capped_offset_halfplanes`, in units of the
#: offset distance: a right-angle corner's miter (``sqrt 2``) is kept exactly, sharper corners are bevelled.
MITER_LIMIT = float(np.sqrt(2.0))


def capped_offset_halfplanes(vertices, distance: float, miter_limit: float = MITER_LIMIT):
    """Half-planes of a convex polygon offset by ``distance`` with a capped miter.

    Every edge ``a_e . x <= b_e`` moves out by ``distance``; at every vertex
    ``v`` whose miter reaches farther than ``miter_limit * distance`` (a turn
    of the outward normal sharper than ``2 arccos(1 / miter_limit)``, 90
    degrees for the default ``sqrt 2``), the bevel ``n_v . x <= n_v . v +
    miter_limit * distance`` is added, ``n_v`` the unit bisector of the two
    edge normals. ``n_v`` lies in the normal cone of ``v``, so ``n_v . v`` is
    the support value of the polygon in direction ``n_v`` and every point
    within ``distance`` of the polygon satisfies the bevel: the result still
    contains the disc-grown polygon ``{x : dist(x, P) <= distance}``. Its
    corners lie within ``sqrt(miter_limit^2 + 1) distance`` of the polygon
    (``sqrt 3 distance`` by default), where the plain miter of a sliver's
    sharp corner reaches ``distance / sin(half its angle)``.

    Parameters
    ----------
    vertices : (M, 2) CCW convex polygon, m
    distance : float, m
        Non-positive: the edges only, no bevels.
    miter_limit : float, >= 1

    Returns
    -------
    A : (K, 2) outward unit normals, K in [M, 2 M]
    b : (K,) offsets, m
    """
    v = np.asarray(vertices, dtype=float)
    A, b = polygon_halfplanes(v)
    b = b + distance
    if distance <= 0 or not len(v):
        return A, b
    prev = np.roll(A, 1, axis=0)  # normal of the edge ending at vertex k
    cos_turn = np.einsum("ij,ij->i", prev, A)  # cos of the turn between the two normals
    # miter length distance / cos(turn / 2) > limit * distance  <=>  cos(turn) < 2 / limit^2 - 1
    sharp = cos_turn < 2.0 / miter_limit**2 - 1.0 - 1e-12
    if not sharp.any():
        return A, b
    bis = prev[sharp] + A[sharp]
    bis /= np.linalg.norm(bis, axis=1, keepdims=True)
    cap = np.einsum("ij,ij->i", bis, v[sharp]) + miter_limit * distance
    return np.concatenate([A, bis]), np.concatenate([b, cap])


def offset_polygon(vertices, distance: float, miter_limit: float = MITER_LIMIT) -> np.ndarray:
    """Convex polygon with every edge moved outwards by ``distance``, the miter capped.

    The result contains the disc-grown polygon ``{x : dist(x, P) <= distance}``
    and no corner lies farther than ``sqrt(miter_limit^2 + 1) distance``
    from ``P`` (:func:`capped_offset_halfplanes`; ``inf``: the plain miter).

    Parameters
    ----------
    vertices : (M, 2) CCW convex polygon, m
    distance : float, m, >= 0
    miter_limit : float, >= 1

    Returns
    -------
    (K, 2) CCW polygon, m, K in [M, 2 M]

    Examples
    --------
    >>> sliver = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 0.1]])
    >>> bool(np.abs(offset_polygon(sliver, 0.5)).max() < 10.0 + 0.5 * np.sqrt(3) + 1e-9)
    True
    """
    v = np.asarray(vertices, dtype=float)
    A, b = capped_offset_halfplanes(v, distance, miter_limit)
    lo, hi = v.min(axis=0), v.max(axis=0)
    # Miter vertices lie within distance / sin(half the sharpest turn); a generous box.
    pad = 1e3 * (distance + float((hi - lo).max()))
    box = np.array(
        [[lo[0] - pad, lo[1] - pad], [hi[0] + pad, lo[1] - pad], [hi[0] + pad, hi[1] + pad], [lo[0] - pad, hi[1] + pad]]
    )
    return halfplane_intersection(A, b, box)


def intersect_convex(p, q) -> np.ndarray:
    """Intersection of two convex CCW polygons, ``(K, 2)`` CCW or ``(0, 2)``."""
    q = np.asarray(q, dtype=float)
    if len(q) == 0 or len(p) == 0:
        return np.zeros((0, 2))
    A, b = polygon_halfplanes(q)
    return halfplane_intersection(A, b, p)


def pad_halfplanes(polys) -> tuple[np.ndarray, np.ndarray]:
    """Padded half-plane form: ``A (K, E, 2)``, ``b (K, E)``; padding rows are ``0 . x <= 1``."""
    k = len(polys)
    e = max((len(p) for p in polys), default=1)
    A = np.zeros((k, e, 2))
    b = np.ones((k, e))
    for j, p in enumerate(polys):
        a, c = polygon_halfplanes(p)
        A[j, : len(p)] = a
        b[j, : len(p)] = c
    return A, b


def pad_vertices(polys) -> tuple[np.ndarray, np.ndarray]:
    """Padded vertices ``(K, E, 2)`` (padding repeats the last vertex) and counts ``(K,)``."""
    k = len(polys)
    e = max((len(p) for p in polys), default=1)
    V = np.zeros((k, e, 2))
    counts = np.zeros(k, dtype=np.int64)
    for j, p in enumerate(polys):
        V[j, : len(p)] = p
        V[j, len(p) :] = p[-1]
        counts[j] = len(p)
    return V, counts


#: Segment x edge count above which :func:`segments_clear` runs the numba kernel (early exits).
_KERNEL_SIZE = 200_000
#: Polygons from which the kernel bins them in a uniform grid (each segment tests those along it).
_GRID_MIN_POLYGONS = 24


def segments_clear(a: np.ndarray, b: np.ndarray, A: np.ndarray, c: np.ndarray, eps: float = INSIDE_TOL) -> np.ndarray:
    """Whether each segment ``a -> b`` misses every convex polygon ``A x <= c`` (Cyrus-Beck).

    A segment that only touches a polygon's boundary (overlap of parametric
    length ``<= eps``) counts as clear.

    Parameters
    ----------
    a, b : (S, 2) arrays, m
    A : (K, E, 2) outward normals; c : (K, E) offsets (padding rows ``0 . x <= 1``)

    Returns
    -------
    (S,) bool
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.shape[0] == 0 or len(a) == 0:
        return np.ones(len(a), dtype=bool)
    if len(a) * A.shape[0] * A.shape[1] > _KERNEL_SIZE:
        from .segment_kernels import polygon_boxes, segments_clear_grid_kernel, segments_clear_kernel

        # numba, loaded only for large scenes; many polygons: binned in a grid (same result)
        A = np.ascontiguousarray(A, dtype=float)
        c = np.ascontiguousarray(c, dtype=float)
        a2, b2 = np.ascontiguousarray(a.reshape(-1, 2)), np.ascontiguousarray(b.reshape(-1, 2))
        if A.shape[0] >= _GRID_MIN_POLYGONS:
            return segments_clear_grid_kernel(a2, b2, A, c, polygon_boxes(A, c), float(eps))
        return segments_clear_kernel(a2, b2, A, c, float(eps))
    d = b - a
    na = np.einsum("kej,sj->ske", A, a)  # (S, K, E)
    nd = np.einsum("kej,sj->ske", A, d)
    rhs = c[None] - na  # t * nd <= rhs
    with np.errstate(divide="ignore", invalid="ignore"):
        t = rhs / nd
    t_hi = np.where(nd > 0, t, np.inf).min(axis=2)
    t_lo = np.where(nd < 0, t, -np.inf).max(axis=2)
    parallel_out = ((nd == 0) & (rhs < 0)).any(axis=2)
    lo = np.maximum(t_lo, 0.0)
    hi = np.minimum(t_hi, 1.0)
    length = np.linalg.norm(d, axis=1)[:, None]
    hit = (hi - lo) * np.maximum(length, 1e-300) > eps
    hit &= ~parallel_out
    return ~hit.any(axis=1)
