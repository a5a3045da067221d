"""Compiled pass of the reactive yield: robots ahead of a flagged robot step aside.

When a robot ``i`` is flagged stuck and starts a detour, every robot ``j``
within the yield radius ``R`` of it (``|p_j - p_i|^2 <= R^2``), ahead of it
on its way to its nominal target and off its line by less than ``R``,

    ``(p_j - p_i) . u_i > 0``  and  ``|u_i x (p_j - p_i)| < R``,
    ``u_i = (t_i - p_i) / |t_i - p_i|``,

is sent ``D`` (the yield distance) sideways, away from ``i``'s line (to its
left when exactly on it), for ``yield_steps`` steps, unless it is yielding or
detouring already, moved by a packing's contraction, parked while parked
robots may not yield, or moving while moving robots may not, or has priority
over ``i`` (closer to its goal; ties: the smaller index). The flagged robots
are visited in index order and each one's candidates in index order, and a
robot sent aside is not sent again (the order fixes which mover it serves).

This module replaces the Python loop over the flagged robots and their
k-d tree ball queries (``Navigator._make_blockers_yield``) with one compiled
pass, bit for bit: the flagged robots are counting-sorted into a dense uniform
grid (:func:`bvcnav.navigation.contact_kernels._grid`, cells of side at least
``R (1 + 1e-9)``) and every robot, in index order, scans the 3 x 3 block of
cells around it, so each flagged robot's candidates come in index order with
no sort; the pair test is that of SciPy's ``cKDTree.query_ball_point``
(``dx^2 + dy^2 <= R * R``). The arithmetic of ``u``, the lateral offset and
the waypoint is the loop's. The one product the loop left to BLAS (``ahead``,
numpy's ``off @ u``, whose rounding depends on the BLAS kernel: on this
machine it is not ``dx u_x + dy u_y``) is only compared with zero: the pass
computes it as ``dx u_x + dy u_y``, and for the candidate pairs where the sign
could depend on the rounding (``|ahead| <= 4 eps (|dx u_x| + |dy u_y|)``, both
products nonzero: a robot almost exactly abreast) :func:`blockers_yield` takes
numpy's value first, so the result is the loop's on any BLAS.

Notation: ``p`` positions, ``t`` nominal targets, lengths in m.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .contact_kernels import _block, _grid, _rows_of

__all__ = ["blockers_yield"]

#: Relative bound on the rounding of a two-term dot product under any evaluation order or FMA.
_DOT_SLACK = 4.0 * np.finfo(float).eps
#: Up to this many flagged robots each robot is tested against all of them (no grid).
_FEW_QUERIES = 24


@njit(cache=True)
def _candidates(p, q, radius):
    """CSR of the robots within ``radius`` of each query point ``q[k]``, in index order.

    Returns ``(start, near)``: the robots ``j`` with ``|p_j - q_k|^2 <= radius^2``
    are ``near[start[k]:start[k + 1]]``, ascending (every robot, in index order,
    adds itself to the queries in its grid block, or, for at most
    ``_FEW_QUERIES`` queries, to every query it is near).
    """
    r2 = radius * radius
    m = q.shape[0]
    count = np.zeros(m + 1, dtype=np.int64)
    if m <= _FEW_QUERIES:  # every robot against every query: cheaper than a grid block per robot
        for sweep in range(2):
            if sweep == 1:
                for k in range(m):
                    count[k + 1] += count[k]
                fill = count[:-1].copy()
                near = np.empty(count[m], dtype=np.int64)
            for j in range(p.shape[0]):
                xj, yj = p[j, 0], p[j, 1]
                for k in range(m):
                    dx, dy = xj - q[k, 0], yj - q[k, 1]
                    if dx * dx + dy * dy <= r2:
                        if sweep == 0:
                            count[k + 1] += 1
                        else:
                            near[fill[k]] = j
                            fill[k] += 1
        return count, near
    grid = _grid(q, radius)
    x0, y0, h, nx, ny, gstart, sid, sx, sy = grid
    for sweep in range(2):  # count, then fill
        if sweep == 1:
            for k in range(m):
                count[k + 1] += count[k]
            fill = count[:-1].copy()
            near = np.empty(count[m], dtype=np.int64)
        for j in range(p.shape[0]):
            xj, yj = p[j, 0], p[j, 1]
            gx_lo, gx_hi, gy_lo, gy_hi = _block(xj, yj, x0, y0, h, nx, ny)
            for gy in range(gy_lo, gy_hi + 1):
                for e in range(gstart[gx_lo + nx * gy], gstart[gx_hi + 1 + nx * gy]):
                    dx, dy = xj - sx[e], yj - sy[e]
                    if not dx * dx + dy * dy <= r2:
                        continue
                    k = sid[e]
                    if sweep == 0:
                        count[k + 1] += 1
                    else:
                        near[fill[k]] = j
                        fill[k] += 1
    return count, near


@njit(cache=True)
def _rounding_pairs(idx, p, nominal, dist, start, near, radius):
    """Candidates ``e`` (of :func:`_candidates`) whose ``ahead`` sign may depend on the rounding.

    Those with ``|ahead| <= 4 eps (|dx u_x| + |dy u_y|)``, both products nonzero,
    within ``radius`` of the flagged robot's line and not the robot itself (the
    other tests of the pass depend on its state, these do not).
    """
    out = np.empty(len(near), dtype=np.int64)
    m = 0
    for k in range(len(idx)):
        i = idx[k]
        if not dist[i] > 0:
            continue
        ux = (nominal[i, 0] - p[i, 0]) / dist[i]
        uy = (nominal[i, 1] - p[i, 1]) / dist[i]
        for e in range(start[k], start[k + 1]):
            j = near[e]
            dx = p[j, 0] - p[i, 0]
            dy = p[j, 1] - p[i, 1]
            if j == i or abs(ux * dy - uy * dx) >= radius:
                continue
            a, b = dx * ux, dy * uy
            if abs(a + b) <= _DOT_SLACK * (abs(a) + abs(b)) and a != 0 and b != 0:
                out[m] = e
                m += 1
    return out[:m]


@njit(cache=True)
def _yield_pass(
    idx, p, nominal, dist, remaining, reached, holding, contracting, detour_left, yield_left,
    yield_parked, priority, radius, distance, yield_steps, step, waypoint, stall_count, last_progress,
    best_distance, start, near, rounding, ahead_given,
):  # fmt: skip
    """The loop of the module docstring, in place; returns the number of robots sent aside.

    ``start, near``: the candidates of :func:`_candidates`; for the candidates
    ``e`` with ``rounding[e]`` the sign of ``ahead`` is ``ahead_given[e]`` (numpy's).
    """
    events = 0
    for k in range(len(idx)):
        i = idx[k]
        if dist[i] <= 0:
            continue
        ux = (nominal[i, 0] - p[i, 0]) / dist[i]
        uy = (nominal[i, 1] - p[i, 1]) / dist[i]
        for e in range(start[k], start[k + 1]):
            j = near[e]
            if j == i or yield_left[j] > 0 or detour_left[j] > 0:
                continue
            if contracting[j]:
                continue  # the contraction waits for it; moving it away only stalls the packing
            if reached[j] or holding[j]:
                if not yield_parked:
                    continue
            elif not priority:
                continue
            elif remaining[j] > remaining[i] if remaining[j] != remaining[i] else j <= i:
                continue  # j has priority over i: (remaining[j], -j) >= (remaining[i], -i)
            dx = p[j, 0] - p[i, 0]
            dy = p[j, 1] - p[i, 1]
            lateral = ux * dy - uy * dx  # > 0: j left of i's path
            ahead = dx * ux + dy * uy
            if rounding[e]:
                ahead = 1.0 if ahead_given[e] else -1.0
            if ahead <= 0 or abs(lateral) >= radius:
                continue
            side = 1.0 if lateral >= 0 else -1.0
            waypoint[j, 0] = p[j, 0] + distance * (-uy * side)
            waypoint[j, 1] = p[j, 1] + distance * (ux * side)
            yield_left[j] = yield_steps  # not sent again (with yield_steps > 0)
            stall_count[j] = 0
            last_progress[j] = step
            best_distance[j] = np.inf
            events += 1
    return events


def blockers_yield(
    idx, p, nominal, dist, remaining, reached, holding, contracting, detour_left, yield_left,
    yield_parked: bool, priority: bool, radius: float, distance: float, yield_steps: int, step: int,
    waypoint, stall_count, last_progress, best_distance,
) -> int:  # fmt: skip
    """Send the robots ahead of the flagged robots ``idx`` aside (module docstring); in place.

    Parameters
    ----------
    idx : (K,) int array
        Flagged robots starting a detour, ascending.
    p, nominal : (N, 2) float arrays, m
        Positions and nominal targets.
    dist : (N,) float array, m
        ``|nominal - p|``.
    remaining : (N,) float array, m
        Distance of each robot to its goal (priority: the smaller goes first);
        read only with ``priority`` (without it any array, e.g. empty).
    reached, holding, contracting : (N,) bool arrays
    detour_left, yield_left : (N,) int arrays, steps
        ``yield_left`` is written.
    yield_parked, priority : bool
        Whether parked (reached or holding) and moving robots may yield.
    radius, distance : float, m
        Yield radius ``R`` and distance ``D``.
    yield_steps, step : int
        Steps a yield lasts; the current step (``last_progress`` of a robot sent aside).
    waypoint : (N, 2) float array, m
    stall_count, last_progress : (N,) int arrays
    best_distance : (N,) float array, m
        Written for the robots sent aside.

    Returns
    -------
    int
        The number of robots sent aside (a robot sent twice counts twice).
    """
    idx = np.asarray(idx, dtype=np.int64)
    start, near = _candidates(p, _rows_of(p, idx), float(radius))
    rounding = np.zeros(len(near), dtype=bool)
    ahead_given = np.zeros(len(near), dtype=bool)
    for e in _rounding_pairs(idx, p, nominal, dist, start, near, float(radius)):
        i, j = idx[np.searchsorted(start, e, side="right") - 1], near[e]
        u = (nominal[i] - p[i]) / dist[i]  # the loop's numpy arithmetic and its BLAS dot product
        rounding[e], ahead_given[e] = True, (p[j] - p[i]) @ u > 0
    return int(
        _yield_pass(
            idx, p, nominal, dist, remaining, reached, holding, contracting, detour_left, yield_left,
            bool(yield_parked), bool(priority), float(radius), float(distance), int(yield_steps), int(step),
            waypoint, stall_count, last_progress, best_distance, start, near, rounding, ahead_given,
        )
    )  # fmt: skip
