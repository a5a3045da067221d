"""Carrot targets in open crowds: robots clear of every neighbour aim a few steps ahead.

The geometric BVC step goes to the point of the buffered Voronoi cell closest
to the target (Zhou et al. 2017, Algorithm 1). With the goal metres away and
a neighbour's edge between, that point is the projection of the goal on the
edge, far along it: the robot slides along the bisector of a neighbour
2-3 m away at full speed, 30-50 degrees off its line, long before the two
could meet (CrowdNav's ``square_crossing``: 5 humans, one 9.6 m trip walked
as 11.8 m with nobody within 2.4 m). A carrot ``k`` steps ahead on the line
to the target lies inside the cell until that edge is within ``k`` steps, so
the robot keeps its line and turns late, as velocity obstacles with a finite
time horizon do (van den Berg, Lin & Manocha 2008).

Where the robot is about to meet a neighbour the slide is useful: it is the
turn that avoids it (and, in contact, what keeps the robot moving: a carrot
projected on an edge it touches is a short step, and two robots pressing on
each other then stand until the stall rule flags them). So the carrot is
taken only where the straight motion is free: no conflict with any
neighbour within ``H`` steps, a conflict being a predicted distance
below ``c = 2 r_s + g v dt`` with the neighbour moving on at its last step
(velocity obstacle of Fiorini & Shiller 1998, truncated at ``H``).

Notation: ``p_i`` position, ``t_i`` target, ``L_i = |t_i - p_i|``, ``s_i =
min(1, v dt / L_i) (t_i - p_i)`` the straight step, ``w_j`` neighbour ``j``'s
last step, ``k v dt`` the carrot length (m). The carrot of robot ``i`` is ``p_i
+ min(1, k v dt / L_i) (t_i - p_i)`` when ``|p_j - p_i + t (w_j - s_i)| >= c``
for all ``t in [0, H]`` and its neighbours ``j``, else ``t_i``. Only targets
change, so the controller still moves every robot inside its buffered Voronoi
cell (Zhou et al. 2017, Theorem 1).

With ``H = 0`` (the default of ``DeadlockOptions.open_carrot_horizon_steps``)
the test is contact only: a robot keeps its far target while a neighbour is
closer than ``c`` and the two are closing. Longer horizons keep the slide as an
early turn for more robots; measured on CrowdNav's square crossings and
``scenarios.random(100)`` they gained less (docs/liveness_square.md).
"""

from __future__ import annotations

import numpy as np

from ..validation import as_points
from .contact_kernels import carrot_steps, max_norm, parked_conflicts, pull_carrots, straight_conflicts

__all__ = ["open_carrot_targets", "straight_conflict_free"]


def straight_conflict_free(
    positions, steps, velocities, clearance: float, horizon: float, rows=None, parked=None, parked_horizon: float = 0.0
) -> np.ndarray:
    """Whether each robot's straight motion meets no other robot within ``horizon`` steps.

    Parameters
    ----------
    positions : (N, 2) array-like, m
    steps : (N, 2) array-like, m per step
        The robot's own next step ``s_i``.
    velocities : (N, 2) array-like, m per step
        Every robot's last step ``w_j`` (neighbours are predicted to move on at it).
    clearance : float, m
        Centre distance below which two robots conflict.
    horizon : float, steps
    rows : (N,) bool array-like, optional
        Only these robots are tested (default: all).
    parked : (N,) bool array-like, optional
        Robots parked at their goals: conflicts with them are looked for over
        ``max(horizon, parked_horizon)`` steps (default: none parked).
    parked_horizon : float, steps
        (A second neighbour search, tested robots against parked ones, so the long horizon does not
        widen the search among moving robots.)

    Returns
    -------
    (M,) bool new array for the M robots tested; True when ``|p_j - p_i + t (w_j - s_i)| >=
    clearance`` for every ``t in [0, horizon]`` and every other robot ``j`` (already closer: only
    if the two are closing, :func:`bvcnav.navigation.flow.first_conflict_times`).
    """
    p = as_points(positions, "positions")
    s = as_points(steps, "steps", len(p))
    w = as_points(velocities, "velocities", len(p))
    n = len(p)
    test = np.ones(n, dtype=bool) if rows is None else np.asarray(rows, dtype=bool).reshape(-1)
    if n < 2 or not test.any():
        return np.ones(int(test.sum()), dtype=bool)
    still = np.zeros(n, dtype=bool) if parked is None else np.asarray(parked, dtype=bool).reshape(-1)
    step_max = float(np.hypot(s[:, 0], s[:, 1])[test].max())
    return ~_conflicts(p, s, w, test, still, float(clearance), float(horizon), float(parked_horizon), step_max)[test]


def _conflicts(p, s, w, test, still, c: float, h: float, far: float, step_max: float) -> np.ndarray:
    """(N,) robots ``test`` whose straight motion conflicts (:func:`straight_conflict_free`); ``step_max``: max s_i."""
    # only pairs that can come within the clearance in the horizon: |d| < c + H (|s_i| + |w_j|)
    speed = step_max + float(max_norm(w, np.arange(len(w))))
    conflict = straight_conflicts(p, s, w, np.ascontiguousarray(test), c + h * speed, c, h)
    if far > h and still.any():  # parked neighbours over the longer horizon: tested robots x parked ones
        free = test & ~conflict
        if free.any():
            parked = np.flatnonzero(still)
            # |p_j + t w_j - p_i - t s_i| < c for some t in [0, T] puts p_j within c + T/2 |s_i| + T |w_j|
            # of the midpoint p_i + T/2 s_i of the robot's straight path
            reach = c + 0.5 * far * step_max + far * float(max_norm(w, parked))
            conflict |= parked_conflicts(p, s, w, free, parked, 0.5 * far, reach, c, far)
    return conflict


def open_carrot_targets(
    positions,
    targets,
    rows,
    velocities,
    reach: float,
    clearance: float,
    horizon: float,
    step: float,
    parked=None,
    parked_horizon: float = 0.0,
) -> np.ndarray:
    """``targets`` of the robots ``rows`` whose straight motion is free pulled to at most ``reach`` ahead.

    Parameters
    ----------
    positions, targets : (N, 2) array-likes, m
    rows : (N,) bool array-like
        Robots heading for their (possibly offset) nominal target (no detour, waypoint or parking).
    velocities : (N, 2) array-like, m per step
        Last step of every robot.
    reach : float, m
        Carrot length ``k v dt`` (> 0).
    clearance : float, m
        Conflict distance ``2 r_s + g v dt``.
    horizon : float, steps
        Look-ahead ``H`` of the conflict test.
    step : float, m
        One step ``v dt``.
    parked : (N,) bool array-like, optional
        Robots parked at their goals (looked for over ``parked_horizon`` steps).
    parked_horizon : float, steps

    Returns
    -------
    (N, 2) new array, m
    """
    p = as_points(positions, "positions")
    t = np.array(as_points(targets, "targets", len(p)), dtype=float)
    sel = np.asarray(rows, dtype=bool).reshape(-1)
    if len(sel) != len(p):
        raise ValueError(f"rows: expected {len(p)} flags, got {len(sel)}")
    n = len(p)
    s = np.empty((n, 2))
    cand = np.empty(n, dtype=bool)
    count, step_max = carrot_steps(p, t, np.ascontiguousarray(sel), float(reach), float(step), s, cand)
    if count == 0:
        return t
    w = as_points(velocities, "velocities", n)
    if n < 2:
        pull = cand
    else:
        still = np.zeros(n, dtype=bool) if parked is None else np.asarray(parked, dtype=bool).reshape(-1)
        conflict = _conflicts(p, s, w, cand, still, float(clearance), float(horizon), float(parked_horizon), step_max)
        pull = cand & ~conflict
    pull_carrots(p, t, pull, float(reach))
    return t
