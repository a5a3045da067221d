"""Re-routing robots whose route waypoint is hidden behind an obstacle.

A routed robot aims at the point of its buffered Voronoi cell closest to its
waypoint ``w_k`` (Zhou et al. 2017, Algorithm 1). While the segment from the
robot to ``w_k`` misses every obstacle grown by the margin ``O^m``, that
point moves it along the leg. Neighbours can push a robot off its leg, out of
sight of ``w_k``; usually the closest point then slides along the obstacle's
edge and round its corner. In a concave pocket of an obstacle (the corner
between a wall and a fin, a U-shaped shelf) it does not: the closest point of
the cell to a waypoint behind the pocket's far side is the robot's own
position, and the robot waits there until the deadlock rules detour it
(dozens of steps). :meth:`bvcnav.navigation.routing.Router.update` sends a
robot back a leg when it sees ``w_{k-1}``; in the pocket it sees neither.

The rule here: a robot that has seen neither ``w_k`` nor ``w_{k-1}`` for
``patience`` consecutive steps gets a new shortest route from where it
stands (:meth:`Router.replan`): the visibility graph's first leg from the
robot is, by construction, a segment it can follow (it misses ``O^m``), so
the new waypoint is in sight and the closest point leads out of the pocket
round the obstacle's corners. A robot with no route from where it stands (a
controller without cells let it into an obstacle's margin) keeps its route.

Notation: ``p`` (N, 2) positions, m; ``w`` (N, m, 2) the router's padded
waypoint table, m; ``leg`` (N,) the waypoint each robot aims at.
"""

from __future__ import annotations

import numpy as np

from ..tolerances import INSIDE_TOL
from .routing import NoRouteError, segments_clear_of_discs

__all__ = ["hidden_waypoints", "Rerouter", "STILL_STEPS"]

#: A robot past ``w_{k-1}`` is hidden only while its last step was at most this many of its
#: steps ``v_i dt`` long and no robot is within ``2 r_s + 2 v_i dt`` of it (0.25: measured on 63
#: unseen scenes against 0 = always; see docs/deadlock.md, "Re-routing").
STILL_STEPS = 0.25


def hidden_waypoints(router, positions, rows=None, past=None) -> np.ndarray:
    """(N,) bool: robots that see neither their waypoint nor (past leg 0) the one before.

    A robot that sees ``w_{k-1}`` but stands past it along the leg ``w_{k-1} -> w_k`` (pushed along
    a wall beyond the door post it turned at, behind the wall from ``w_k``) is hidden too: going
    back a leg would turn it round, so :meth:`~bvcnav.navigation.routing.Router.update` keeps its
    leg, and the closest point of its cell to ``w_k`` presses it against the wall.

    Sight is the exact disc test (:func:`~bvcnav.navigation.routing.segments_clear_of_discs`: the
    segment keeps ``margin - 2 INSIDE_TOL`` from every obstacle), the test of the roadmap's legs
    from where robots stand. The mitered offset would hide every waypoint from a robot on the
    margin beside an obstacle's corner (a door post), which sees them.

    Parameters
    ----------
    router : bvcnav.navigation.routing.Router
    positions : (N, 2) array_like, m
    rows : (N,) bool array_like, optional
        Robots to test (default: all); the others are reported as not hidden.
    past : (N,) bool array, optional
        Filled in place: True for the hidden robots that see ``w_{k-1}`` but stand past it.

    Returns
    -------
    (N,) bool array
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    out = np.zeros(n, dtype=bool)
    if not len(router.ws.obstacles):
        return out
    idx = np.arange(n) if rows is None else np.flatnonzero(np.asarray(rows, dtype=bool))
    if not len(idx):
        return out
    ws, tol = router.ws, 2 * INSIDE_TOL
    k = router.leg[idx]
    hidden = ~segments_clear_of_discs(p[idx], router._wp[idx, k], ws, tol)
    prev = idx[hidden & (k > 0)]
    if len(prev):
        w0, w1 = router._wp[prev, router.leg[prev] - 1], router._wp[prev, router.leg[prev]]
        sees_prev = segments_clear_of_discs(p[prev], w0, ws, tol)
        before = np.einsum("ij,ij->i", p[prev] - w0, w1 - w0) < 0
        hidden[np.searchsorted(idx, prev[sees_prev & before])] = False
        if past is not None:
            past[prev[sees_prev & ~before]] = True
    out[idx[hidden]] = True
    return out


class Rerouter:
    """Counts the steps each robot's waypoint has been hidden; re-plans after ``patience``.

    Parameters
    ----------
    n : int
        Number of robots.
    patience : int
        Consecutive hidden steps before a robot is re-routed (>= 1).

    Attributes
    ----------
    hidden_steps : (N,) int array
    reroutes : int
        Robots re-routed so far.
    """

    def __init__(self, n: int, patience: int):
        self.patience = int(patience)
        self.hidden_steps = np.zeros(int(n), dtype=np.int64)
        self.reroutes = 0
        self._previous: np.ndarray | None = None
        self._past_gap: np.ndarray | None = None  # distance to the goal at the last such re-route, m

    def update(self, router, positions, rows) -> np.ndarray:
        """Count hidden waypoints of robots ``rows`` and re-route the patient ones.

        Parameters
        ----------
        router : bvcnav.navigation.routing.Router
            Re-routed in place (:meth:`~bvcnav.navigation.routing.Router.replan` to each robot's
            final waypoint, its goal).
        positions : (N, 2) array_like, m
        rows : (N,) bool array_like
            Robots that follow their route this step (not parked, held or guided elsewhere);
            the others' counts restart.

        Returns
        -------
        (K,) int array
            The robots re-routed this step.
        """
        p = np.asarray(positions, dtype=float)
        past = np.zeros(len(p), dtype=bool)
        hidden = hidden_waypoints(router, p, rows, past)
        # one past its w_{k-1} counts only while it stands still (pressed against the wall): a
        # robot sliding round a corner in a crowd regains sight by itself, and a new route there
        # measured slower (it may take the other side of an obstacle)
        sc = router.scenario
        prev = p if self._previous is None or self._previous.shape != p.shape else self._previous
        still = np.linalg.norm(p - prev, axis=1) <= STILL_STEPS * np.asarray(sc.robot_speeds, dtype=float) * sc.dt
        # and only while no robot is in reach: a robot held by its neighbours (a head-on jam in a door
        # one robot wide hides every waypoint) is the deadlock rules' case, a new route does not help
        cand = np.flatnonzero(hidden & past & still)
        if len(cand):
            reach = 2 * sc.safety_radius + 2 * np.asarray(sc.robot_speeds, dtype=float)[cand] * sc.dt
            d = np.linalg.norm(p[cand, None] - p[None], axis=2)
            d[np.arange(len(cand)), cand] = np.inf
            still[cand[d.min(axis=1) <= reach]] = False
        # and once per stretch of progress: again only after it came 2 r_s closer to its goal than
        # where it was last re-routed so (each re-route restarts the stall count, so robots
        # re-routed in turn on both sides of a door they jam in never reached the deadlock rules)
        goal = router._wp[np.arange(len(p)), router._last]
        if self._past_gap is None or self._past_gap.shape != (len(p),):
            self._past_gap = np.full(len(p), np.inf)
        gap = np.linalg.norm(p - goal, axis=1)
        still &= gap < self._past_gap - 2 * sc.safety_radius
        hidden &= ~past | still
        self._previous = p.copy()
        self.hidden_steps = np.where(hidden, self.hidden_steps + 1, 0)
        due = np.flatnonzero(self.hidden_steps >= self.patience)
        if not len(due):
            return due
        goals = router._wp[due, router._last[due]]
        try:
            router.replan(due, p, goals)
        except NoRouteError:  # one by one: a robot with no route from where it is keeps its route
            ok = np.zeros(len(due), dtype=bool)
            for k in range(len(due)):
                try:
                    router.replan(due[k : k + 1], p, goals[k : k + 1])
                    ok[k] = True
                except NoRouteError:
                    pass
            self.hidden_steps[due] = 0
            due = due[ok]
        self.hidden_steps[due] = 0
        self._past_gap[due[past[due]]] = gap[due[past[due]]]
        self.reroutes += len(due)
        return due
