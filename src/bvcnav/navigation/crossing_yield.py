"""Yield at crossings: of two robots whose paths cross, the later one slows to pass behind.

Notation: robot ``i`` at ``p_i`` heads for its target along the unit
direction ``u_i`` (``L_i = |t_i - p_i|``). Two paths ``p_i + s u_i`` and
``p_j + s u_j`` with ``sin theta = |u_i x u_j| >= sin_min`` cross at
``p_i + s_i u_i = p_j + s_j u_j``. Two discs of radius ``r_s`` on these lines
overlap only while both are within ``c = (2 r_s + gap) / sin theta`` of the
crossing point (the ellipse of overlapping positions has that half-extent
along each line), so the crossing is a *zone* ``[s - c, s + c]`` on each path.

At equal speeds the robots meet in the zone when ``|s_i - s_j| < c``
(priority to the right is a traffic rule; this one is first come, first
served, the order in which ORCA's velocity obstacles let the pair pass at a
blind corner). The pair *conflicts* when both still have the zone ahead on
their way and pass through all of it (``-c < s``, ``s + c < L``: paths that
end in the zone converge on one waypoint, a door or a corner, and merge
there) within ``reach``, and they would meet there. The robot with the
larger ``s`` (ties: the larger index) *yields* when it is still outside the
zone (``s_y >= c``) and the leader moves (its last step along ``u_l`` at
least ``moving``; one held by a third robot or an obstacle would never clear
the zone): its target is pulled in along ``u_y`` to

    a = min(L_y, (s_y - c) * min(1, step / (s_l + c)))

ahead: it reaches the zone's near edge no sooner than the leader clears the
far edge at full speed (``(s_l + c) / step`` steps), slowing instead of
stopping when it is early by a little. Near-parallel paths (head-on or side
by side: ``sin theta < sin_min``) are :mod:`.give_way`'s.

Only targets change, and only closer along the robot's own direction; the
cell and the controller's safety tail are those of every step, so safety
(Zhou et al. 2017, Theorem 1) is untouched.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["crossing_yield_targets"]


def crossing_yield_targets(
    positions,
    targets,
    rows,
    *,
    safety_radius: float,
    gap: float,
    reach: float,
    step: float,
    moves=None,
    moving: float = 0.0,
    sin_min: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Targets of robots ``rows`` that yield at a crossing pulled in (module docstring).

    Parameters
    ----------
    positions, targets : (N, 2) array-likes, m
        Not modified.
    rows : (N,) bool array-like
        Robots the rule may steer and yield to (heading for their waypoint, not parked).
    safety_radius : float, m
        ``r_s``.
    gap : float, m
        Extra clearance of the zone (``c = (2 r_s + gap) / sin theta``).
    reach : float, m
        Only crossings within this distance along both paths count (``s_i, s_j <= reach``).
    step : float, m
        ``max_speed * dt``.
    moves : (N, 2) array-like, optional
        Each robot's last step, m; a leader must have moved at least ``moving`` along its path.
    moving : float, m
    sin_min : float
        Smallest ``sin theta`` of a crossing.

    Returns
    -------
    targets : (N, 2) new array, m
    yielding : (N,) bool array
        Robots whose target was pulled in.
    """
    p = np.asarray(positions, dtype=float)
    t = np.array(targets, dtype=float)
    n = len(p)
    yielding = np.zeros(n, dtype=bool)
    rows = np.asarray(rows, dtype=bool)
    rel = t - p
    length = np.hypot(rel[:, 0], rel[:, 1])
    rows = rows & (length > 1e-9)
    if rows.sum() < 2:
        return t, yielding
    idx = np.flatnonzero(rows)
    # both crossing points within reach: the robots are within 2 reach of each other
    pairs = cKDTree(p[idx]).query_pairs(2 * reach, output_type="ndarray")
    if not len(pairs):
        return t, yielding
    i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
    u = rel / np.where(length > 1e-9, length, 1.0)[:, None]
    ui, uj = u[i], u[j]
    cross = ui[:, 0] * uj[:, 1] - ui[:, 1] * uj[:, 0]
    sin = np.abs(cross)
    ok = sin >= sin_min
    i, j, ui, uj, cross, sin = i[ok], j[ok], ui[ok], uj[ok], cross[ok], sin[ok]
    if not len(i):
        return t, yielding
    d = p[j] - p[i]
    # p_i + s_i u_i = p_j + s_j u_j  (Cramer's rule on [u_i, -u_j] [s_i, s_j]^T = d)
    si = (d[:, 0] * uj[:, 1] - d[:, 1] * uj[:, 0]) / cross
    sj = (d[:, 0] * ui[:, 1] - d[:, 1] * ui[:, 0]) / cross
    c = (2 * safety_radius + gap) / sin
    # both pass through the whole zone before their targets: paths converging on one waypoint (a door,
    # a corner) merge there, they do not cross
    ahead = (si > -c) & (sj > -c) & (si + c < length[i]) & (sj + c < length[j]) & (si <= reach) & (sj <= reach)
    meet = ahead & (np.abs(si - sj) < c)
    later_i = (si > sj) | ((si == sj) & (i > j))
    y = np.where(later_i, i, j)
    lead = np.where(later_i, j, i)
    sy, sl = np.where(later_i, si, sj), np.where(later_i, sj, si)
    go = meet & (sy >= c)
    if moves is not None:
        mv = np.asarray(moves, dtype=float)
        go &= np.einsum("ij,ij->i", mv[lead], u[lead]) >= moving
    if not go.any():
        return t, yielding
    y, sy, sl, c = y[go], sy[go], sl[go], c[go]
    allowed = (sy - c) * np.minimum(1.0, step / np.maximum(sl + c, 1e-12))
    # a robot yielding to several leaders takes the closest cap
    cap = np.full(n, np.inf)
    np.minimum.at(cap, y, allowed)
    hit = np.isfinite(cap)
    a = np.minimum(length[hit], cap[hit])
    t[hit] = p[hit] + u[hit] * a[:, None]
    yielding[hit] = True
    return t, yielding
