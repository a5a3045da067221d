"""Convex polygons: validation, half-plane form, clipping and closest points.

Notation: a convex polygon is an ``(M, 2)`` array of vertices in
counter-clockwise (CCW) order. Its half-plane form is ``A p <= b`` with one
row per edge, ``A (M, 2)`` the outward unit normals and ``b (M,)`` offsets.

The scalar kernels (``clip_buffer``, ``closest_point``) are numba-compiled and
are called from the batched kernels in :mod:`bvcnav.cells` and the
controllers; they never mutate their inputs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "NotConvexError",
    "count_outside_halfplanes",
    "as_convex_polygon",
    "vertex_tolerance",
    "polygon_halfplanes",
    "polygon_area",
    "points_in_polygon",
]


class NotConvexError(ValueError):
    """:func:`as_convex_polygon`'s error for a polygon that is simple but not convex.

    Callers that accept non-convex polygons (:mod:`bvcnav.geometry.simple_polygon`)
    catch it; every other invalid polygon raises a plain ``ValueError``.
    """


def polygon_area(vertices: np.ndarray) -> float:
    """Signed area of a polygon (positive when CCW).

    Parameters
    ----------
    vertices : (M, 2) array of float, m

    Returns
    -------
    float, m^2
    """
    v = np.asarray(vertices, dtype=float)
    if len(v) < 3:
        return 0.0
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


#: Largest coordinate magnitude :func:`as_convex_polygon` accepts (m). Exact
#: orientation (:func:`bvcnav.geometry.predicates.orient2d`) holds up to about
#: 1e150; products of coordinate differences stay finite well below that.
MAX_POLYGON_COORDINATE = 1e100

#: Vertices closer than this many ulps of the largest coordinate magnitude are
#: one vertex, and a vertex this close to the chord of its neighbours is
#: collinear with them (absolute tolerances: they do not grow with the polygon).
VERTEX_ULPS = 8


def vertex_tolerance(vertices: np.ndarray) -> float:
    """Absolute tolerance (m) for repeated and collinear vertices of a polygon.

    ``VERTEX_ULPS`` units in the last place of the largest coordinate
    magnitude: the resolution of float64 where the polygon lies, independent of
    its size (a 40 m square at UTM coordinates keeps its 4 corners).

    Parameters
    ----------
    vertices : (M, 2) array of float, m

    Returns
    -------
    float, m
    """
    v = np.asarray(vertices, dtype=float)
    big = float(np.abs(v).max()) if v.size else 0.0
    return VERTEX_ULPS * float(np.spacing(max(big, 1.0)))


def _orientations(v: np.ndarray) -> np.ndarray:
    """Exact signs of the turns ``(v[k-1], v[k], v[k+1])``: +1 left, -1 right, 0 straight.

    A floating-point filter (Shewchuk's error bound) decides almost every turn
    in numpy; only the uncertain ones go to the exact
    :func:`~bvcnav.geometry.predicates.orient2d`.
    """
    a = np.roll(v, 1, axis=0)
    c = np.roll(v, -1, axis=0)
    left = (a[:, 0] - c[:, 0]) * (v[:, 1] - c[:, 1])
    right = (a[:, 1] - c[:, 1]) * (v[:, 0] - c[:, 0])
    det = left - right
    bound = (3.0 + 16.0 * 2.0**-53) * 2.0**-53 * (np.abs(left) + np.abs(right))
    sign = np.sign(det)
    unsure = np.flatnonzero(np.abs(det) <= bound)
    if len(unsure):
        from .predicates import orient2d  # compiled on first use only

        for k in unsure:
            sign[k] = np.sign(orient2d(a[k, 0], a[k, 1], v[k, 0], v[k, 1], c[k, 0], c[k, 1]))
    return sign


def as_convex_polygon(vertices, name: str = "workspace") -> np.ndarray:
    """Validate a simple convex polygon and return it in CCW order.

    The boundary must turn the same way at every vertex (exact orientation
    signs, :func:`bvcnav.geometry.predicates.orient2d`) and turn by exactly
    ``2 pi`` in all (winding number 1): this refuses self-intersecting
    polygons such as a pentagram, whose turns all have one sign but add up to
    ``4 pi``, and a polygon listed twice round. Tolerances are absolute
    (:func:`vertex_tolerance`, a few ulps of the coordinates): consecutive
    vertices closer than it are one vertex, and a vertex within it of the
    chord of its neighbours (between them) is dropped as collinear, so every
    edge is a genuine face. Nothing else is dropped.

    Parameters
    ----------
    vertices : array_like, (M, 2), m
        Polygon vertices, CCW or CW; repeating the first vertex at the end is
        allowed.
    name : str
        Field name used in error messages.

    Returns
    -------
    (M', 2) float array, CCW, read-only (M' <= M).

    Raises
    ------
    ValueError
        If the vertices are not finite numbers of magnitude at most
        ``MAX_POLYGON_COORDINATE``, if fewer than 3 distinct non-collinear
        vertices remain, or if the polygon is not convex or not simple. The
        message starts with ``name``.

    Examples
    --------
    >>> as_convex_polygon([[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]]).tolist()
    [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    >>> as_convex_polygon([[0, 10], [6, -8], [-9.5, 3], [9.5, 3], [-6, -8]], "star")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: star: polygon is not simple (its boundary winds 2 times round: ...)
    """
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: expected a list of [x, y] pairs") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{name}: expected a list of [x, y] pairs, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: vertices must be finite numbers")
    if v.size and float(np.abs(v).max()) > MAX_POLYGON_COORDINATE:
        raise ValueError(
            f"{name}: coordinates up to {MAX_POLYGON_COORDINATE:g} m are supported, got {float(np.abs(v).max()):.3g}"
        )
    tol = vertex_tolerance(v)
    index = np.arange(len(v))  # original vertex numbers, for messages
    # Repeated consecutive vertices (cyclically: the closing vertex too) are one vertex.
    if len(v) >= 2:
        keep = np.max(np.abs(v - np.roll(v, 1, axis=0)), axis=1) > tol
        if not keep.any():
            keep[0] = True
        v, index = v[keep], index[keep]
    with np.errstate(all="ignore"):
        # Drop vertices on the chord of their neighbours (within tol, absolute), repeatedly.
        flat = np.zeros(len(v), dtype=bool)
        while len(v) >= 3:
            a = np.roll(v, 1, axis=0)
            c = np.roll(v, -1, axis=0)
            chord = c - a
            length = np.hypot(chord[:, 0], chord[:, 1])
            cross = chord[:, 0] * (v[:, 1] - a[:, 1]) - chord[:, 1] * (v[:, 0] - a[:, 0])
            flat = np.abs(cross) <= tol * length
            if not flat.any():
                break
            if flat.all():
                break
            between = np.einsum("ij,ij->i", v - a, c - v) > 0
            spike = flat & ~between
            if spike.any():
                k = int(index[np.flatnonzero(spike)[0]])
                raise ValueError(f"{name}: polygon is not simple (the boundary folds back on itself at vertex {k})")
            drop = np.flatnonzero(flat)
            drop = drop[np.r_[True, np.diff(drop) > 1]]  # never two neighbours at once
            keep = np.ones(len(v), dtype=bool)
            keep[drop] = False
            v, index = v[keep], index[keep]
        if len(v) < 3:
            raise ValueError(f"{name}: a polygon needs at least 3 distinct vertices, got {len(v)}")
        sign = _orientations(v)
        if np.all(sign == 0) or np.all(flat):
            raise ValueError(f"{name}: polygon has zero area (all vertices on one line)")
        if np.any(sign == 0):
            k = int(index[np.flatnonzero(sign == 0)[0]])
            raise ValueError(f"{name}: polygon is not simple (vertex {k} is collinear with its neighbours)")
        if np.any(sign != sign[0]):
            minority = sign != (1 if (sign > 0).sum() >= (sign < 0).sum() else -1)
            k = int(index[np.flatnonzero(minority)[0]])
            raise NotConvexError(f"{name}: polygon is not convex (it turns the other way at vertex {k})")
        e = np.roll(v, -1, axis=0) - v
        ep = np.roll(e, 1, axis=0)
        turn = np.arctan2(ep[:, 0] * e[:, 1] - ep[:, 1] * e[:, 0], np.einsum("ij,ij->i", ep, e))
        winding = round(abs(float(turn.sum())) / (2 * np.pi))
    if winding != 1:
        raise ValueError(
            f"{name}: polygon is not simple (its boundary winds {winding} times round: "
            "self-intersecting, or listed more than once)"
        )
    if sign[0] < 0:
        v = v[::-1]
    v = np.ascontiguousarray(v)
    v.setflags(write=False)
    return v


def polygon_halfplanes(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-plane form ``A p <= b`` of a CCW convex polygon.

    Parameters
    ----------
    vertices : (M, 2) array, CCW, m

    Returns
    -------
    A : (M, 2) outward unit normals
    b : (M,) offsets, m
    """
    v = np.asarray(vertices, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return n, np.einsum("ij,ij->i", n, v)


def points_in_polygon(points: np.ndarray, vertices: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Whether each point lies in a convex polygon (within ``tol``).

    Parameters
    ----------
    points : (N, 2) array, m
    vertices : (M, 2) CCW convex polygon, m
    tol : float, m
        Points up to ``tol`` outside an edge count as inside.

    Returns
    -------
    (N,) bool array
    """
    A, b = polygon_halfplanes(vertices)
    return np.all(np.asarray(points, float) @ A.T <= b + tol, axis=-1)


@njit(cache=True)
def _count_outside(points, A, b):
    count = 0
    for i in range(points.shape[0]):
        for k in range(A.shape[0]):
            if points[i, 0] * A[k, 0] + points[i, 1] * A[k, 1] > b[k]:
                count += 1
                break
    return count


def count_outside_halfplanes(points: np.ndarray, A: np.ndarray, b: np.ndarray, tol: float = 0.0) -> int:
    """Number of points outside ``{p : A p <= b + tol}`` (one pass, no (N, M) temporaries).

    Equals ``(~points_in_polygon(points, vertices, tol)).sum()`` for ``A, b =
    polygon_halfplanes(vertices)``, except for a point within rounding (1e-15
    relative) of ``tol`` outside an edge, where the matrix product may round
    the other way.

    Parameters
    ----------
    points : (N, 2) array, m
    A : (M, 2) array, outward unit normals
    b : (M,) array, m
    tol : float, m

    Returns
    -------
    int
    """
    p = np.ascontiguousarray(points, dtype=float)
    return int(_count_outside(p, np.ascontiguousarray(A, dtype=float), np.asarray(b, dtype=float) + tol))
