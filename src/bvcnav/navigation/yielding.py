"""Make way: parked robots step off the predicted paths of unfinished robots.

In a dense crowd robots that arrive early park at their goals and wall the
others off: a robot parked within ``2 r_s`` of another's straight line
stops it (their buffered Voronoi cells meet on the line), and one parked a
little further off slows it down (the cell edge between them is at half
their distance minus ``r_s``). The reactive yield of
:class:`bvcnav.navigation.navigator.Navigator` moves a parked robot only
after the mover has stalled for ``stall_steps``. This rule acts before: every
step each *mover* ``i`` (unfinished, not waiting on purpose) predicts its
straight motion towards its current target point for ``H`` steps,

    ``s_i(t) = p_i + t u_i``, ``0 <= t <= L_i = min(d_i, H v dt)``,

(``u_i`` the unit direction to its target, ``d_i`` the distance left to its
nominal target). A parked robot ``j`` is *in the way* of ``i`` when its goal
``g_j`` lies in the strip

    ``-c < (g_j - p_i) . u_i <= L_i``   and   ``|(g_j - p_i) x u_i| < c``,
    ``c = 2 r_s + v dt``

(the mover passes it with one step to spare). Among the movers it is in the
way of, ``j`` serves the one that reaches it first (smallest
``(g_j - p_i) . u_i``) and aims at its goal moved across that mover's line to
the strip's edge, on the side it is already on (exactly on the line: the
mover's left, since movers detour to the right):

    ``x_j = g_j + (sigma c - (g_j - p_i) x u_i) n_i``,  ``n_i = perp(u_i)``, ``sigma = +-1``.

Once no mover's strip contains ``g_j`` (the mover is ``c`` past it) the robot
heads back to its goal. Only target points change: the controller still
moves every robot inside its own buffered Voronoi cell, so Zhou et al.
(2017), Theorem 1, keeps every pair ``>= 2 r_s`` apart whatever this rule
decides.

Notation: ``p`` positions, ``g`` goals, ``v dt`` one step at full speed,
``r_s`` the safety radius; lengths in m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["MakeWay", "make_way_targets"]


@dataclass(frozen=True)
class MakeWay:
    """Which parked robots make way this step, and where they go.

    Attributes
    ----------
    rows : (K,) int array
        Parked robots in the way of some mover.
    targets : (K, 2) array, m
        Their make-way points ``x_j``.
    movers : (K,) int array
        The mover each one makes way for.
    """

    rows: np.ndarray
    targets: np.ndarray
    movers: np.ndarray


def make_way_targets(
    positions: np.ndarray,
    directions: np.ndarray,
    lengths: np.ndarray,
    movers: np.ndarray,
    parked: np.ndarray,
    anchors: np.ndarray,
    clearance: float,
) -> MakeWay:
    """Make-way points of parked robots in the predicted strips of movers (module docstring).

    Parameters
    ----------
    positions : (N, 2) array_like, m
        Robot positions ``p``.
    directions : (N, 2) array_like
        Unit direction ``u_i`` of each mover's predicted motion (rows of
        non-movers are ignored; zero rows make no strip).
    lengths : (N,) array_like, m
        Length ``L_i`` of each mover's predicted segment.
    movers : (N,) bool array_like
        Robots whose strips count.
    parked : (N,) bool array_like
        Robots that may make way.
    anchors : (N, 2) array_like, m
        Where each parked robot belongs (its goal ``g_j``): the strip test and
        the make-way point use it, so a robot that stepped aside is tested
        where it will return to.
    clearance : float, m
        Half width ``c`` of the strips (``> 0``).

    Returns
    -------
    MakeWay
    """
    p = np.asarray(positions, dtype=float)
    u = np.asarray(directions, dtype=float)
    length = np.asarray(lengths, dtype=float)
    g = np.asarray(anchors, dtype=float)
    mv = np.flatnonzero(np.asarray(movers, dtype=bool) & (length > 0) & (np.abs(u).sum(axis=1) > 0))
    pk = np.flatnonzero(np.asarray(parked, dtype=bool))
    empty = MakeWay(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64))
    if len(mv) == 0 or len(pk) == 0:
        return empty
    # Candidate pairs: anchors within L_i + c of the mover (a disc containing its strip).
    tree = cKDTree(g[pk], balanced_tree=False, compact_nodes=False)
    near = tree.query_ball_point(p[mv], length[mv] + clearance)
    counts = np.fromiter((len(x) for x in near), dtype=np.int64, count=len(mv))
    if counts.sum() == 0:
        return empty
    i = np.repeat(mv, counts)
    j = pk[np.concatenate([np.asarray(x, dtype=np.int64) for x in near if len(x)])]
    keep = i != j
    i, j = i[keep], j[keep]
    rel = g[j] - p[i]
    along = np.einsum("kj,kj->k", rel, u[i])
    lateral = u[i, 0] * rel[:, 1] - u[i, 1] * rel[:, 0]  # > 0: j left of i's line
    hit = (along > -clearance) & (along <= length[i]) & (np.abs(lateral) < clearance)
    i, j, along, lateral = i[hit], j[hit], along[hit], lateral[hit]
    if len(j) == 0:
        return empty
    # Each parked robot serves the mover that reaches it first.
    order = np.lexsort((along, j))
    first = np.ones(len(order), dtype=bool)
    first[1:] = j[order][1:] != j[order][:-1]
    pick = order[first]
    i, j, lateral = i[pick], j[pick], lateral[pick]
    side = np.where(lateral >= 0, 1.0, -1.0)
    normal = np.column_stack([-u[i, 1], u[i, 0]])  # left of the mover's heading
    targets = g[j] + ((side * clearance - lateral) * 1.0)[:, None] * normal
    return MakeWay(j, targets, i)
