"""Dense goal packings: spread out, then contract together (targets only).

Robots parked at the goals of a dense packing wall the others off: two parked
robots closer than ``4 r_s`` leave no gap a third can pass through, so a
packing filled from outside in (or a touching grid asked to permute) jams.
This module turns such a packing into a problem without walls.

Notation: ``g_i`` goal, ``P`` a *packing*: a connected component (at least
``min_robots`` goals) of the graph joining goals closer than ``gap``
(``gap = pack_gap_rs * r_s``, default 4: nobody passes between), ``c`` its
goals' centroid, ``p`` the smallest goal distance in ``P``, ``R = max_{i in
P} |g_i - c|``, ``r_s`` the safety radius, ``v dt`` one step.

1. **Spread.** Each member aims at its goal scaled about ``c`` by
   ``k = max(1, spread / p)`` (``spread = pack_spread_rs * r_s``):
   ``c + k (g_i - c)``, a copy of the packing whose gaps let robots through.
2. **Contract.** Once every member is within the goal tolerance of its spread
   point, the members follow one shared scale ``s`` from ``k`` down to 1:
   member targets are ``c + s (g_i - c)``, and ``s`` drops by

   ``delta = min(v dt, s p / 2 - r_s) / R``

   only in steps where every member stands within ``tol`` of its target. Why
   this is live: with members exactly at scale ``s`` each buffered Voronoi
   cell (Zhou et al. 2017, eq. 3) keeps at least ``s |g_i - g_j| / 2 - r_s``
   of room towards every other member ``j``, and the step to the next target
   is ``delta |g_i - c| <= delta R <= s p / 2 - r_s`` long, so every member's
   next target lies in its own cell (the geometric controller lands exactly
   on it; robots outside the packing may hold the scale back, never break
   it). When ``(s - 1) R`` is within half the goal tolerance, ``s = 1``: the
   goals themselves (this last move of at most half the tolerance may exceed
   the room of a touching packing; the controller then takes a member there
   over several steps, inside its cell as always). The shared scale is what orders the arrival: the inside
   of the packing fills at the same time as its rim, so no one is walled off.

Three guards keep a packing from freezing a run:

- **Planned with its neighbours.** A goal outside the packing closer than
  ``gap`` to a member's contraction path (the segment from ``g_i`` to its
  spread point; at ``s = 1`` this is the packing's own criterion) joins the
  packing: a robot parked there would otherwise stand on a contraction target,
  the member could never reach it and the scale could never drop.
- **Only packings that open gaps.** A packing whose spread copy would itself
  still be a packing (``k p < gap``, e.g. a workspace caps ``k`` near 1) opens
  no gap a robot could pass through; its robots navigate as usual (and stay
  free to make way), and its goals join no other packing.
- **Watchdog.** A packing that makes no progress for ``patience *
  spread / (v dt)`` steps (spread: its worst member's distance to its spread
  point does not shrink by ``tol``; contraction: the scale does not drop) is
  disbanded: its members aim at their goals again and are flagged stuck /
  yield like everyone else, so no packing holds a run for ever.

A touching permutation (starts on the goals, pitch ``2 r_s``) is the same
problem: spreading starts by moving the rim outwards first (each cell has no
room until its outer neighbours moved), the permutation runs at pitch
``spread``, and the contraction is the scheme above.

Only target points change; every controller still moves each robot inside its
buffered Voronoi cell, so safety (Zhou et al. 2017, Theorem 1) is untouched.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["Packings", "packing_components"]

SPREAD, CONTRACT, DONE = 0, 1, 2


def packing_components(goals: np.ndarray, gap: float, min_robots: int) -> np.ndarray:
    """Packing of each goal: components of the graph of goals closer than ``gap``.

    Parameters
    ----------
    goals : (N, 2) array, m
    gap : float, m
    min_robots : int
        Smaller components are no packing.

    Returns
    -------
    (N,) int array; the packing index (0, 1, ...) or -1
    """
    g = np.asarray(goals, dtype=float)
    n = len(g)
    out = np.full(n, -1, dtype=np.int64)
    if n < min_robots:
        return out
    pairs = cKDTree(g).query_pairs(gap, output_type="ndarray")
    if not len(pairs):
        return out
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    sizes = np.bincount(label)
    big = np.flatnonzero(sizes >= min_robots)
    remap = np.full(len(sizes), -1, dtype=np.int64)
    remap[big] = np.arange(len(big))
    return remap[label]


class Packings:
    """Spread-and-contract state of every packing of one scene (module docstring).

    Parameters
    ----------
    goals : (N, 2) array, m
    safety_radius : float, m
    step : float, m
        One step ``v dt`` (the smallest over the members in a mixed fleet).
    goal_tolerance : float, m
    gap, spread : float, m
    min_robots : int
    tolerance : float, m
        How close to its target a member must be for the scale to drop.
    patience : float, units of ``spread / step``
        Steps without progress (module docstring, "Watchdog") before a packing
        is disbanded (default 16: a backstop; at 4 it disbanded the touching 5 x 5
        transpose's packing while it waited to contract, 119 -> 664-1770 steps; 8 was
        the least that kept it).

    Attributes
    ----------
    disbanded : int
        Packings the watchdog has disbanded so far.
    workspace : (M, 2) array, m, optional
        Convex CCW workspace polygon: the spread factor ``k`` is capped so that
        every spread point keeps ``r_s`` from its boundary.
    """

    def __init__(
        self,
        goals: np.ndarray,
        *,
        safety_radius: float,
        step: float,
        goal_tolerance: float,
        gap: float,
        spread: float,
        min_robots: int,
        tolerance: float,
        workspace: np.ndarray | None = None,
        patience: float = 16.0,
    ):
        g = np.asarray(goals, dtype=float)
        self.goals = g
        self.rs = float(safety_radius)
        self.step = float(step)
        self.goal_tolerance = float(goal_tolerance)
        self.tolerance = float(tolerance)
        self.gap = float(gap)
        self.member = packing_components(g, gap, min_robots)  # (N,) packing index or -1
        # A spread copy must not land on another packing's copy or on a goal outside it: merge them
        # (one uniform scaling of all their goals keeps every distance >= before); a goal outside
        # next to a contraction path joins (module docstring). Each round adds at least one goal
        # to a packing or joins two: at most 2 N rounds.
        # A dissolved packing's goals stay outside for good (``_closed``): at most N more rounds.
        self._closed = np.zeros(len(g), dtype=bool)
        self._plan(spread, workspace)
        while True:
            while self._merge_overlaps(spread) or self._join_path_neighbours():
                self._plan(spread, workspace)
            if not self._drop_closed():
                break
            self._plan(spread, workspace)
        self.patience = max(1, int(np.ceil(float(patience) * spread / max(self.step, 1e-12))))
        self._best = np.full(self.n_packings, np.inf)  # (M,) best progress measure so far
        self._idle = np.zeros(self.n_packings, dtype=np.int64)  # (M,) steps without progress
        self.disbanded = 0

    def _plan(self, spread: float, workspace: np.ndarray | None) -> None:
        """Centre, pitch, radius and spread factor of every packing of ``self.member``."""
        g = self.goals
        self._members = self.member >= 0
        m = int(self.member.max(initial=-1)) + 1
        self.centre = np.zeros((m, 2))
        self.pitch = np.zeros(m)
        self.radius = np.zeros(m)
        for k in range(m):
            gk = g[self.member == k]
            self.centre[k] = gk.mean(axis=0)
            self.pitch[k] = cKDTree(gk).query(gk, k=2)[0][:, 1].min()
            self.radius[k] = np.linalg.norm(gk - self.centre[k], axis=1).max()
        self.spread = np.maximum(1.0, spread / np.maximum(self.pitch, 1e-12))  # (M,) k
        if workspace is not None and m:
            self.spread = np.minimum(self.spread, self._largest_spread(workspace))
        self.scale = self.spread.copy()  # (M,) s
        self.phase = np.full(m, SPREAD, dtype=np.int64)

    def _merge_overlaps(self, spread: float) -> bool:
        """Join packings whose spread points come closer than ``spread`` to another's (or to a goal outside)."""
        at = self.targets(self.goals)
        pairs = cKDTree(at).query_pairs(spread * (1 - 1e-9), output_type="ndarray")
        if not len(pairs):
            return False
        a, b = self.member[pairs[:, 0]], self.member[pairs[:, 1]]
        cross = (a != b) & ((a >= 0) | (b >= 0))  # two goals outside every packing stay outside
        cross &= ~self._closed[pairs[:, 0]] & ~self._closed[pairs[:, 1]]
        if not cross.any():
            return False
        n = len(self.goals)
        # Label graph: packings 0..M-1 and one node per robot outside a packing (M + row).
        m = self.n_packings
        node = np.where(self.member >= 0, self.member, m + np.arange(n))
        e = pairs[cross]
        own = np.column_stack([np.arange(n), np.arange(n)])
        edges = np.concatenate([node[e], node[own]])
        adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(m + n, m + n))
        _, label = connected_components(adj, directed=False)
        joined = label[node]
        sizes = np.bincount(joined)
        keep = (self.member >= 0) | (sizes[joined] > 1)
        _, relabel = np.unique(joined[keep], return_inverse=True)
        self.member = np.full(n, -1, dtype=np.int64)
        self.member[keep] = relabel
        return True

    def _join_path_neighbours(self) -> bool:
        """Add goals outside every packing closer than ``gap`` to a member's contraction path."""
        out = np.flatnonzero((self.member < 0) & ~self._closed)
        rows = np.flatnonzero(self._members)
        if not len(out) or not len(rows):
            return False
        k = self.member[rows]
        a = self.goals[rows]  # (R, 2) path ends at s = 1 ...
        d = (self.spread[k] - 1.0)[:, None] * (a - self.centre[k])  # ... and their run to s = k
        # candidates: within gap of a packing's spread disc (every path lies in it)
        near = np.zeros(len(out), dtype=bool)
        tree = cKDTree(self.goals[out])
        for j in range(self.n_packings):
            hit = tree.query_ball_point(self.centre[j], self.spread[j] * self.radius[j] + self.gap)
            near[hit] = True
        cand = out[near]
        if not len(cand):
            return False
        q = self.goals[cand]  # (C, 2)
        rel = q[None, :, :] - a[:, None, :]  # (R, C, 2)
        dd = np.einsum("rk,rk->r", d, d)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dd[:, None] > 0, np.einsum("rck,rk->rc", rel, d) / dd[:, None], 0.0)
        t = np.clip(t, 0.0, 1.0)
        dist = np.linalg.norm(rel - t[:, :, None] * d[:, None, :], axis=2)  # (R, C)
        closest = dist.argmin(axis=0)
        joins = dist[closest, np.arange(len(cand))] < self.gap
        if not joins.any():
            return False
        self.member[cand[joins]] = k[closest[joins]]
        return True

    def _drop_closed(self) -> bool:
        """Dissolve packings whose spread copy opens no gap (``k p < gap``); relabel the rest."""
        closed = self.spread * self.pitch < self.gap * (1 - 1e-9)
        if not closed.any():
            return False
        self._closed |= (self.member >= 0) & closed[np.maximum(self.member, 0)]
        keep = np.flatnonzero(~closed)
        remap = np.full(self.n_packings, -1, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        self.member = np.where(self.member >= 0, remap[np.maximum(self.member, 0)], -1)
        return True

    def _largest_spread(self, polygon: np.ndarray) -> np.ndarray:
        """(M,) largest ``k >= 1`` keeping every ``c + k (g_i - c)`` ``r_s`` inside a convex CCW polygon."""
        from ..geometry.polygon import polygon_halfplanes

        A, b = polygon_halfplanes(polygon)  # A x <= b inside
        b = b - self.rs * np.linalg.norm(A, axis=1)
        rows = np.flatnonzero(self._members)
        k = self.member[rows]
        rel = self.goals[rows] - self.centre[k]  # (R, 2)
        slope = rel @ A.T  # (R, F): a . (g - c)
        room = b[None, :] - self.centre[k] @ A.T  # b' - a . c
        with np.errstate(divide="ignore", invalid="ignore"):
            cap = np.where(slope > 0, room / slope, np.inf).min(axis=1)
        out = np.full(self.n_packings, np.inf)
        np.minimum.at(out, k, cap)
        return np.maximum(out, 1.0)

    @property
    def n_packings(self) -> int:
        return len(self.centre)

    def keys(self) -> list[tuple]:
        """A key per packing (members and their goals) to carry state across a retarget."""
        return [
            tuple(np.flatnonzero(self.member == k)) + tuple(self.goals[self.member == k].ravel())
            for k in range(self.n_packings)
        ]

    def carry_from(self, old: Packings) -> None:
        """Keep the phase and scale of packings that ``old`` has unchanged (same members, same goals)."""
        before = {key: k for k, key in enumerate(old.keys())}
        for k, key in enumerate(self.keys()):
            j = before.get(key)
            if j is not None:
                self.phase[k], self.scale[k] = old.phase[j], old.scale[j]
                self._best[k], self._idle[k] = old._best[j], old._idle[j]

    def targets(self, nominal: np.ndarray) -> np.ndarray:
        """(N, 2) ``nominal`` with members of unfinished packings at ``c + s (g_i - c)``, m."""
        if not self._members.any():
            return nominal
        rows = np.flatnonzero(self._members)
        k = self.member[rows]
        live = self.phase[k] != DONE
        if not live.any():
            return nominal
        rows, k = rows[live], k[live]
        out = np.array(nominal, dtype=float, copy=True)
        out[rows] = self.centre[k] + self.scale[k, None] * (self.goals[rows] - self.centre[k])
        return out

    def contracting(self) -> np.ndarray:
        """(N,) bool, members of packings in the contraction phase (their targets are exact)."""
        on = np.zeros(len(self.member), dtype=bool)
        on[self._members] = self.phase[self.member[self._members]] == CONTRACT
        return on

    def holding(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool, members waiting on purpose: at their spread point, or contracting."""
        on = self.contracting()
        if not self._members.any():
            return on
        rows = np.flatnonzero(self._members)
        k = self.member[rows]
        t = self.centre[k] + self.scale[k, None] * (self.goals[rows] - self.centre[k])
        near = np.linalg.norm(np.asarray(positions)[rows] - t, axis=1) <= self.goal_tolerance
        on[rows] |= (self.phase[k] == SPREAD) & near
        return on

    def update(self, positions: np.ndarray) -> None:
        """Advance the phase and scale of every packing after a step (module docstring)."""
        if not self.n_packings:
            return
        p = np.asarray(positions, dtype=float)
        rows = np.flatnonzero(self._members)
        k = self.member[rows]
        t = self.centre[k] + self.scale[k, None] * (self.goals[rows] - self.centre[k])
        off = np.linalg.norm(p[rows] - t, axis=1)
        m = self.n_packings
        worst = np.zeros(m)
        np.maximum.at(worst, k, off)
        spreading = self.phase == SPREAD
        spread_done = spreading & (worst <= self.goal_tolerance)
        self.phase[spread_done] = CONTRACT
        ready = (self.phase == CONTRACT) & (worst <= self.tolerance) & ~spread_done
        # Watchdog (module docstring): progress is a shrinking worst offset while spreading, a
        # dropping scale while contracting (it drops below in every ready step).
        closer = spreading & (worst < self._best - self.tolerance)
        progress = closer | spread_done | ready
        self._best = np.where(closer, worst, np.where(spreading & ~spread_done, self._best, np.inf))
        self._idle = np.where(progress, 0, self._idle + 1)
        stalled = (self._idle >= self.patience) & (self.phase != DONE)
        if stalled.any():
            self.phase[stalled] = DONE
            self.disbanded += int(stalled.sum())
            ready &= ~stalled
        if not ready.any():
            return
        s, R = self.scale[ready], np.maximum(self.radius[ready], 1e-12)
        room = np.maximum(s * self.pitch[ready] / 2 - self.rs, 0.0)
        final = (s - 1) * R <= self.goal_tolerance / 2  # every member within half the tolerance already
        s = np.where(final, 1.0, np.maximum(s - np.minimum(self.step, room) / R, 1.0))
        self.scale[ready] = s
        done = np.flatnonzero(ready)[final]
        self.phase[done] = DONE
