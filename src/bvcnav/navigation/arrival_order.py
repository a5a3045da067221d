"""Arrival order: a robot whose goal lies on a deeper follower's path parks last.

In a closed corridor or a dead end the goals of a group fill the far end.
Robots that arrive first park where everyone behind them has to pass: when
each robot goes to the mirror slot of its start, the front robot of a group
has the shallowest goal and parks across the path of every deeper robot.
This rule orders arrivals deep first (the packing rule, :mod:`.packing`,
orders arrivals inside a packing with one shared scale; here the order is
one of depth along the direction of travel).

Notation: ``p`` positions, ``g`` goals, ``a_i`` the unit direction from the
position where robot ``i`` got its goal to the goal (the side it comes from),
``u_j = (g_j - p_j) / |g_j - p_j|``, ``w = 2 r_s + v dt`` the lane width (the
make-way strip, :mod:`.yielding`), ``r_s`` the safety radius, ``v dt`` one
step. Lengths in m.

**Blocking.** Robot ``i`` *blocks* an unfinished robot ``j != i`` of the same
direction (``a_i . a_j >= cos 60 deg``) when ``g_i`` lies in ``j``'s lane
ahead of it and ``g_j`` lies deeper:

    ``-w < (g_i - p_j) . u_j < |g_j - p_j| - r_s``  and  ``|(g_i - p_j) x u_j| < w``

(``j`` has not yet passed ``g_i`` by a lane width, and ``g_i`` lies more than
``r_s`` short of ``g_j``: a goal beside ``g_j`` is not in the way).

**Hold.** A blocking robot that has not reached its goal does not park yet:
it waits at a place in a *queue* short of its goal, on the side it comes
from, until no follower is blocked by it; then it parks. Held robots, the one
nearest its goal first (then by index), take the first point

    ``g_i - (d + m r_s) a_i``,  ``m = 0, 1, ..., queue_rs``,  ``d = hold_rs r_s``,

that (1) is no farther from ``g_i`` than the robot itself (a place behind it
would lie among its own followers), (2) lies in the free space, (3) keeps
``gap = gap_rs r_s + v dt`` from every place taken before and from every
parked robot (at ``gap_rs = 4`` a robot passes between two of them; so the
held robots of a corridor two lanes wide stand staggered, and the deeper ones
weave past), and (4) lies outside the lane of every unfinished robot coming
the other way (``a_i . a_j <= -cos 60 deg``; in a corridor whose two groups
swap, the queue forms in the lane the oncoming group does not use). A robot
that finds no place is not held this step: it heads for its goal. A held
robot within the goal tolerance of its place waits on purpose (it is not
flagged stuck; the reactive yield may still move it).

**Cycles release.** Depth is measured along ``u_j`` of each follower, so in
odd layouts two robots may block each other. Each robot waits at most
``patience * (d + w) / (v dt)`` steps at its place in all (a fixed bound per
robot); after that it parks whatever the followers do, and the make-way rule
moves it off a follower's path as before.

Only targets change: the controller still moves every robot inside its
buffered Voronoi cell, so pairs stay ``>= 2 r_s`` apart whatever the order
(Zhou et al. 2017, Theorem 1).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .yielding import _outside  # the eroded free-space test of make way

__all__ = ["ArrivalOrder", "blocking_pairs", "in_lanes"]

#: cos 60 deg: robots whose travel directions differ by less than this are of one direction.
_SAME_DIRECTION = 0.5


def in_lanes(
    points: np.ndarray,
    rows: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    followers: np.ndarray,
    lane: float,
    reach: float,
    *,
    end: float,
    approach: np.ndarray | None = None,
    opposite: bool = False,
) -> np.ndarray:
    """(K,) bool, points ``points[k]`` (of robots ``rows[k]``) in the lane of some follower ``j != rows[k]``.

    The lane of ``j`` is the strip ``-w < (x - p_j) . u_j < |g_j - p_j| - end``, ``|(x - p_j) x u_j| < w``
    (module docstring).

    Parameters
    ----------
    points : (K, 2) array_like, m
    rows : (K,) int array_like
        The robot each point belongs to (its own lane does not count).
    positions, goals : (N, 2) array_like, m
    followers : (N,) bool array_like
        Robots whose lanes count.
    lane : float, m
        Lane half width ``w``.
    reach : float, m
        Only followers within ``reach`` of a point count (a neighbour search bound).
    end : float, m
        The lane stops ``end`` short of ``g_j``.
    approach : (N, 2) array_like, optional
        Unit directions ``a``: if given, only followers with ``a_i . a_j >= cos 60 deg`` count
        (``opposite``: ``a_i . a_j <= -cos 60 deg``).
    opposite : bool

    Returns
    -------
    (K,) bool
    """
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    rows = np.asarray(rows, dtype=np.int64)
    p = np.asarray(positions, dtype=float)
    g = np.asarray(goals, dtype=float)
    fol = np.flatnonzero(np.asarray(followers, dtype=bool))
    out = np.zeros(len(x), dtype=bool)
    if not len(x) or not len(fol):
        return out
    near = cKDTree(p[fol]).query_ball_point(x, reach)
    sizes = np.fromiter((len(q) for q in near), dtype=np.int64, count=len(x))
    if not sizes.sum():
        return out
    k = np.repeat(np.arange(len(x)), sizes)  # (P,) pair rows: point k, follower j
    j = fol[np.concatenate([np.asarray(q, dtype=np.int64) for q in near if len(q)])]
    keep = rows[k] != j
    if approach is not None:
        a = np.asarray(approach, dtype=float)
        cos = np.einsum("pk,pk->p", a[rows[k]], a[j])
        keep &= (cos <= -_SAME_DIRECTION) if opposite else (cos >= _SAME_DIRECTION)
    k, j = k[keep], j[keep]
    seg = g[j] - p[j]
    length = np.hypot(seg[:, 0], seg[:, 1])
    u = seg / np.maximum(length, 1e-12)[:, None]
    rel = x[k] - p[j]
    along = np.einsum("pk,pk->p", rel, u)
    across = np.abs(rel[:, 0] * u[:, 1] - rel[:, 1] * u[:, 0])
    hit = (along > -lane) & (along < length - end) & (across < lane)
    out[k[hit]] = True
    return out


def blocking_pairs(
    positions: np.ndarray,
    goals: np.ndarray,
    approach: np.ndarray,
    candidates: np.ndarray,
    followers: np.ndarray,
    lane: float,
    reach: float,
    end: float,
) -> np.ndarray:
    """(N,) bool, robots ``candidates`` whose goal lies in the lane of a deeper follower (module docstring).

    Parameters
    ----------
    positions, goals : (N, 2) array_like, m
    approach : (N, 2) array_like
        Unit direction ``a_i`` each robot comes from towards its goal.
    candidates, followers : (N,) bool array_like
        Robots that may block; robots that may be blocked (unfinished).
    lane : float, m
        Lane half width ``w``.
    reach : float, m
        Only followers within ``reach`` of ``g_i`` count (a neighbour search bound).
    end : float, m
        ``g_j`` lies deeper than ``g_i`` by more than this along ``u_j``.

    Returns
    -------
    (N,) bool
    """
    g = np.asarray(goals, dtype=float)
    cand = np.flatnonzero(np.asarray(candidates, dtype=bool))
    out = np.zeros(len(g), dtype=bool)
    out[cand] = in_lanes(g[cand], cand, positions, g, followers, lane, reach, end=end, approach=approach)
    return out


class ArrivalOrder:
    """Hold-short state of every robot of one scene (module docstring).

    Parameters
    ----------
    starts, goals : (N, 2) array_like, m
        Where each robot got its goal, and the goal.
    safety_radius : float, m
    step : float, m
        One step ``v dt``.
    goal_tolerance : float, m
    hold_rs : float, units of r_s
        Distance ``d`` of the first place short of the goal.
    patience : float, units of ``(d + w) / (v dt)``
        Most steps a robot waits at its place in all.
    reach_rs : float, units of r_s
        Followers farther than this from a goal are not considered.
    gap_rs : float, units of r_s
        Places in the queue keep ``gap_rs r_s + v dt`` apart (and from parked robots): at 4 a
        robot passes between two of them.
    queue_rs : float, units of r_s
        The queue reaches at most this far past the first place.
    oncoming : bool
        Places in the queue keep out of the lanes of robots coming the other way.
    workspace : bvcnav.workspace.Workspace, optional
        Free space for the queue (None: unbounded).
    """

    def __init__(
        self,
        starts: np.ndarray,
        goals: np.ndarray,
        *,
        safety_radius: float,
        step: float,
        goal_tolerance: float,
        hold_rs: float,
        patience: float,
        reach_rs: float,
        gap_rs: float = 4.0,
        queue_rs: float = 20.0,
        oncoming: bool = True,
        workspace=None,
    ):
        s = np.array(starts, dtype=float)
        g = np.array(goals, dtype=float)
        d = g - s
        norm = np.hypot(d[:, 0], d[:, 1])
        self.approach = np.where(norm[:, None] > 0, d / np.maximum(norm, 1e-12)[:, None], 0.0)  # (N, 2) a_i
        self.goals = g
        self.rs = float(safety_radius)
        self.step = float(step)
        self.tol = float(goal_tolerance)
        self.lane = 2 * self.rs + self.step
        self.hold_distance = float(hold_rs) * self.rs
        self.hold_points = g - self.hold_distance * self.approach  # (N, 2) the queue's first places
        self.reach = float(reach_rs) * self.rs
        self.budget = int(np.ceil(float(patience) * (self.hold_distance + self.lane) / max(self.step, 1e-12)))
        n = len(g)
        self.held = np.zeros(n, dtype=bool)  # aiming at their place in the queue
        self.used = np.zeros(n, dtype=np.int64)  # steps held so far
        self.released = 0  # robots whose patience ran out
        self.hold_targets = self.hold_points.copy()  # (N, 2) places in the queue
        self.workspace = workspace
        self.gap = float(gap_rs) * self.rs + self.step
        self.queue_steps = max(0, int(np.ceil(float(queue_rs))))
        self.oncoming = bool(oncoming)

    def retarget(self, rows: np.ndarray, positions: np.ndarray, goals: np.ndarray) -> None:
        """Robots ``rows`` got new goals: they come from ``positions[rows]`` now."""
        rows = np.asarray(rows, dtype=np.int64)
        g = np.array(goals, dtype=float)
        d = g[rows] - np.asarray(positions, dtype=float)[rows]
        norm = np.hypot(d[:, 0], d[:, 1])
        self.goals = g
        self.approach[rows] = np.where(norm[:, None] > 0, d / np.maximum(norm, 1e-12)[:, None], 0.0)
        self.hold_points = g - self.hold_distance * self.approach
        self.hold_targets = self.hold_points.copy()
        self.held[rows] = False
        self.used[rows] = 0

    def targets(self, nominal: np.ndarray) -> np.ndarray:
        """(N, 2) ``nominal`` with held robots at their hold targets, m."""
        if not self.held.any():
            return nominal
        out = np.array(nominal, dtype=float, copy=True)
        out[self.held] = self.hold_targets[self.held]
        return out

    def holding(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool, held robots at their hold targets (waiting on purpose)."""
        if not self.held.any():
            return self.held.copy()
        d = np.hypot(*(np.asarray(positions, dtype=float) - self.hold_targets).T)
        return self.held & (d <= self.tol)

    def _queue(self, p: np.ndarray, done: np.ndarray) -> None:
        """Places of the held robots in the queue (module docstring, "Hold"); unplaced ones are not held."""
        self.hold_targets = self.hold_points.copy()
        rows = np.flatnonzero(self.held)
        if not len(rows):
            return
        left = np.hypot(*(p - self.goals).T)
        rows = rows[np.lexsort((rows, left[rows]))]
        m = np.arange(self.queue_steps + 1) * self.rs
        parked = cKDTree(p[done]) if done.any() else None
        taken: list[np.ndarray] = []
        for i in rows:
            off = self.hold_distance + m
            cand = self.goals[i] - off[:, None] * self.approach[i]  # (M, 2)
            ok = off <= max(left[i], self.hold_distance)
            if self.workspace is not None:
                ok &= ~_outside(self.workspace, cand)
            if self.oncoming:  # not in the lane of a robot coming the other way
                ok[ok] &= ~in_lanes(
                    cand[ok], np.full(int(ok.sum()), i), p, self.goals, ~done, self.lane, self.reach,
                    end=0.0, approach=self.approach, opposite=True,
                )  # fmt: skip
            if parked is not None and ok.any():
                ok[ok] = parked.query(cand[ok], distance_upper_bound=self.gap)[0] >= self.gap
            if taken:
                other = np.asarray(taken)  # (T, 2) places taken this step
                d = np.hypot(*(cand[:, None, :] - other[None, :, :]).transpose(2, 0, 1))
                ok &= (d >= self.gap).all(axis=1)
            first = np.flatnonzero(ok)
            if not len(first):
                self.held[i] = False
                continue
            self.hold_targets[i] = cand[first[0]]
            taken.append(cand[first[0]])

    def update(self, positions: np.ndarray, reached: np.ndarray, exempt: np.ndarray | None = None) -> None:
        """Hold or release every robot after a step.

        Parameters
        ----------
        positions : (N, 2) array_like, m
        reached : (N,) bool array_like
            Robots at their goals (they are parked: make way moves them, not this rule).
        exempt : (N,) bool array_like, optional
            Robots this rule leaves alone (e.g. members of a packing).
        """
        p = np.asarray(positions, dtype=float)
        done = np.asarray(reached, dtype=bool)
        free = ~done if exempt is None else ~done & ~np.asarray(exempt, dtype=bool)
        # a robot at its goal is parked: it starts no hold (make way moves it); a held one keeps holding
        cand = (free | self.held) & (self.used < self.budget)
        blocks = blocking_pairs(p, self.goals, self.approach, cand, ~done, self.lane, self.reach, self.rs)
        self.used += self.holding(p) & blocks
        self.held = blocks  # patience counts steps waiting at the hold point only
        out = blocks & (self.used >= self.budget)
        if out.any():
            self.released += int(out.sum())
            self.held &= ~out
        self._queue(p, done)
