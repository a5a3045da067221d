"""Goals inside one-lane passages: who uses the lane, and who leaves it for a mover.

A one-lane passage (:mod:`bvcnav.navigation.passages`) is one robot wide:
its eroded width ``w - 2 r_s`` is below ``4 r_s``, so two buffered Voronoi
cells side by side in it are degenerate (the bisector of two robots
``2 r_s`` apart across the lane leaves each a segment along the axis: the one
may move only along its wall, the other only along the other wall) and
neither can pass the other. The direction token keeps robots of opposite
directions apart, but it only sees robots whose remaining route *crosses*
the gate. On a grid map (cells of one metre, a free cell between two blocked
ones is a slot) a goal at the centre of a slot lies *on* the gate, so the
robot heading for it crosses nothing, drives in without the token and ends
up abreast of a robot admitted the other way: frozen for ever.

This module supplies three tests, in the passage's frame (``s`` along the
crossing direction ``u`` from the gate's centre, ``l`` across it along ``n``,
half depth ``h``, free width ``w``):

* **goal inside** (:func:`goal_inside`): the route ends in the lane's box,
  ``|s_g| <= h + reach`` (``reach`` = ``r_s`` by default) and ``|l_g| <= w / 2``. Such a robot uses the passage
  until it is parked at its goal: it requests it, waits for the token and is
  admitted like a robot passing through.
* **in the lane** (:func:`in_lane`): a robot centre in the same box; a
  non-admitted robot there that does not use the passage (one leaving a slot
  it started in) occupies it: no robot is admitted meanwhile.
* **make way along the axis** (:func:`lane_evictions`): a robot parked in the
  lane with a *mover* behind it (a robot within the request box that uses the
  passage and does not wait for it, coming from ``s_i`` in direction
  ``d_i = -sign(s_i)`` with ``d_i (s_j - s_i) > 0``) leaves the lane ahead of
  the mover: it becomes a waiter of direction ``-d_i`` and parks in the far
  side's slot (out of the exit strip). It is not admitted back
  (:func:`still_behind`) while any robot of the other direction that uses the
  passage is behind it; then it returns like any waiter.

Only targets change (parking slots, the token), so safety (Zhou et al. 2017,
Lemma 1) is untouched.
"""

from __future__ import annotations

import numpy as np

__all__ = ["goal_inside", "in_lane", "lane_evictions", "still_behind"]


def in_lane(s: np.ndarray, lat: np.ndarray, half_length, width, reach: float) -> np.ndarray:
    """(K,) bool: points within ``half_length + reach`` of the gate along ``u`` and ``width / 2`` across.

    Parameters
    ----------
    s, lat : (K,) arrays, m
        Signed offsets along the crossing direction and along the gate.
    half_length, width : float or (K,) array, m
        Half depth and free width of the passage (of each row's passage).
    reach : float, m
        How far the lane reaches beyond each mouth (``r_s``).
    """
    return (np.abs(s) <= half_length + reach) & (np.abs(lat) <= 0.5 * width)


def goal_inside(goal: np.ndarray, center: np.ndarray, u: np.ndarray, n: np.ndarray, hl, w, reach: float) -> np.ndarray:
    """(K,) bool: route ends ``goal (K, 2)`` inside the lanes of passages ``(K,)`` (one passage per row).

    Parameters
    ----------
    goal : (K, 2) array, m
    center, u, n : (K, 2) arrays
        Gate centres (m), crossing and gate directions (unit) of each row's passage.
    hl, w : (K,) arrays, m
        Half depths and free widths.
    reach : float, m
        How far a lane reaches beyond each mouth (``r_s``).
    """
    rel = np.asarray(goal, dtype=float) - center
    s = np.einsum("kj,kj->k", rel, u)
    lat = np.einsum("kj,kj->k", rel, n)
    return in_lane(s, lat, np.asarray(hl), np.asarray(w), reach)


def _direction(s: np.ndarray) -> np.ndarray:
    """(K,) +1 / -1: the direction of a robot at ``s`` crossing the gate (``-sign(s)``, -1 at 0, as
    :meth:`.passages.PassageRule.update`)."""
    return np.where(s < 0, 1, -1)


def lane_evictions(s: np.ndarray, parked_in: np.ndarray, movers: np.ndarray, abreast: float = 0.0) -> np.ndarray:
    """(N,) int direction each parked robot leaves its lane in (0: stays).

    Parameters
    ----------
    s : (N,) array, m
        Signed offsets along the crossing direction.
    parked_in : (N,) bool array
        Robots parked at their goals inside the lane (:func:`in_lane`).
    movers : (N,) bool array
        Robots that must pass through the lane (use it, near, not waiting for it).
    abreast : float, m
        A mover less than this ahead of ``j`` along the axis is abreast of it and counts as behind (two
        robots side by side in a one-lane passage: neither can pass, both can move along the axis).

    Returns
    -------
    (N,) int array
        ``-d_i`` of the nearest mover ``i`` behind robot ``j`` (``d_i (s_j - s_i) > -abreast``): ``j`` leaves
        on the far side of the mover, as a robot of the opposite direction would arrive there.
    """
    out = np.zeros(len(s), dtype=np.int64)
    j, i = np.flatnonzero(parked_in & ~movers), np.flatnonzero(movers)
    if not len(j) or not len(i):
        return out
    di = _direction(s[i])
    gap = di[None, :] * (s[j][:, None] - s[i][None, :]) + abreast  # (J, M) > 0: j lies ahead of mover i
    gap = np.where(gap > 0, gap, np.inf)
    best = np.argmin(gap, axis=1)
    hit = np.isfinite(gap[np.arange(len(j)), best])
    out[j[hit]] = -di[best[hit]]
    return out


def still_behind(s: np.ndarray, direction: np.ndarray, evicted: np.ndarray, users: np.ndarray) -> np.ndarray:
    """(N,) bool: evicted robots with a user of the opposite direction still behind them.

    Parameters
    ----------
    s : (N,) array, m
    direction : (N,) int array
        Each evicted robot's direction (the way back into the lane).
    evicted : (N,) bool array
    users : (N,) bool array
        Robots near the passage whose route crosses it (not the evicted ones).
    """
    out = np.zeros(len(s), dtype=bool)
    j, i = np.flatnonzero(evicted), np.flatnonzero(users & ~evicted)
    if not len(j) or not len(i):
        return out
    di = _direction(s[i])
    behind = (di[None, :] == -direction[j][:, None]) & (di[None, :] * (s[j][:, None] - s[i][None, :]) > 0)
    out[j] = behind.any(axis=1)
    return out
