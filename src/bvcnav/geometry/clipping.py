"""Numba scalar kernels on convex polygons: one half-plane clip, one closest point.

Inlined into the batched cell and workspace kernels (:mod:`bvcnav.cells`,
:mod:`bvcnav.workspace`) and the geometric controller; kept apart from
:mod:`bvcnav.geometry.polygon` so that validating a scenario does not load numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["clip_buffer", "closest_point"]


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
        outside |= s > 0.0
    if not outside:
        return -1
    # Branch-free: every edge writes its start vertex and its crossing point at the
    # write position and advances it only by what is kept (vertex inside, edge
    # crossing the line). Clipping branches on data-dependent signs, so this saves
    # the mispredictions; the kept values are computed exactly as with branches.
    # A write lands at most one slot past the kept vertices, so it needs no more
    # room than a polygon that kept every vertex and crossing (2 m slots).
    dst = 1 - src
    q = 0
    s1 = buf[src, 2, 0]
    x1 = buf[src, 0, 0]
    y1 = buf[src, 1, 0]
    for k in range(m):
        k2 = k + 1 if k + 1 < m else 0
        s2 = buf[src, 2, k2]
        x2 = buf[src, 0, k2]
        y2 = buf[src, 1, k2]
        in1 = s1 <= 0.0
        buf[dst, 0, q] = x1
        buf[dst, 1, q] = y1
        q += in1
        den = s1 - s2  # nonzero where the edge crosses (the signs differ)
        t = s1 / (den if den != 0.0 else 1.0)
        buf[dst, 0, q] = x1 + t * (x2 - x1)
        buf[dst, 1, q] = y1 + t * (y2 - y1)
        q += in1 != (s2 <= 0.0)  # the edge crosses the line
        s1 = s2
        x1 = x2
        y1 = y2
    return q


@njit(cache=True)
def closest_point(vertices, start, n, tx, ty):
    """Point of the CCW convex polygon ``vertices[start:start + n]`` closest to ``(tx, ty)``.

    A half-plane inside test, then the standard clamped segment projection
    ``lambda = (g - g1).(g2 - g1) / |g2 - g1|^2`` onto every edge (not Guo & Zuo's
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
