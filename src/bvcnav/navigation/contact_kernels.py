"""Compiled pair passes of the open carrot and the head-on rules: robots within a fixed radius.

Both rules look at every pair of robots closer than a radius ``R`` (the
open carrot: ``c + H (max |s_i| + max |w_j|)``, :mod:`.open_carrot`; the
head-on rules: the contact distance, :mod:`.head_on`) and reduce each robot's
pairs to a flag. Here each robot scans the 3 x 3 block of grid cells of side
``R (1 + 1e-9)`` around it in a hashed uniform grid
(:func:`bvcnav.geometry.hashgrid.hash_grid`), so no k-d tree is built and no
pair array is made: O(N) work and memory a call.

A pair is taken when ``|p_j - p_i|^2 <= R^2`` (``dx^2 + dy^2`` against
``R * R``: the comparison of SciPy's ``cKDTree.query_pairs`` and
``sparse_distance_matrix``, which these passes replace), and every flag is
computed with the arithmetic of the array code it replaces
(:func:`bvcnav.navigation.flow.first_conflict_times`; the unit vectors and
dot products of :func:`bvcnav.navigation.head_on.head_on_state`), so the
flags are the same bit for bit. The cell side's margin ``1e-9`` keeps every
pair within ``R`` in adjacent cells whatever the rounding of the cell index.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..geometry.hashgrid import bucket, hash_grid

__all__ = ["head_on_flags", "straight_conflicts", "parked_conflicts"]

#: Relative margin of the grid cell side over the pair radius (rounding of the floor of the cell index).
_CELL_MARGIN = 1e-9


@njit(cache=True)
def _grid(q, radius):
    """Hashed grid of the points ``q`` (M, 2), cells of side ``radius (1 + margin)``: ``(x0, y0, h, mask, grid)``."""
    m = q.shape[0]
    x0, y0 = np.inf, np.inf
    for i in range(m):
        x0, y0 = min(x0, q[i, 0]), min(y0, q[i, 1])
    h = radius * (1.0 + _CELL_MARGIN)
    if not h > 0:
        h = 1.0  # radius 0: only coincident points pair, and they share a cell
    n_buckets = 16
    while n_buckets < 2 * m:
        n_buckets *= 2
    mask = n_buckets - 1
    return x0, y0, h, mask, hash_grid(q, x0, y0, h, mask)


@njit(cache=True, inline="always")
def _conflicts(dx, dy, rx, ry, c2, horizon):
    """Whether :func:`bvcnav.navigation.flow.first_conflict_times` of ``d = (dx, dy)``, ``r = (rx, ry)`` is finite."""
    dd, dr, rr = dx * dx + dy * dy, dx * rx + dy * ry, rx * rx + ry * ry
    if dd < c2:
        return dr < 0  # already closer than the clearance: a conflict now if still closing
    disc = dr * dr - rr * (dd - c2)
    if disc > 0 and rr > 0:
        t1 = (-dr - np.sqrt(disc)) / rr
        return t1 >= 0 and t1 <= horizon
    return False


@njit(cache=True)
def _conflict_pass(q, rows, p, s, w, targets, radius, c2, horizon, out):
    """``out[i] = True`` for rows ``i`` with a target ``j != i``, ``|p_j - q_i| <= radius``, in conflict with ``i``.

    ``targets`` (K,) the indices of the robots looked for; the conflict is that of
    ``d = p_j - p_i``, ``r = w_j - s_i`` over ``horizon`` steps.
    """
    pts = np.empty((len(targets), 2))
    for t in range(len(targets)):
        pts[t, 0], pts[t, 1] = p[targets[t], 0], p[targets[t], 1]
    x0, y0, h, mask, grid = _grid(pts, radius)
    _, _, start, sid, sx, sy, scx, scy = grid
    r2 = radius * radius
    for m in range(len(rows)):
        i = rows[m]
        xi, yi = q[m, 0], q[m, 1]
        hx = np.int64(np.floor((xi - x0) / h))
        hy = np.int64(np.floor((yi - y0) / h))
        hit = False
        for gx in range(hx - 1, hx + 2):
            for gy in range(hy - 1, hy + 2):
                b = bucket(gx, gy, mask)
                for e in range(start[b], start[b + 1]):
                    if scx[e] != gx or scy[e] != gy:
                        continue
                    dx, dy = sx[e] - xi, sy[e] - yi
                    if not dx * dx + dy * dy <= r2:
                        continue
                    j = targets[sid[e]]
                    if j == i:
                        continue
                    ddx, ddy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
                    if _conflicts(ddx, ddy, w[j, 0] - s[i, 0], w[j, 1] - s[i, 1], c2, horizon):
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[i] = hit


def straight_conflicts(p, s, w, rows, radius: float, clearance: float, horizon: float) -> np.ndarray:
    """Robots ``rows`` whose straight motion conflicts with a robot closer than ``radius``.

    Parameters
    ----------
    p, s, w : (N, 2) C-contiguous float64 arrays
        Positions (m), own steps ``s_i`` and last steps ``w_j`` (m per step).
    rows : (M,) int64 array
        Robots tested.
    radius : float, m
        Pair radius (``clearance + horizon (max |s_i| + max |w_j|)``: no farther pair can conflict).
    clearance : float, m
    horizon : float, steps

    Returns
    -------
    (N,) bool array: True for the tested robots with a conflict within the horizon.
    """
    out = np.zeros(len(p), dtype=bool)
    _conflict_pass(p[rows], rows, p, s, w, np.arange(len(p)), float(radius), clearance * clearance, float(horizon), out)
    return out


def parked_conflicts(mid, rows, p, s, w, parked, radius: float, clearance: float, horizon: float) -> np.ndarray:
    """Robots ``rows`` in conflict with a parked robot ``parked`` within ``radius`` of their midpoint ``mid``.

    Parameters
    ----------
    mid : (M, 2) float64 array, m
        Midpoint of each tested robot's straight path over the horizon.
    rows, parked : (M,), (K,) int64 arrays
        Tested robots and parked robots.
    p, s, w, clearance, horizon
        As for :func:`straight_conflicts`.
    radius : float, m

    Returns
    -------
    (N,) bool array.
    """
    out = np.zeros(len(p), dtype=bool)
    _conflict_pass(
        np.ascontiguousarray(mid), rows, p, s, w, parked, float(radius), clearance * clearance, float(horizon), out
    )
    return out


@njit(cache=True, inline="always")
def _maximum(a, b):
    """``np.maximum`` of two floats (NaN propagates)."""
    if a != a:
        return a
    return a if a >= b else b


@njit(cache=True)
def _head_on_pass(p, nominal, stalled, radius, contact, radii, r_min, toward, early, free):
    """Pairs closer than ``radius`` (mixed fleets: then closer than their contact distance): flags of head_on_state."""
    n = p.shape[0]
    _, _, _, mask, grid = _grid(p, radius)
    cx, cy, start, sid, sx, sy, scx, scy = grid
    r2 = radius * radius
    mixed = radii.shape[0] == n
    for i in range(n):
        xi, yi = p[i, 0], p[i, 1]
        ux, uy = nominal[i, 0] - xi, nominal[i, 1] - yi
        len_i = np.hypot(ux, uy)
        li = _maximum(len_i, 1e-300)
        ux, uy = ux / li, uy / li
        for gx in range(cx[i] - 1, cx[i] + 2):
            for gy in range(cy[i] - 1, cy[i] + 2):
                b = bucket(gx, gy, mask)
                for e in range(start[b], start[b + 1]):
                    j = sid[e]
                    if j <= i or scx[e] != gx or scy[e] != gy:
                        continue  # each pair once, as i < j
                    dx, dy = sx[e] - xi, sy[e] - yi
                    if not dx * dx + dy * dy <= r2:
                        continue
                    dist = np.hypot(dx, dy)
                    if mixed and not dist < contact + radii[i] + radii[j] - 2 * r_min:
                        continue
                    vx, vy = nominal[j, 0] - p[j, 0], nominal[j, 1] - p[j, 1]
                    len_j = np.hypot(vx, vy)
                    lj = _maximum(len_j, 1e-300)
                    vx, vy = vx / lj, vy / lj
                    dm = _maximum(dist, 1e-300)
                    nx, ny = dx / dm, dy / dm
                    press_i = ux * nx + uy * ny > toward and len_i > 0 and dist > 0
                    press_j = vx * -nx + vy * -ny > toward and len_j > 0 and dist > 0
                    if press_i:
                        free[i] = False
                    if press_j:
                        free[j] = False
                    if press_i and press_j and ux * vx + uy * vy < 0 and stalled[i] and stalled[j]:
                        early[i] = True
                        early[j] = True


def head_on_flags(p, nominal, stalled, radius: float, contact: float, radii, toward: float):
    """``(early, free)`` of :func:`bvcnav.navigation.head_on.head_on_state` from one pass over the close pairs.

    Parameters
    ----------
    p, nominal : (N, 2) C-contiguous float64 arrays, m
    stalled : (N,) bool array
        Robots stalled long enough, not idle and not detouring.
    radius : float, m
        Pair radius (``contact``, plus ``2 (max r - min r)`` in a mixed fleet).
    contact : float, m
    radii : (N,) float64 array or None
    toward : float

    Returns
    -------
    early, free : (N,) bool arrays
    """
    n = len(p)
    early = np.zeros(n, dtype=bool)
    free = np.ones(n, dtype=bool)
    r = np.zeros(0) if radii is None else np.ascontiguousarray(radii, dtype=float)
    r_min = float(r.min()) if len(r) else 0.0
    _head_on_pass(p, nominal, stalled, float(radius), float(contact), r, r_min, float(toward), early, free)
    return early, free
