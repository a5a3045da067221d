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
    "as_convex_polygon",
    "polygon_halfplanes",
    "polygon_area",
    "points_in_polygon",
]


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


def as_convex_polygon(vertices, name: str = "workspace") -> np.ndarray:
    """Validate a convex polygon and return it in CCW order.

    Parameters
    ----------
    vertices : array_like, (M, 2), m
        Polygon vertices, CCW or CW, without repeating the first vertex.
    name : str
        Field name used in error messages.

    Returns
    -------
    (M, 2) float array, CCW, read-only.

    Raises
    ------
    ValueError
        If the polygon has fewer than 3 vertices, non-finite values, zero area,
        or is not convex. The message starts with ``name``.
    """
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a list of [x, y] pairs") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise ValueError(f"{name}: expected a list of [x, y] pairs, got shape {v.shape}")
    if len(v) >= 2 and np.allclose(v[0], v[-1]):
        v = v[:-1]
    if len(v) < 3:
        raise ValueError(f"{name}: a polygon needs at least 3 vertices, got {len(v)}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: vertices must be finite numbers")
    area = polygon_area(v)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-300)
    if abs(area) <= 1e-12 * scale * scale:
        raise ValueError(f"{name}: polygon has zero area")
    if area < 0:
        v = v[::-1].copy()
    e = np.roll(v, -1, axis=0) - v
    cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    if np.any(cross < -1e-12 * scale * scale):
        raise ValueError(f"{name}: polygon is not convex")
    # Drop collinear vertices so every edge is a genuine face.
    keep = cross > 1e-12 * scale * scale
    keep = np.roll(keep, 1)
    v = v[keep]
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


# --------------------------------------------------------------------------
# numba scalar kernels
# --------------------------------------------------------------------------


@njit(cache=True, inline="always")
def clip_buffer(buf, src, m, nx, ny, c):
    """Clip polygon ``buf[src, :2, :m]`` by ``nx*x + ny*y <= c`` into ``buf[1 - src]``.

    Sutherland-Hodgman on a convex polygon (the output is convex and keeps the
    orientation). ``buf`` is a ``(2, 3, size)`` parity buffer (polygon; x, y and
    the signed distance scratch row; vertex): alternating halves instead of
    swapping arrays keeps the hot loops free of reference counting.

    Returns
    -------
    int
        The new vertex count, or -1 when no vertex is outside: the half-plane
        does not cut the polygon and nothing was written (keep ``src``).
    """
    outside = False
    for k in range(m):  # signed distances once; most neighbours decide here
        s = nx * buf[src, 0, k] + ny * buf[src, 1, k] - c
        buf[src, 2, k] = s
        if s > 0.0:
            outside = True
    if not outside:
        return -1
    dst = 1 - src
    q = 0
    s1 = buf[src, 2, 0]
    for k in range(m):
        k2 = k + 1 if k + 1 < m else 0
        s2 = buf[src, 2, k2]
        x1 = buf[src, 0, k]
        y1 = buf[src, 1, k]
        if s1 <= 0.0:
            buf[dst, 0, q] = x1
            buf[dst, 1, q] = y1
            q += 1
        if (s1 <= 0.0) != (s2 <= 0.0):  # the edge crosses the line
            t = s1 / (s1 - s2)
            buf[dst, 0, q] = x1 + t * (buf[src, 0, k2] - x1)
            buf[dst, 1, q] = y1 + t * (buf[src, 1, k2] - y1)
            q += 1
        s1 = s2
    return q


@njit(cache=True)
def closest_point(vertices, start, n, tx, ty):
    """Point of the CCW convex polygon ``vertices[start:start + n]`` closest to ``(tx, ty)``.

    A half-plane inside test, then the standard clamped segment projection
    ``lambda = (g - g1).(g2 - g1) / |g2 - g1|^2`` onto every edge (not the spec's
    eq. 7; every edge, so a vertex that rounding left a hair reflex cannot hide
    the closest point). Returns ``(x, y, inside)``; ``n`` must be >= 1. Takes the
    packed array and a start index rather than slices: slicing in the per-robot
    loops would pay reference counting on every call.
    """
    for k in range(n):
        k2 = start + (k + 1 if k + 1 < n else 0)
        x1 = vertices[start + k, 0]
        y1 = vertices[start + k, 1]
        if (vertices[k2, 0] - x1) * (ty - y1) - (vertices[k2, 1] - y1) * (tx - x1) < 0.0:
            break  # outside this edge
    else:
        return tx, ty, True
    best = np.inf
    bx = vertices[start, 0]
    by = vertices[start, 1]
    for k in range(n):
        k2 = start + (k + 1 if k + 1 < n else 0)
        x1 = vertices[start + k, 0]
        y1 = vertices[start + k, 1]
        ex = vertices[k2, 0] - x1
        ey = vertices[k2, 1] - y1
        ll = ex * ex + ey * ey
        num = (tx - x1) * ex + (ty - y1) * ey  # lambda * ll; divide only inside the edge
        if num <= 0.0:
            px = x1
            py = y1
        elif num >= ll:
            px = vertices[k2, 0]
            py = vertices[k2, 1]
        else:
            lam = num / ll
            px = x1 + lam * ex
            py = y1 + lam * ey
        d = (px - tx) * (px - tx) + (py - ty) * (py - ty)
        if d < best:
            best = d
            bx = px
            by = py
    return bx, by, False
