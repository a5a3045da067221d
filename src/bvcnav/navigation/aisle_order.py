"""Several goals in one one-lane aisle: fill it from the far end.

A one-lane passage (:mod:`bvcnav.navigation.passages`) is one robot wide, so
robots in it keep their order along its axis. With two goals in one lane (a
warehouse aisle one grid cell wide) only one order of arrival is stable: seen
from the mouth a robot enters, the robot with the deeper goal must be in first;
a robot parked at a shallower goal blocks every robot bound deeper from that
mouth for ever (the resident rule of :mod:`.goal_slots` sends it out of the far
mouth, from where it blocks the deeper robot the other way round: ping-pong).

Notation, in the frame of one passage (centre ``c``, crossing direction ``u``,
half depth ``h``): ``s_i = (x_i - c) . u`` a robot's offset along the axis,
``g_i = (goal_i - c) . u`` its goal's, ``e_i`` (+1 / -1) the direction it enters
the lane in (from ``s < 0``: +1); the *depth* of a point seen from the mouth of
direction ``e`` is ``e s``. Goal holders are the robots whose goals lie in the
lane (:func:`.goal_slots.goal_inside`).

* **Deeper first** (:func:`deeper_first_holds`): a goal holder ``i`` outside the
  lane is not admitted while another goal holder ``j`` enters from the same
  mouth (``e_j = e_i``) with a deeper goal (``e_i g_j > e_i g_i``), is not at its
  goal and has not yet passed ``i``'s goal by ``clear`` (``e_i (s_j - g_i) <
  clear``, ``clear = 2 r_s``): ``i`` waits in its parking slot. The packing
  rule's inside-first order (:mod:`.packing`), per lane.
* **Out of the near mouth** (:func:`near_mouth_evictions`): a robot parked in
  the lane (a *resident*) in the way of a goal holder ``j`` that waits outside
  the mouth of direction ``e_j`` with a deeper goal (``e_j g_j > e_j g_i`` and
  ``e_j (s_i - g_j) < clear``) leaves the lane through ``j``'s mouth and waits
  on ``j``'s side; it comes back through that mouth after ``j``, so its goal is
  then the shallower one, and no robot of ``j``'s direction is admitted while
  it is still in the lane. A robot never evicts the robot that evicted it (a
  fixed tie-break: no counter-eviction).
* **Back out** (:func:`blocked_drivers`): a goal holder already driving into
  the lane with a parked robot ahead of it in its way (the order above was
  missed: it started there, or its route changed) backs out through the mouth
  it came in and waits there; the parked robot then leaves for it through
  that mouth (the rule above), and both come back deeper first. Goal holders
  outside the lane never evict a resident out of the *far* mouth (the
  resident rule of :mod:`.goal_slots` keeps that for robots passing through).

Both change targets only (parking slots and the token), so every step stays in
the robot's buffered Voronoi cell (Zhou et al. 2017, Lemma 1).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "route_entry_points", "entry_directions", "deeper_first_holds", "near_mouth_evictions", "blocked_drivers",
]  # fmt: skip


def route_entry_points(x: np.ndarray, wp: np.ndarray, leg: np.ndarray) -> np.ndarray:
    """(N, 2) the last point of each robot's remaining route before its goal, m.

    Parameters
    ----------
    x : (N, 2) array, m
        Positions.
    wp : (N, m, 2) array, m
        Padded waypoint tables (the goal repeated at the end).
    leg : (N,) int array
        Index of the waypoint each robot aims at.

    Returns
    -------
    (N, 2) array (new)
        The last waypoint that is not the goal, if still ahead of the robot; else the robot's position
        (it is on its last leg).
    """
    x = np.asarray(x, dtype=float)
    wp = np.asarray(wp, dtype=float)
    other = (wp != wp[:, -1:, :]).any(axis=2)  # (N, m) waypoints that are not the goal
    k = np.where(other.any(axis=1), wp.shape[1] - 1 - np.argmax(other[:, ::-1], axis=1), -1)
    ahead = k >= np.asarray(leg)
    out = x.copy()
    rows = np.flatnonzero(ahead)
    out[rows] = wp[rows, k[rows]]
    return out


def entry_directions(s: np.ndarray, s_entry: np.ndarray, s_goal: np.ndarray, half_length: float) -> np.ndarray:
    """(N,) int: the direction each robot enters (or moves along) the lane in, +1 / -1, 0 at its goal.

    Parameters
    ----------
    s, s_entry, s_goal : (N,) arrays, m
        Axis offsets of the robots, of their route entry points (:func:`route_entry_points`) and of
        their goals.
    half_length : float, m
        Half depth of the lane.

    Returns
    -------
    (N,) int array
        ``-sign(s_entry)`` (+1 at ``s_entry < 0``) where the entry point is beyond a mouth; inside the
        lane, the way to the goal ``sign(s_goal - s)``.
    """
    outside = np.abs(s_entry) > half_length
    return np.where(outside, np.where(s_entry < 0, 1, -1), np.sign(s_goal - s)).astype(np.int64)


def deeper_first_holds(
    s: np.ndarray, s_goal: np.ndarray, entry: np.ndarray, holders: np.ndarray, done: np.ndarray, clear: float
) -> np.ndarray:
    """(N,) bool: goal holders that must wait for a deeper goal holder entering from their mouth.

    Parameters
    ----------
    s, s_goal : (N,) arrays, m
        Axis offsets of the robots and of their goals.
    entry : (N,) int array
        Entry directions (:func:`entry_directions`).
    holders : (N,) bool array
        Robots whose goals lie in the lane.
    done : (N,) bool array
        Robots at their goals (they pass nothing any more).
    clear : float, m
        How far past a goal a robot must be not to be blocked by a robot parked there (``2 r_s``).

    Returns
    -------
    (N,) bool array
        Robot ``i`` is held while some holder ``j != i``, not done, has ``entry[j] == entry[i] != 0``,
        ``entry[i] s_goal[j] > entry[i] s_goal[i]`` and ``entry[i] (s[j] - s_goal[i]) < clear``.
    """
    out = np.zeros(len(s), dtype=bool)
    i = np.flatnonzero(holders & (entry != 0))
    j = np.flatnonzero(holders & ~done & (entry != 0))
    if len(i) < 1 or len(j) < 1:
        return out
    e = entry[i][:, None]
    wait = (
        (entry[j][None, :] == e)
        & (e * (s_goal[j][None, :] - s_goal[i][:, None]) > 0)
        & (e * (s[j][None, :] - s_goal[i][:, None]) < clear)
        & (i[:, None] != j[None, :])
    )
    out[i] = wait.any(axis=1)
    return out


def near_mouth_evictions(
    s: np.ndarray,
    s_goal: np.ndarray,
    entry: np.ndarray,
    residents: np.ndarray,
    arrivals: np.ndarray,
    clear: float,
    evicted_by: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Residents in the way of a deeper-goal arrival leave through the arrival's mouth.

    Parameters
    ----------
    s, s_goal : (N,) arrays, m
        Axis offsets of the robots and of their goals.
    entry : (N,) int array
        Entry directions; for ``arrivals`` the side they wait on.
    residents : (N,) bool array
        Robots parked in the lane their goal is in (they may leave).
    arrivals : (N,) bool array
        Goal holders outside the lane, at its mouth, not admitted.
    clear : float, m
        ``2 r_s``: a resident this far beyond an arrival's goal is out of its way.
    evicted_by : (N,) int array
        The robot that last evicted each robot (-1: none); a robot is never evicted by the robot it
        evicted (no counter-eviction).

    Returns
    -------
    leave : (N,) int array
        The direction each resident waits in after leaving (the arrival's, so it leaves through the
        arrival's mouth and comes back through it after the arrival); 0: stays.
    by : (N,) int array
        The arrival it leaves for, -1 none (the smallest index among several: a fixed order).
    """
    n = len(s)
    leave, by = np.zeros(n, dtype=np.int64), np.full(n, -1, dtype=np.int64)
    r, a = np.flatnonzero(residents), np.flatnonzero(arrivals & (entry != 0))
    if not len(r) or not len(a):
        return leave, by
    e = entry[a][None, :]
    hit = (
        (e * (s_goal[a][None, :] - s_goal[r][:, None]) > 0)
        & (e * (s[r][:, None] - s_goal[a][None, :]) < clear)
        & (evicted_by[a][None, :] != r[:, None])
        & (r[:, None] != a[None, :])
    )
    rows = np.flatnonzero(hit.any(axis=1))
    first = np.argmax(hit[rows], axis=1)  # arrivals are in increasing index: the smallest one
    leave[r[rows]] = entry[a[first]]
    by[r[rows]] = a[first]
    return leave, by


def blocked_drivers(
    s: np.ndarray, s_goal: np.ndarray, drivers: np.ndarray, parked: np.ndarray, clear: float
) -> np.ndarray:
    """(N,) int: the direction each blocked driver backs out to wait in (its own mouth's), 0: not blocked.

    Parameters
    ----------
    s, s_goal : (N,) arrays, m
        Axis offsets of the robots and of their goals.
    drivers : (N,) bool array
        Goal holders in the lane on their way to their goals (admitted).
    parked : (N,) bool array
        Robots parked in the lane (residents not driving).
    clear : float, m
        ``2 r_s``: a parked robot this far beyond a driver's goal is out of its way.

    Returns
    -------
    (N,) int array
        ``e_j = sign(s_goal[j] - s[j])`` for a driver ``j`` with a parked robot ``r`` ahead,
        ``e_j (s[r] - s[j]) > 0`` and ``e_j (s[r] - s_goal[j]) < clear``.
    """
    out = np.zeros(len(s), dtype=np.int64)
    j, r = np.flatnonzero(drivers), np.flatnonzero(parked)
    if not len(j) or not len(r):
        return out
    e = np.sign(s_goal[j] - s[j]).astype(np.int64)
    ahead = e[:, None] * (s[r][None, :] - s[j][:, None]) > 0
    way = e[:, None] * (s[r][None, :] - s_goal[j][:, None]) < clear
    hit = (ahead & way & (j[:, None] != r[None, :])).any(axis=1) & (e != 0)
    out[j[hit]] = e[hit]
    return out
