"""Simple (possibly non-convex) polygons as convex pieces: workspaces and obstacles.

The cell layer works with convex polygons only: a convex workspace clips every
cell, and each convex obstacle gives one separating half-plane per robot
(:mod:`bvcnav.workspace`). A user's room or obstacle is often not convex (an L-shaped
hall, a U-shaped shelf). Both reduce exactly to the convex model:

- a simple polygon ``P`` as a workspace is its convex hull ``H`` minus the *pockets*
  ``H \\ P``; each pocket is cut into convex pieces (:func:`~bvcnav.geometry.decompose.convex_pieces`)
  that become obstacles, so ``P = H \\ (pieces)`` and a point is in ``P`` exactly when
  it is in ``H`` and in no piece's interior;
- a simple polygon as an obstacle is the union of its convex pieces.

Nothing changes for a convex polygon: it is returned as the one piece (or as the
hull with no pockets).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from .decompose import convex_pieces
from .polygon import NotConvexError, as_convex_polygon, vertex_tolerance

__all__ = ["as_simple_polygon", "hull_and_pockets", "obstacle_pieces", "point_locations"]


def as_simple_polygon(vertices, name: str = "polygon") -> np.ndarray:
    """Validate a simple polygon (convex or not): counter-clockwise, repeated vertices dropped.

    Parameters
    ----------
    vertices : (M, 2) array_like, m
        Either orientation; a closing vertex equal to the first is dropped.
    name : str
        Field name for error messages.

    Returns
    -------
    (M', 2) float array, m
        Counter-clockwise, read-only.

    Raises
    ------
    ValueError
        If the polygon has fewer than 3 distinct vertices, zero area, or two of its
        edges meet anywhere but at a shared vertex (not simple); the message starts
        with ``name``.

    Examples
    --------
    >>> as_simple_polygon([[0, 0], [0, 2], [1, 2], [1, 1], [2, 1], [2, 0]]).tolist()[:3]
    [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    """
    try:
        return as_convex_polygon(vertices, name)
    except NotConvexError:
        pass
    v = np.array(vertices, dtype=float)
    tol = vertex_tolerance(v)
    keep = np.max(np.abs(v - np.roll(v, 1, axis=0)), axis=1) > tol
    v = v[keep]
    a = v
    b = np.roll(v, -1, axis=0)
    m = len(v)
    lo, hi = np.minimum(a, b) - tol, np.maximum(a, b) + tol
    block = max(1, 2_000_000 // m)  # (block, m) candidate masks: bounded memory for long boundaries
    for start in range(0, m, block):
        rows = np.arange(start, min(start + block, m))
        # candidate pairs: edges that share no vertex and whose bounding boxes overlap
        cand = (rows[:, None] + 2 <= np.arange(m)[None, :]) & ~((rows[:, None] == 0) & (np.arange(m)[None, :] == m - 1))
        cand &= np.all((lo[rows, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[rows, None, :]), axis=2)
        ii, j = np.nonzero(cand)
        i = rows[ii]
        hit = _edges_meet(a, b, i, j, tol)
        if hit.any():
            k = int(np.flatnonzero(hit)[0])
            raise ValueError(f"{name}: polygon is not simple (its edges {int(i[k])} and {int(j[k])} cross or touch)")
    qa, qb = a - a[0], b - a[0]  # orientation in a local frame (exact enough at UTM-size coordinates)
    area2 = float(np.sum(qa[:, 0] * qb[:, 1] - qb[:, 0] * qa[:, 1]))
    if area2 < 0:
        v = np.roll(v[::-1], 1, axis=0)  # counter-clockwise, the same first vertex
    v = np.ascontiguousarray(v)
    v.setflags(write=False)
    return v


def _edges_meet(a: np.ndarray, b: np.ndarray, i: np.ndarray, j: np.ndarray, tol: float) -> np.ndarray:
    """(K,) bool: segments ``a[i] b[i]`` and ``a[j] b[j]`` meet (orientation signs, ``tol`` m slack)."""

    def side(p, q, r):
        cross = (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])
        length = np.hypot(q[:, 0] - p[:, 0], q[:, 1] - p[:, 1])
        return np.where(np.abs(cross) <= tol * np.maximum(length, tol), 0, np.sign(cross))

    d1 = side(a[i], b[i], a[j])
    d2 = side(a[i], b[i], b[j])
    d3 = side(a[j], b[j], a[i])
    d4 = side(a[j], b[j], b[i])
    meet = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    # collinear pairs meet only if their extents overlap (the sign test alone accepts any collinear pair)
    collinear = (d1 == 0) & (d2 == 0)
    if collinear.any():
        lo_i, hi_i = np.minimum(a[i], b[i]), np.maximum(a[i], b[i])
        lo_j, hi_j = np.minimum(a[j], b[j]), np.maximum(a[j], b[j])
        overlap = np.all((lo_i <= hi_j + tol) & (lo_j <= hi_i + tol), axis=1)
        meet &= ~collinear | overlap
    return meet


def hull_and_pockets(vertices, name: str = "workspace.polygon") -> tuple[np.ndarray, list[np.ndarray]]:
    """A simple polygon as its convex hull and the convex pieces of the hull outside it.

    Parameters
    ----------
    vertices : (M, 2) array_like, m
        A simple polygon (validated by :func:`as_simple_polygon`).
    name : str
        Field name for error messages.

    Returns
    -------
    hull : (H, 2) float array, m
        The convex hull, counter-clockwise.
    pockets : list of (K_j, 2) float arrays, m
        Convex pieces tiling ``hull \\ polygon`` (empty for a convex polygon).

    Examples
    --------
    >>> hull, pockets = hull_and_pockets([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    >>> hull.tolist(), [p.tolist() for p in pockets]
    ([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 2.0]], [[[1.0, 1.0], [2.0, 1.0], [1.0, 2.0]]])
    """
    poly = as_simple_polygon(vertices, name)
    hull = as_convex_polygon(poly[ConvexHull(poly).vertices], name)
    if len(hull) == len(poly):
        return hull, []
    return hull, _convex_or_nothing(convex_pieces([hull, poly]), name)


def obstacle_pieces(vertices, name: str = "obstacles[0].polygon") -> list[np.ndarray]:
    """A simple polygon as convex pieces whose union it is (one piece when convex).

    Parameters
    ----------
    vertices : (M, 2) array_like, m
    name : str
        Field name for error messages.

    Returns
    -------
    list of (K_j, 2) float arrays, m
        Counter-clockwise convex pieces with disjoint interiors.

    Examples
    --------
    >>> [len(p) for p in obstacle_pieces([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]])]
    [4, 4]
    """
    poly = as_simple_polygon(vertices, name)
    try:
        return [as_convex_polygon(poly, name)]
    except NotConvexError:
        return _convex_or_nothing(convex_pieces([poly]), name)


def _convex_or_nothing(pieces: list[np.ndarray], name: str) -> list[np.ndarray]:
    """The pieces as validated convex polygons; slivers thinner than the coordinate resolution are dropped."""
    out = []
    for p in pieces:
        try:
            out.append(as_convex_polygon(p, name))
        except ValueError as exc:  # only "fewer than 3 distinct vertices" / "zero area" slivers reach here
            if "zero area" not in str(exc) and "distinct vertices" not in str(exc):
                raise
    return out


def point_locations(points, polygon, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Where points lie relative to a simple polygon: (strictly inside, on the boundary within ``tol``).

    Parameters
    ----------
    points : (N, 2) array_like, m
    polygon : (M, 2) array_like, m
        A simple polygon (either orientation).
    tol : float, m
        Points within ``tol`` of an edge are on the boundary (and not inside).

    Returns
    -------
    inside, on_boundary : (N,) bool arrays
        Even-odd crossing test (exact for points off the boundary), and the boundary band.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a = np.asarray(polygon, dtype=float).reshape(-1, 2)
    b = np.roll(a, -1, axis=0)
    inside = np.zeros(len(p), dtype=bool)
    near = np.zeros(len(p), dtype=bool)
    block = max(1, 2_000_000 // max(len(a), 1))  # bounded (block, M) temporaries
    e = b - a
    ee = np.maximum(np.einsum("ij,ij->i", e, e), np.finfo(float).tiny)
    for lo in range(0, len(p), block):
        q = p[lo : lo + block, None, :]
        t = np.clip(np.einsum("nmj,mj->nm", q - a, e) / ee, 0.0, 1.0)
        d = np.hypot(*(q - (a + t[..., None] * e)).transpose(2, 0, 1))
        near[lo : lo + block] = (d <= tol).any(axis=1)
        y, x = q[..., 1], q[..., 0]
        straddle = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            cross_x = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside[lo : lo + block] = (np.count_nonzero(straddle & (x < cross_x), axis=1) % 2) == 1
    return inside & ~near, near
