"""Numba kernel of :func:`bvcnav.geometry.convex.segments_clear` for large problems.

Cyrus-Beck clipping of segments ``a + t (b - a)``, ``t in [0, 1]``, against
convex polygons ``A x <= c``: the clipped interval ``[lo, hi]`` only shrinks
edge by edge, so a polygon is abandoned at the first edge that empties it
(most polygons of a large scene are far from a given segment and leave at
their first or second edge), and a segment at the first polygon it crosses.
Kept apart from :mod:`bvcnav.geometry.convex` so that validating a small
scenario does not load numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _alive(ax: float, ay: float, dx: float, dy: float, length: float, A, c, k: int, eps: float) -> bool:
    """Whether segment ``a + t d`` overlaps polygon ``k`` over a length ``> eps`` (Cyrus-Beck, early exits).

    The clipped interval ``[lo, hi]`` only shrinks edge by edge: the polygon is abandoned at the
    first edge that empties it; a segment parallel to an edge and outside it misses the polygon.
    """
    lo, hi = 0.0, 1.0
    for e in range(c.shape[1]):
        nx, ny = A[k, e, 0], A[k, e, 1]
        nd = nx * dx + ny * dy
        rhs = c[k, e] - (nx * ax + ny * ay)
        if nd > 0:
            hi = min(hi, rhs / nd)
        elif nd < 0:
            lo = max(lo, rhs / nd)
        elif rhs < 0:
            return False
        if (hi - lo) * length <= eps:
            return False
    return True


@njit(cache=True)
def segments_clear_kernel(a: np.ndarray, b: np.ndarray, A: np.ndarray, c: np.ndarray, eps: float) -> np.ndarray:
    """Same result as the array form in :func:`~bvcnav.geometry.convex.segments_clear`.

    Parameters
    ----------
    a, b : (S, 2) float64 arrays, m
    A : (K, E, 2) outward normals; c : (K, E) offsets, m (padding rows ``0 . x <= 1``)
    eps : float, m; an overlap of length ``<= eps`` is a touch, not a hit

    Returns
    -------
    (S,) bool
    """
    S = a.shape[0]
    K = c.shape[0]
    out = np.ones(S, dtype=np.bool_)
    for s in range(S):
        ax, ay = a[s, 0], a[s, 1]
        dx, dy = b[s, 0] - ax, b[s, 1] - ay
        length = max(np.sqrt(dx * dx + dy * dy), 1e-300)
        for k in range(K):
            if _alive(ax, ay, dx, dy, length, A, c, k, eps):
                out[s] = False
                break
    return out


@njit(cache=True)
def polygon_boxes(A: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Bounding boxes ``(K, 4)`` ``[x0, y0, x1, y1]`` of convex polygons ``A x <= c``, padded outwards.

    The vertices are the pairwise intersections of the edge lines that satisfy
    every constraint (to a relative ``1e-9``); padding rows ``0 . x <= 1`` are
    skipped. A polygon with no vertex found gets an infinite box (always tested).
    """
    K, E = c.shape
    out = np.empty((K, 4))
    for k in range(K):
        x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
        found = 0
        for e in range(E):
            ax, ay = A[k, e, 0], A[k, e, 1]
            if ax == 0.0 and ay == 0.0:
                continue
            for f in range(e + 1, E):
                bx, by = A[k, f, 0], A[k, f, 1]
                det = ax * by - ay * bx
                if (bx == 0.0 and by == 0.0) or abs(det) <= 1e-12 * np.hypot(ax, ay) * np.hypot(bx, by):
                    continue
                x = (c[k, e] * by - ay * c[k, f]) / det
                y = (ax * c[k, f] - c[k, e] * bx) / det
                ok = True
                for g in range(E):
                    gx, gy = A[k, g, 0], A[k, g, 1]
                    tol = 1e-9 * (np.hypot(gx, gy) * (1.0 + abs(x) + abs(y)) + abs(c[k, g]))
                    if gx * x + gy * y - c[k, g] > tol:
                        ok = False
                        break
                if ok:
                    x0, y0, x1, y1 = min(x0, x), min(y0, y), max(x1, x), max(y1, y)
                    found += 1
        if found < 3 or x0 > x1:  # unbounded or degenerate: test it against every segment
            out[k, 0], out[k, 1], out[k, 2], out[k, 3] = -np.inf, -np.inf, np.inf, np.inf
        else:
            pad = 1e-7 * (1.0 + max(abs(x0), abs(y0), abs(x1), abs(y1)))
            out[k, 0], out[k, 1], out[k, 2], out[k, 3] = x0 - pad, y0 - pad, x1 + pad, y1 + pad
    return out


@njit(cache=True)
def segments_clear_grid_kernel(
    a: np.ndarray, b: np.ndarray, A: np.ndarray, c: np.ndarray, boxes: np.ndarray, eps: float
) -> np.ndarray:
    """:func:`segments_clear_kernel` with the polygons binned in a uniform grid: the same result.

    Each segment tests only the polygons binned in the 3 x 3 blocks of cells around
    points sampled along it at most half a cell apart, nearest ``a`` first (a blocked
    segment usually stops at its first obstacle). Every point of the segment lies within
    a quarter cell of a sample, so every polygon it overlaps (and whose padded box holds
    that point) is tested; polygons with an infinite box are tested for every segment.

    Parameters
    ----------
    a, b : (S, 2) float64 arrays, m
    A, c : (K, E, 2), (K, E) half-planes (padding rows ``0 . x <= 1``)
    boxes : (K, 4) float64, :func:`polygon_boxes`
    eps : float, m

    Returns
    -------
    (S,) bool
    """
    S = a.shape[0]
    K = c.shape[0]
    out = np.ones(S, dtype=np.bool_)
    # grid over the finite boxes: about one polygon per cell, at most 2048 cells a side
    gx0, gy0, gx1, gy1 = np.inf, np.inf, -np.inf, -np.inf
    n_fin = 0
    for k in range(K):
        if np.isfinite(boxes[k, 0]) and np.isfinite(boxes[k, 2]):
            gx0, gy0 = min(gx0, boxes[k, 0]), min(gy0, boxes[k, 1])
            gx1, gy1 = max(gx1, boxes[k, 2]), max(gy1, boxes[k, 3])
            n_fin += 1
    always = np.empty(K - n_fin, dtype=np.int64)
    m = 0
    for k in range(K):
        if not (np.isfinite(boxes[k, 0]) and np.isfinite(boxes[k, 2])):
            always[m] = k
            m += 1
    if n_fin:
        span = max(gx1 - gx0, gy1 - gy0, 1e-9)
        h = max(np.sqrt((gx1 - gx0) * (gy1 - gy0) / n_fin), span / 2048.0, 1e-12)
    else:
        gx0, gy0, h, span = 0.0, 0.0, 1.0, 1.0
    nx = max(1, min(2048, int((gx1 - gx0) / h) + 1)) if n_fin else 1
    ny = max(1, min(2048, int((gy1 - gy0) / h) + 1)) if n_fin else 1
    # CSR cell -> polygons: count (phase 0), then fill (phase 1)
    counts = np.zeros(nx * ny + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int64)
    fill = np.empty(0, dtype=np.int64)
    for phase in range(2):
        for k in range(K):
            if not (np.isfinite(boxes[k, 0]) and np.isfinite(boxes[k, 2])):
                continue
            i0 = min(max(int(np.floor((boxes[k, 0] - gx0) / h)), 0), nx - 1)
            i1 = min(max(int(np.floor((boxes[k, 2] - gx0) / h)), 0), nx - 1)
            j0 = min(max(int(np.floor((boxes[k, 1] - gy0) / h)), 0), ny - 1)
            j1 = min(max(int(np.floor((boxes[k, 3] - gy0) / h)), 0), ny - 1)
            for j in range(j0, j1 + 1):
                for i in range(i0, i1 + 1):
                    q = j * nx + i
                    if phase == 0:
                        counts[q + 1] += 1
                    else:
                        items[fill[q]] = k
                        fill[q] += 1
        if phase == 0:
            for q in range(nx * ny):
                counts[q + 1] += counts[q]
            items = np.empty(counts[nx * ny], dtype=np.int64)
            fill = counts[:-1].copy()
    cell_seen = np.full(nx * ny, -1, dtype=np.int64)
    poly_seen = np.full(K, -1, dtype=np.int64)
    for s in range(S):
        ax, ay = a[s, 0], a[s, 1]
        dx, dy = b[s, 0] - ax, b[s, 1] - ay
        length = max(np.sqrt(dx * dx + dy * dy), 1e-300)
        hit = False
        for t in range(m):
            if _alive(ax, ay, dx, dy, length, A, c, always[t], eps):
                hit = True
                break
        if hit:
            out[s] = False
            continue
        if n_fin == 0:
            continue
        # segment's box against the grid's: no overlap, nothing to test
        if min(ax, ax + dx) > gx1 or max(ax, ax + dx) < gx0 or min(ay, ay + dy) > gy1 or max(ay, ay + dy) < gy0:
            continue
        n_samples = int(np.ceil(2.0 * np.sqrt(dx * dx + dy * dy) / h)) + 1
        for r in range(n_samples + 1):
            f = min(r / n_samples, 1.0) if n_samples > 0 else 0.0
            px, py = ax + f * dx, ay + f * dy
            ci = min(max(int(np.floor((px - gx0) / h)), 0), nx - 1)
            cj = min(max(int(np.floor((py - gy0) / h)), 0), ny - 1)
            for jj in range(max(cj - 1, 0), min(cj + 2, ny)):
                for ii in range(max(ci - 1, 0), min(ci + 2, nx)):
                    q = jj * nx + ii
                    if cell_seen[q] == s:
                        continue
                    cell_seen[q] = s
                    for z in range(counts[q], counts[q + 1]):
                        k = items[z]
                        if poly_seen[k] == s:
                            continue
                        poly_seen[k] = s
                        if _alive(ax, ay, dx, dy, length, A, c, k, eps):
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    break
            if hit:
                break
        if hit:
            out[s] = False
    return out
