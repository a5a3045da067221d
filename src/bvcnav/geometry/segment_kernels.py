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
    K, E = c.shape
    out = np.ones(S, dtype=np.bool_)
    for s in range(S):
        ax, ay = a[s, 0], a[s, 1]
        dx, dy = b[s, 0] - ax, b[s, 1] - ay
        length = max(np.sqrt(dx * dx + dy * dy), 1e-300)
        for k in range(K):
            lo, hi = 0.0, 1.0
            alive = True
            for e in range(E):
                nx, ny = A[k, e, 0], A[k, e, 1]
                nd = nx * dx + ny * dy
                rhs = c[k, e] - (nx * ax + ny * ay)
                if nd > 0:
                    hi = min(hi, rhs / nd)
                elif nd < 0:
                    lo = max(lo, rhs / nd)
                elif rhs < 0:  # parallel to the edge, outside it
                    alive = False
                    break
                if (hi - lo) * length <= eps:
                    alive = False
                    break
            if alive:
                out[s] = False
                break
    return out
