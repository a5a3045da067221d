"""Compiled pair passes of the open carrot and the head-on rules: robots within a fixed radius.

Both rules look at every pair of robots closer than a radius ``R`` (the
open carrot: ``c + H (max |s_i| + max |w_j|)``, :mod:`.open_carrot`; the
head-on rules: the contact distance, :mod:`.head_on`) and reduce each robot's
pairs to a flag. Here the robots are counting-sorted into a dense uniform grid
of cells of side at least ``R (1 + 1e-9)`` and each scans the 3 x 3 block of
cells around it (three contiguous ranges of the sorted arrays), the robots
visited in grid order so that consecutive blocks share the cache: no k-d tree
is built and no pair array is made, O(N) work and memory a call.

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

__all__ = ["carrot_steps", "head_on_flags", "max_norm", "parked_conflicts", "pull_carrots", "straight_conflicts"]

#: Relative margin of the grid cell side over the pair radius (rounding of the floor of the cell index).
_CELL_MARGIN = 1e-9
#: Most grid cells per point (the cells grow past the radius where the points are sparse).
_CELLS_PER_POINT = 4.0


@njit(cache=True)
def _grid(q, radius):
    """Dense uniform grid of the points ``q`` (M, 2), cells of side ``h >= radius (1 + margin)``.

    Returns ``(x0, y0, h, nx, ny, start, sid, sx, sy)``: cell ``(cx, cy)`` is
    ``cx + nx cy``, its points at ``start[c]:start[c + 1]`` of the sorted arrays
    (index ``sid``, position ``sx, sy``). The side grows to keep at most
    ``_CELLS_PER_POINT M`` cells in the bounding box plus two rows, so sparse or
    far-spread points cost no more memory than dense ones (a larger cell only
    adds candidates; the pair test is the same).
    """
    m = q.shape[0]
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(m):
        x0, x1 = min(x0, q[i, 0]), max(x1, q[i, 0])
        y0, y1 = min(y0, q[i, 1]), max(y1, q[i, 1])
    h = radius * (1.0 + _CELL_MARGIN)
    width, height = max(x1 - x0, 0.0), max(y1 - y0, 0.0)
    cells = _CELLS_PER_POINT * max(m, 1)
    h = max(h, np.sqrt(width * height / cells), max(width, height) / cells)
    if not h > 0:
        h = 1.0  # every point at one place (or radius 0): one cell
    nx = np.int64(width / h) + 1
    ny = np.int64(height / h) + 1
    cell = np.empty(m, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(m):
        cx = min(np.int64(np.floor((q[i, 0] - x0) / h)), nx - 1)
        cy = min(np.int64(np.floor((q[i, 1] - y0) / h)), ny - 1)
        cell[i] = cx + nx * cy
        start[cell[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    sid = np.empty(m, dtype=np.int64)
    sx = np.empty(m)
    sy = np.empty(m)
    for i in range(m):
        e = fill[cell[i]]
        fill[cell[i]] += 1
        sid[e], sx[e], sy[e] = i, q[i, 0], q[i, 1]
    return x0, y0, h, nx, ny, start, sid, sx, sy


@njit(cache=True, inline="always")
def _block(x, y, x0, y0, h, nx, ny):
    """Cell columns ``gx_lo..gx_hi`` and rows ``gy_lo..gy_hi`` of the 3 x 3 block around point ``(x, y)``.

    Clipped to the grid (empty when the point is more than a cell outside it). The
    top cells also hold the points the floor put one past them (the bounding box's
    far side), so a point's block covers every point within one cell side.
    """
    fx, fy = np.floor((x - x0) / h), np.floor((y - y0) / h)
    if not (fx >= -2.0 and fx <= nx + 1.0 and fy >= -2.0 and fy <= ny + 1.0):
        return 0, -1, 0, -1  # also NaN
    cx, cy = np.int64(fx), np.int64(fy)
    return max(cx - 1, 0), min(cx + 1, nx - 1), max(cy - 1, 0), min(cy + 1, ny - 1)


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


@njit(cache=True, inline="always")
def _one_conflicts(i, xi, yi, grid, targets, r2, p, s, w, c2, horizon):
    """Whether a target robot ``j != i`` within ``sqrt(r2)`` of ``(xi, yi)`` conflicts with robot ``i``."""
    x0, y0, h, nx, ny, start, sid, sx, sy = grid
    gx_lo, gx_hi, gy_lo, gy_hi = _block(xi, yi, x0, y0, h, nx, ny)
    for gy in range(gy_lo, gy_hi + 1):
        for e in range(start[gx_lo + nx * gy], start[gx_hi + 1 + nx * gy]):  # a row of the block: one range
            dx, dy = sx[e] - xi, sy[e] - yi
            if not dx * dx + dy * dy <= r2:
                continue
            j = targets[sid[e]]
            if j == i:
                continue
            if _conflicts(p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], w[j, 0] - s[i, 0], w[j, 1] - s[i, 1], c2, horizon):
                return True
    return False


@njit(cache=True)
def _self_conflict_pass(p, s, w, test, radius, c2, horizon, out):
    """``out[i] = True`` for robots ``test[i]`` with another robot within ``radius`` in conflict with ``i``.

    Visited in grid order (consecutive robots' blocks share the cache); the conflict is that of
    ``d = p_j - p_i``, ``r = w_j - s_i`` over ``horizon`` steps.
    """
    grid = _grid(p, radius)
    sid, sx, sy = grid[6], grid[7], grid[8]
    targets = np.arange(p.shape[0])
    r2 = radius * radius
    for e0 in range(len(sid)):
        i = sid[e0]
        if test[i]:
            out[i] = _one_conflicts(i, sx[e0], sy[e0], grid, targets, r2, p, s, w, c2, horizon)


@njit(cache=True)
def _parked_pass(p, s, w, free, parked, half, radius, c2, horizon, out):
    """``out[i]``: robot ``free[i]`` conflicts with a parked robot within ``radius`` of ``p_i + half s_i``."""
    grid = _grid(_rows_of(p, parked), radius)
    r2 = radius * radius
    for i in range(p.shape[0]):
        if free[i]:
            xi, yi = p[i, 0] + half * s[i, 0], p[i, 1] + half * s[i, 1]  # the path's midpoint
            out[i] = _one_conflicts(i, xi, yi, grid, parked, r2, p, s, w, c2, horizon)


@njit(cache=True)
def _rows_of(p, rows):
    """``p[rows]`` (K, 2)."""
    q = np.empty((len(rows), 2))
    for t in range(len(rows)):
        q[t, 0], q[t, 1] = p[rows[t], 0], p[rows[t], 1]
    return q


@njit(cache=True)
def max_norm(v, rows):
    """``max |v_i|`` over ``rows`` (``np.hypot`` of the rows, as ``np.hypot(v[rows, 0], v[rows, 1]).max()``)."""
    m = -np.inf
    for t in range(len(rows)):
        m = max(m, np.hypot(v[rows[t], 0], v[rows[t], 1]))
    return m


def straight_conflicts(p, s, w, test, radius: float, clearance: float, horizon: float) -> np.ndarray:
    """Robots ``test`` whose straight motion conflicts with a robot closer than ``radius``.

    Parameters
    ----------
    p, s, w : (N, 2) C-contiguous float64 arrays
        Positions (m), own steps ``s_i`` and last steps ``w_j`` (m per step).
    test : (N,) bool array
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
    _self_conflict_pass(p, s, w, test, float(radius), clearance * clearance, float(horizon), out)
    return out


def parked_conflicts(p, s, w, free, parked, half: float, radius: float, clearance: float, horizon: float):
    """Robots ``free`` in conflict with a parked robot within ``radius`` of their path's midpoint ``p_i + half s_i``.

    Parameters
    ----------
    p, s, w, clearance, horizon
        As for :func:`straight_conflicts`.
    free : (N,) bool array
        Robots tested.
    parked : (K,) int64 array
        Parked robots.
    half : float, steps
        Half the horizon.
    radius : float, m

    Returns
    -------
    (N,) bool array.
    """
    out = np.zeros(len(p), dtype=bool)
    _parked_pass(p, s, w, free, parked, float(half), float(radius), clearance * clearance, float(horizon), out)
    return out


@njit(cache=True)
def carrot_steps(p, t, sel, reach, step, s, cand):
    """The open carrot's straight steps ``s_i`` (into ``s``) and candidates (into ``cand``).

    ``rel = t_i - p_i``, ``L_i = |rel|``, ``s_i = rel min(L_i, step) / L_i`` (``rel``
    itself where ``L_i = 0``), candidates: ``sel[i]`` and ``L_i > reach``; the
    arithmetic of :func:`bvcnav.navigation.open_carrot.open_carrot_targets`' arrays.
    Returns the number of candidates and the largest ``|s_i|`` among them.
    """
    count = 0
    step_max = -np.inf
    for i in range(p.shape[0]):
        rx, ry = t[i, 0] - p[i, 0], t[i, 1] - p[i, 1]
        dist = np.hypot(rx, ry)
        f = min(dist, step) / (dist if dist > 0 else 1.0)
        s[i, 0], s[i, 1] = rx * f, ry * f
        c = sel[i] and dist > reach
        cand[i] = c
        if c:
            count += 1
            step_max = max(step_max, np.hypot(s[i, 0], s[i, 1]))
    return count, step_max


@njit(cache=True)
def pull_carrots(p, t, pull, reach):
    """``t_i <- p_i + (t_i - p_i) reach / |t_i - p_i|`` for the robots ``pull`` (in place)."""
    for i in range(p.shape[0]):
        if pull[i]:
            rx, ry = t[i, 0] - p[i, 0], t[i, 1] - p[i, 1]
            f = reach / np.hypot(rx, ry)
            t[i, 0], t[i, 1] = p[i, 0] + rx * f, p[i, 1] + ry * f


@njit(cache=True, inline="always")
def _maximum(a, b):
    """``np.maximum`` of two floats (NaN propagates)."""
    if a != a:
        return a
    return a if a >= b else b


@njit(cache=True)
def _head_on_pass(p, nominal, stalled, radius, contact, radii, r_min, toward, early, free):
    """Pairs closer than ``radius`` (mixed fleets: then closer than their contact distance): flags of head_on_state.

    Robots are visited in grid order; each pair once, as ``i < j``.
    """
    n = p.shape[0]
    grid = _grid(p, radius)
    x0, y0, h, nx, ny, start, sid, sx, sy = grid
    r2 = radius * radius
    mixed = radii.shape[0] == n
    for e0 in range(n):
        i = sid[e0]
        xi, yi = sx[e0], sy[e0]
        ux, uy, len_i = 0.0, 0.0, -1.0  # robot i's unit heading, made at its first pair (most robots have none)
        gx_lo, gx_hi, gy_lo, gy_hi = _block(xi, yi, x0, y0, h, nx, ny)
        for gy in range(gy_lo, gy_hi + 1):
            for e in range(start[gx_lo + nx * gy], start[gx_hi + 1 + nx * gy]):
                j = sid[e]
                if j <= i:
                    continue
                dx, dy = sx[e] - xi, sy[e] - yi
                if not dx * dx + dy * dy <= r2:
                    continue
                dist = np.hypot(dx, dy)
                if mixed and not dist < contact + radii[i] + radii[j] - 2 * r_min:
                    continue
                if len_i < 0:
                    ux, uy = nominal[i, 0] - xi, nominal[i, 1] - yi
                    len_i = np.hypot(ux, uy)
                    li = _maximum(len_i, 1e-300)
                    ux, uy = ux / li, uy / li
                vx, vy = nominal[j, 0] - p[j, 0], nominal[j, 1] - p[j, 1]
                len_j = np.hypot(vx, vy)
                lj = _maximum(len_j, 1e-300)
                vx, vy = vx / lj, vy / lj
                dm = _maximum(dist, 1e-300)
                nx_, ny_ = dx / dm, dy / dm
                press_i = ux * nx_ + uy * ny_ > toward and len_i > 0 and dist > 0
                press_j = vx * -nx_ + vy * -ny_ > toward and len_j > 0 and dist > 0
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
