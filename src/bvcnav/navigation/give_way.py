"""Give way between routed robots that touch while their targets point across each other.

Notation: robots ``i`` and ``j`` at ``p_i``, ``p_j`` with unit target
directions ``u_i``, ``u_j``; ``n = (p_j - p_i) / |p_j - p_i|`` and ``t`` the
left normal of ``n``. The pair is in *contact* when ``|p_j - p_i| < 2 r_s +
gap`` and *locked* when both targets point at the other:
``u_i . n > c`` and ``u_j . (-n) > c``.

A buffered Voronoi cell (Zhou et al. 2017) of two robots in contact ends at
the robot itself on the side of the other: neither can move towards the
other, the geometric step (the closest point of the cell to the target,
Algorithm 1) slides along the shared edge. Two cases do not resolve by
themselves:

* **side by side** (``u_i . t`` and ``u_j . t`` of one sign, both at least
  ``s``): two robots travelling the same way that must swap sides (routes
  crossing at a small angle) slide along each other at full speed, each
  pushed off its route by the other, for as long as their routes stay in
  conflict (45 steps of 0.2 m in an obstacle field). The robot with the
  shorter remaining route *gives way*: it aims straight at the other (its
  tangential part removed), so its cell holds it while the other moves
  ahead; then it passes behind. Remaining route length as the priority:
  the robot that would arrive last keeps its speed (makespan).
* **head on** (both ``|u . t| < h``): the two press against each other. Both
  aim along their right normal (``-t`` for ``i``, ``t`` for ``j``) and slide
  past each other to the right (the right-hand rule of Zhou et al. 2017,
  Sec. V, applied at contact rather than after a stall), unless that
  segment of one ``reach`` hits an obstacle grown by the margin: that robot
  keeps its target and the other's turn suffices.

Only targets change; the cell and the controller's safety tail are those of
every step, so safety (Theorem 1) is untouched.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.convex import segments_clear
from ..tolerances import INSIDE_TOL

__all__ = ["give_way_targets"]


def give_way_targets(
    positions,
    targets,
    rows,
    priority,
    *,
    contact: float,
    reach: float,
    toward: float = 0.1,
    side: float = 0.25,
    head_on: float = 0.5,
    moves=None,
    moving: float = 0.0,
    obstacles: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Targets of robots ``rows`` in locked contact changed to give way (module docstring).

    Parameters
    ----------
    positions, targets : (N, 2) array-likes, m
    rows : (N,) bool array-like
        Robots the rule may steer (both robots of a pair must be rows).
    priority : (N,) array-like
        Larger keeps its speed side by side (remaining route length, m); ties: the larger index.
    contact : float, m
        Centre distance below which two robots are in contact (``2 r_s + gap``).
    reach : float, m
        Distance of the new targets from the robots.
    toward, side, head_on : float
        The cosines ``c``, ``s`` and ``h`` of the module docstring.
    moves : (N, 2) array-like, optional
        Each robot's last step, m. Side by side, a robot gives way only to a robot whose last step
        along the pair's common direction of travel was at least ``moving``: one held by an obstacle
        or a third robot would never move ahead.
    moving : float, m
    obstacles : ((K, E, 2), (K, E)) arrays, optional
        Half-planes of the obstacles grown by the margin; turns into them are dropped.

    Returns
    -------
    (N, 2) new array, m
    """
    p = np.asarray(positions, dtype=float)
    t = np.array(targets, dtype=float)
    rows = np.asarray(rows, dtype=bool)
    if rows.sum() < 2:
        return t
    idx = np.flatnonzero(rows)
    pairs = cKDTree(p[idx]).query_pairs(contact, output_type="ndarray")
    if not len(pairs):
        return t
    i, j = idx[pairs[:, 0]], idx[pairs[:, 1]]
    d = p[j] - p[i]
    dist = np.linalg.norm(d, axis=1)
    rel = t - p
    lu = np.linalg.norm(rel, axis=1)
    ok = (dist > 0) & (lu[i] > 0) & (lu[j] > 0)
    i, j, d, dist = i[ok], j[ok], d[ok], dist[ok]
    if not len(i):
        return t
    n = d / dist[:, None]
    tg = np.column_stack([-n[:, 1], n[:, 0]])  # left normal of n
    ui, uj = rel[i] / lu[i, None], rel[j] / lu[j, None]
    ci, cj = np.einsum("ij,ij->i", ui, n), -np.einsum("ij,ij->i", uj, n)
    ai, aj = np.einsum("ij,ij->i", ui, tg), np.einsum("ij,ij->i", uj, tg)
    locked = (ci > toward) & (cj > toward)
    beside = locked & (ai * aj > 0) & (np.minimum(np.abs(ai), np.abs(aj)) >= side)
    facing = locked & ~beside & (np.maximum(np.abs(ai), np.abs(aj)) < head_on)
    out = t.copy()
    if facing.any():
        rob = np.concatenate([i[facing], j[facing]])
        turn = np.concatenate([-tg[facing], tg[facing]])  # each robot's right normal
        goal = p[rob] + reach * turn
        if obstacles is not None and obstacles[0].shape[0]:
            clear = segments_clear(p[rob], goal, obstacles[0], obstacles[1], eps=2 * INSIDE_TOL)
            rob, goal = rob[clear], goal[clear]
        out[rob] = goal
    if beside.any():
        pr = np.asarray(priority, dtype=float)
        bi, bj, bn = i[beside], j[beside], n[beside]
        yi = (pr[bi] < pr[bj]) | ((pr[bi] == pr[bj]) & (bi < bj))  # i gives way
        rob, other = np.where(yi, bi, bj), np.where(yi, bj, bi)
        towards = np.where(yi[:, None], bn, -bn)  # from the robot giving way to the other
        if moves is not None:
            ahead = tg[beside] * np.sign(ai[beside])[:, None]  # the common direction of travel
            go = np.einsum("ij,ij->i", np.asarray(moves, dtype=float)[other], ahead) >= moving
            rob, towards = rob[go], towards[go]
        out[rob] = p[rob] + reach * towards
    return out
