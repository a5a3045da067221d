"""Passage requests in route order: a robot requests the passage its route meets first.

A robot's request box (:class:`bvcnav.navigation.passages.PassageRule`,
``approach`` along a passage's axis, twice that across) can hold several
one-lane passages whose gates its remaining route crosses. On a warehouse
map a robot at the west mouth of a one-cell aisle is also within the box of
the cross-aisle gap just beyond the aisle's east mouth; passages are visited
in index order, so it may be admitted to the gap first and, holding that
token, never request the aisle: it drives into the aisle without the aisle's
token and meets a robot admitted the other way head on (both held by
``detour`` for the rest of the run).

:func:`first_requests` gives, per robot, the passage among those it would
request whose gate its route crosses first (the smallest ``k + t``: segment
``k`` of the remaining route, fraction ``t`` along it); the rule lets a robot
request only that one (it reaches the others through it). Targets only
(parking slots and tokens), so safety (Zhou et al. 2017, Lemma 1) is
untouched.
"""

from __future__ import annotations

import numpy as np

__all__ = ["crossing_keys", "first_requests"]


def crossing_keys(start: np.ndarray, end: np.ndarray, live: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(V, R) float: where each route first crosses each gate, ``k + t`` (inf: it does not).

    Parameters
    ----------
    start, end : (R, m, 2) arrays, m
        Start and end of each robot's route segments.
    live : (R, m) bool array
        Segments still ahead.
    a, b : (V, 2) arrays, m
        Gate ends.

    Returns
    -------
    (V, R) array
        ``k + t`` of the first live segment ``k`` crossing the gate segment, ``t`` in [0, 1] the
        fraction along it.
    """
    p0, d = start[None], (end - start)[None]  # (1, R, m, 2)
    g = (b - a)[:, None, None, :]  # (V, 1, 1, 2)
    w = a[:, None, None, :] - p0  # (V, R, m, 2)

    def cross(x, y):
        return x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]

    den = cross(d, g)  # (V, R, m)
    ok = np.abs(den) > 1e-12
    safe = np.where(ok, den, 1.0)
    t = cross(w, g) / safe  # along the route segment
    v = cross(w, d) / safe  # along the gate
    hit = ok & (t >= 0) & (t <= 1) & (v >= 0) & (v <= 1) & live[None]
    k = np.arange(start.shape[1])[None, None, :]
    return np.where(hit, k + t, np.inf).min(axis=2)


def first_requests(keys: np.ndarray, near: np.ndarray, visit: np.ndarray) -> np.ndarray:
    """(R,) int: the passage each robot requests first, -1 where it is near none.

    Parameters
    ----------
    keys : (V, R) array
        :func:`crossing_keys` (a goal inside a lane without a crossing: the route's end, ``m``).
    near : (V, R) bool array
        Whether each robot would request each visited passage (in its box, using it).
    visit : (V,) int array
        Passage indices.

    Returns
    -------
    (R,) int array
        ``visit[argmin keys]`` over the passages the robot is near.
    """
    k = np.where(near, keys, np.inf)
    best = np.argmin(k, axis=0) if len(k) else np.zeros(k.shape[1], dtype=np.int64)
    return np.where(near.any(axis=0), np.asarray(visit)[best] if len(k) else -1, -1).astype(np.int64)
