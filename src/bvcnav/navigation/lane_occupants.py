"""Robots inside a one-lane aisle without its token: no one enters against them.

A robot can stand inside a slot lane (:mod:`.goal_slots`) holding no token of
it: a right-hand detour or a make-way step pushed it in from a crowded
junction at the mouth, or it drives through on the token of an overlapping
passage. The passage rule then admits no new robot while the other side
waits, but a robot admitted *before* the occupant came in still drives in
and meets it head on in a lane one robot wide; neither can pass, both stand
for ever (held by ``detour``). Traced on a warehouse grid map at
``r_s = 0.35`` (cells 1 m): a robot detoured 3 m into an aisle from the
junction at its east mouth and turned back east, while a robot admitted
westwards at the same junction came in after it.

:func:`against_occupants` gives, per direction of travel, whether an occupant
more than a robot diameter inside the passage (``|s| <= half_length - 2 r_s``,
so only in aisles deeper than ``4 r_s``: nearer a mouth it is partly out and
the resident and detour rules free it) heads the other way (the sign of its
next waypoint along the axis), not counting robots driving through on the
token of an overlapping passage whose lane they are in. While one does, the
rule admits no robot of that direction and takes back the admission of those
still outside the lane: they wait in their parking slots again until the
occupant is out. Only targets change (parking slots and tokens), so every step stays in the
robot's buffered Voronoi cell (Zhou et al. 2017, Lemma 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["next_waypoints", "against_occupants"]


def next_waypoints(wp: np.ndarray, leg: np.ndarray) -> np.ndarray:
    """(N, 2) the waypoint each robot aims at, m.

    Parameters
    ----------
    wp : (N, m, 2) array, m
        Padded waypoint tables.
    leg : (N,) int array
        Index of the waypoint each robot aims at.
    """
    wp = np.asarray(wp, dtype=float)
    k = np.minimum(np.asarray(leg, dtype=np.int64), wp.shape[1] - 1)
    return wp[np.arange(wp.shape[0]), k]


def against_occupants(s: np.ndarray, heading: np.ndarray, occupant: np.ndarray, depth: float) -> np.ndarray:
    """(2,) bool for directions of travel +1, -1: an occupant inside the passage heads the other way.

    Parameters
    ----------
    s : (N,) array, m
        Offsets along the passage's crossing direction ``u`` from its gate centre.
    heading : (N,) array
        Sign along ``u`` of each robot's way to its next waypoint (:func:`next_waypoints`).
    occupant : (N,) bool array
        Robots in the lane holding no token of the passage, not waiting for it and not living there.
    depth : float, m
        Occupants count within ``|s| <= depth`` (the rule uses ``half_length - 2 r_s``: more than a robot
        diameter inside both mouths).

    Returns
    -------
    (2,) bool array
        ``[any occupant heads -1, any occupant heads +1]``: entering in direction ``+1`` (index 0) meets
        an occupant heading ``-1``, and the other way round.
    """
    inside = np.asarray(occupant, dtype=bool) & (np.abs(np.asarray(s, dtype=float)) <= depth)
    h = np.asarray(heading)[inside]
    return np.array([(h < 0).any(), (h > 0).any()], dtype=bool)
