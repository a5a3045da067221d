"""Compiled per-robot passes of :class:`bvcnav.navigation.navigator.Navigator`'s step.

Each kernel replaces a run of whole-array numpy expressions (one temporary
per operation, a few microseconds of call overhead each at small ``N``) by one
loop with the same arithmetic per element: the results are bit-identical
(``tests/test_step_kernels.py`` keeps the array code as reference). NaN
propagates as in ``np.maximum`` / ``np.minimum``.

Notation: ``p`` positions, ``t`` nominal targets (m); ``v dt`` one step at
full speed (m).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "arrival_pass",
    "compact_rows",
    "flag_pass",
    "offset_inputs",
    "offset_rotate",
    "progress_pass",
    "select_targets",
    "stall_pass",
    "target_flags",
    "update_core_pass",
]


@njit(cache=True, inline="always")
def _np_max(a, b):
    """``np.maximum(a, b)`` of two floats (NaN wins)."""
    if a != a or b != b:
        return a + b
    return a if a >= b else b


@njit(cache=True, inline="always")
def _np_min(a, b):
    """``np.minimum(a, b)`` of two floats (NaN wins)."""
    if a != a or b != b:
        return a + b
    return a if a <= b else b


@njit(cache=True)
def offset_inputs(p, t, free, reached, contracting, clearance, step, horizon, goal_phase, center_radius):
    """Inputs of the right-offset rule for every robot (``Navigator._offset_targets``).

    Parameters
    ----------
    p, t : (N, 2) float arrays, m
    free, reached : (N,) bool arrays
    contracting : (N,) or (0,) bool array
        Members of contracting packings (empty: none).
    clearance, step : float, m
        Offset clearance and one step ``v dt``.
    horizon : float
        Look-ahead in steps.
    goal_phase : (N,) or (0,) bool array
        Phase of each robot when the scenario has a center region (empty: none).
    center_radius : float, m

    Returns
    -------
    rel : (N, 2) ``t - p``; steps : (N, 2) ``rel`` scaled to ``min(|rel|, v dt)``;
    active : (N,) bool; horizons : (N,) look-ahead in steps; n_active : int
    """
    n = p.shape[0]
    rel = np.empty((n, 2))
    steps = np.empty((n, 2))
    active = np.empty(n, dtype=np.bool_)
    horizons = np.empty(n)
    n_active = 0
    for i in range(n):
        rx = t[i, 0] - p[i, 0]
        ry = t[i, 1] - p[i, 1]
        rel[i, 0], rel[i, 1] = rx, ry
        d = np.hypot(rx, ry)
        a = free[i] and d > clearance and not reached[i]
        if len(contracting) and contracting[i]:
            a = False
        active[i] = a
        n_active += a
        f = _np_min(d, step) / (d if d > 0 else 1.0)
        steps[i, 0], steps[i, 1] = rx * f, ry * f
        left = d if len(goal_phase) == 0 or goal_phase[i] else d - center_radius
        horizons[i] = _np_min(horizon, _np_max(left, 0.0) / step)
    return rel, steps, active, horizons, n_active


@njit(cache=True)
def offset_rotate(p, t, rel, angle):
    """``t`` with robot ``i``'s target turned clockwise by ``angle[i]`` about ``p_i`` where ``angle > 0``.

    Returns (None if no angle is positive) a new (N, 2) array, m.
    """
    n = p.shape[0]
    turned = False
    for i in range(n):
        if angle[i] > 0:
            turned = True
            break
    if not turned:
        return None
    out = t.copy()
    for i in range(n):
        if angle[i] > 0:
            c, s = np.cos(angle[i]), np.sin(angle[i])
            r0, r1 = rel[i, 0], rel[i, 1]
            out[i, 0] = p[i, 0] + (c * r0 + s * r1)
            out[i, 1] = p[i, 1] + (-s * r0 + c * r1)
    return out


@njit(cache=True)
def progress_pass(after, before, left, best, tol, reached, holding, aside, step, last_progress, detour_left, attempts):
    """Progress bookkeeping of ``Navigator.update``.

    ``improved = left < best - tol``; the best distance and the step of the
    last progress move on where a robot improved, reached its goal or waits on
    purpose; ``attempts`` (modified in place) restarts where it progressed
    without a detour running.

    Returns
    -------
    best : (N,) new best distances, m; last_progress : (N,) int; moved : (N,) step lengths, m;
    velocity : (N, 2) ``after - before``, m per step
    """
    n = after.shape[0]
    new_best = np.empty(n)
    new_last = np.empty(n, dtype=np.int64)
    moved = np.empty(n)
    velocity = np.empty((n, 2))
    for i in range(n):
        improved = left[i] < best[i] - tol
        new_best[i] = left[i] if improved else best[i]
        progressed = improved or reached[i] or holding[i] or aside[i]
        new_last[i] = step if progressed else last_progress[i]
        if progressed and detour_left[i] == 0:
            attempts[i] = 0
        dx = after[i, 0] - before[i, 0]
        dy = after[i, 1] - before[i, 1]
        moved[i] = np.sqrt(dx * dx + dy * dy)
        velocity[i, 0], velocity[i, 1] = dx, dy
    return new_best, new_last, moved, velocity


@njit(cache=True)
def stall_pass(
    moved,
    step_lengths,
    fraction,
    reached,
    holding,
    aside,
    stall_count,
    detour_left,
    yield_left,
    waypoint,
    stall_steps,
    step,
    last_progress,
    window,
    was_flagged,
    ever_stuck,
):
    """Stall counters, detour / yield countdowns and flags of ``Navigator.update``.

    A robot stalls when it moved less than ``fraction`` of its step and is
    neither home, yielding, holding nor aside. ``waypoint`` (NaN where no
    detour or yield runs any more) and ``ever_stuck`` are modified in place.

    Returns
    -------
    stall_count, detour_left, yield_left : (N,) int, new arrays;
    flagged : (N,) bool (stuck or without progress); new_events : int (flagged now, not before)
    """
    n = moved.shape[0]
    new_stall = np.empty(n, dtype=np.int64)
    new_detour = np.empty(n, dtype=np.int64)
    new_yield = np.empty(n, dtype=np.int64)
    flagged = np.empty(n, dtype=np.bool_)
    events = 0
    for i in range(n):
        idle = holding[i] or aside[i]
        stalled = moved[i] < fraction * step_lengths[i] and not reached[i] and yield_left[i] == 0 and not idle
        new_stall[i] = stall_count[i] + 1 if stalled else 0
        new_detour[i] = max(detour_left[i] - 1, 0)
        new_yield[i] = max(yield_left[i] - 1, 0)
        if new_detour[i] == 0 and new_yield[i] == 0:
            waypoint[i, 0] = np.nan
            waypoint[i, 1] = np.nan
        f = new_stall[i] >= stall_steps or (step - last_progress[i] >= window and not (reached[i] or idle))
        flagged[i] = f
        if f and not was_flagged[i]:
            events += 1
        if f:
            ever_stuck[i] = True
    return new_stall, new_detour, new_yield, flagged, events


@njit(cache=True)
def compact_rows(keep, p, steps, velocity, active, horizons):
    """``(p, steps, velocity, active, horizons)[keep]`` for ``keep`` (N,) bool, in one pass."""
    m = 0
    for i in range(len(keep)):
        m += keep[i]
    p2, s2, v2 = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2))
    a2, h2 = np.empty(m, dtype=np.bool_), np.empty(m)
    k = 0
    for i in range(len(keep)):
        if keep[i]:
            p2[k, 0], p2[k, 1] = p[i, 0], p[i, 1]
            s2[k, 0], s2[k, 1] = steps[i, 0], steps[i, 1]
            v2[k, 0], v2[k, 1] = velocity[i, 0], velocity[i, 1]
            a2[k], h2[k] = active[i], horizons[i]
            k += 1
    return p2, s2, v2, a2, h2


@njit(cache=True)
def select_targets(base, first_rows, first, second_rows, second):
    """``np.where(second_rows, second, np.where(first_rows, first, base))`` row-wise for (N, 2) arrays (a new array)."""
    out = np.empty((base.shape[0], 2))
    for i in range(base.shape[0]):
        src = second if second_rows[i] else first if first_rows[i] else base
        out[i, 0], out[i, 1] = src[i, 0], src[i, 1]
    return out


@njit(cache=True)
def flag_pass(stall_count, stall_steps, step, last_progress, window, reached, holding, aside):
    """``stuck | no_progress`` of ``Navigator.flagged`` in one pass.

    ``stuck = stall_count >= stall_steps``; ``no_progress = (step -
    last_progress >= window) & ~(reached | holding | aside)``.

    Returns
    -------
    flagged : (N,) bool; count : int (robots flagged)
    """
    n = stall_count.shape[0]
    flagged = np.empty(n, dtype=np.bool_)
    count = 0
    for i in range(n):
        idle = reached[i] or holding[i] or aside[i]
        f = stall_count[i] >= stall_steps or (step - last_progress[i] >= window and not idle)
        flagged[i] = f
        count += f
    return flagged, count


@njit(cache=True)
def target_flags(detour_left, rotating, yield_left, step, last_progress, window, reached, holding, aside):
    """Which rule steers each robot this step (``Navigator._targets``), one pass.

    Returns
    -------
    detour : (N,) bool, detouring and rotating its target; yielding : (N,) bool;
    free : (N,) bool, none of detouring, yielding, without progress
    (``Navigator.no_progress``) or aside: the right offset may turn its target;
    special : int, robots detouring or yielding
    """
    n = detour_left.shape[0]
    detour = np.empty(n, dtype=np.bool_)
    yielding = np.empty(n, dtype=np.bool_)
    free = np.empty(n, dtype=np.bool_)
    special = 0
    for i in range(n):
        d = detour_left[i] > 0 and rotating[i]
        y = yield_left[i] > 0
        idle = reached[i] or holding[i] or aside[i]
        stale = step - last_progress[i] >= window and not idle
        detour[i] = d
        yielding[i] = y
        free[i] = not (d or y or detour_left[i] > 0 or stale or aside[i])
        special += d or y
    return detour, yielding, free, special


@njit(cache=True)
def arrival_pass(after, goals, tolerance, centre, radius, goal_phase):
    """Who is home and who enters the center region this step (``Navigator.update``), one pass.

    ``reached = |p_i - g_i| <= tolerance`` (``Navigator.reached``) and, with a
    center region (``radius >= 0``), ``switched = |p_i - c| <= radius & ~goal_phase``
    (``Navigator._in_center``), with the arithmetic of
    :func:`bvcnav.geometry.vectors.distances`.

    Parameters
    ----------
    after, goals : (N, 2) float64, m
    tolerance : float, m
    centre : (2,) float64, m
    radius : float, m (< 0: no center region; nobody switches)
    goal_phase : (N,) bool

    Returns
    -------
    reached : (N,) bool; switched : (N,) bool; n_switched : int
    """
    n = after.shape[0]
    reached = np.empty(n, dtype=np.bool_)
    switched = np.zeros(n, dtype=np.bool_)
    count = 0
    cx, cy = centre[0], centre[1]
    for i in range(n):
        dx = after[i, 0] - goals[i, 0]
        dy = after[i, 1] - goals[i, 1]
        reached[i] = np.sqrt(dx * dx + dy * dy) <= tolerance
        if radius >= 0.0 and not goal_phase[i]:
            ex = after[i, 0] - cx
            ey = after[i, 1] - cy
            s = np.sqrt(ex * ex + ey * ey) <= radius
            switched[i] = s
            count += s
    return reached, switched, count


@njit(cache=True)
def update_core_pass(
    after,
    before,
    goals,
    tolerance,
    centre,
    radius,
    goal_phase,
    stall_count,
    stall_steps,
    step,
    last_progress,
    window,
    reached,
    holding,
    aside,
    best,
    progress_tol,
    detour_left,
    attempts,
):
    """The start of ``Navigator.update`` for robots without routes, via points or roundabout paths, one pass.

    Per robot, in the order of the passes it replaces (each reads only the
    robot's own row, so one loop gives their results bit for bit):
    :func:`flag_pass` of the state before the step (``was_flagged``, with
    ``step`` and ``reached`` of before), :func:`arrival_pass` (goal phase
    switched in place, the best distance of a robot that switched reset to
    inf in place), the distance to the nominal target (the goal, or in phase 1
    the center region's centre: ``Navigator.nominal_targets``) and
    :func:`progress_pass` at step ``step + 1`` (``attempts`` in place).

    Parameters
    ----------
    after, before, goals : (N, 2) float64, m
    tolerance : float, m
    centre : (2,) float64, m
    radius : float, m (< 0: no center region)
    goal_phase : (N,) bool (modified)
    stall_count : (N,) int; stall_steps : int
    step : int, the step count before this step
    last_progress : (N,) int; window : int, steps
    reached, holding, aside : (N,) bool, before this step
    best : (N,) float, m (modified: inf where a robot switched phase)
    progress_tol : float, m
    detour_left : (N,) int
    attempts : (N,) int (modified)

    Returns
    -------
    was_flagged, reached : (N,) bool; n_switched : int; dist : (N,) distances to the
    nominal targets, m; best : (N,) m; last_progress : (N,) int; moved : (N,) m;
    velocity : (N, 2), m per step
    """
    n = after.shape[0]
    was_flagged = np.empty(n, dtype=np.bool_)
    new_reached = np.empty(n, dtype=np.bool_)
    dist = np.empty(n)
    new_best = np.empty(n)
    new_last = np.empty(n, dtype=np.int64)
    moved = np.empty(n)
    velocity = np.empty((n, 2))
    count = 0
    now = step + 1
    cx, cy = centre[0], centre[1]
    for i in range(n):
        idle = reached[i] or holding[i] or aside[i]
        was_flagged[i] = stall_count[i] >= stall_steps or (step - last_progress[i] >= window and not idle)
        dx = after[i, 0] - goals[i, 0]
        dy = after[i, 1] - goals[i, 1]
        to_goal = np.sqrt(dx * dx + dy * dy)
        home = to_goal <= tolerance
        new_reached[i] = home
        if radius >= 0.0 and not goal_phase[i]:
            ex = after[i, 0] - cx
            ey = after[i, 1] - cy
            to_centre = np.sqrt(ex * ex + ey * ey)
            if to_centre <= radius:
                goal_phase[i] = True
                best[i] = np.inf
                count += 1
            d = to_goal if goal_phase[i] else to_centre
        else:
            d = to_goal
        dist[i] = d
        improved = d < best[i] - progress_tol
        new_best[i] = d if improved else best[i]
        progressed = improved or home or holding[i] or aside[i]
        new_last[i] = now if progressed else last_progress[i]
        if progressed and detour_left[i] == 0:
            attempts[i] = 0
        mx = after[i, 0] - before[i, 0]
        my = after[i, 1] - before[i, 1]
        moved[i] = np.sqrt(mx * mx + my * my)
        velocity[i, 0], velocity[i, 1] = mx, my
    return was_flagged, new_reached, count, dist, new_best, new_last, moved, velocity
