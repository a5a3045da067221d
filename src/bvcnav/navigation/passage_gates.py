"""Two checks the one-lane passage rule needs: open gates, and which robots keep their route leg.

Open gates
----------
:func:`bvcnav.navigation.passages.find_passages` measures the gap between
every *pair* of obstacles; a third obstacle standing in that gap closes it
(a door post between the wall above and the wall below the door, a block
between two others that touch it). Such a "passage" is no passage: its gate
crosses an obstacle, and robots admitted to it get a direction token that has
nothing to do with the real door beside it (two robots admitted to the door
and to the false gate through its post, from opposite sides, meet head on in
the door, both holding on purpose). :func:`open_passages` keeps the passages
whose gate (the segment between the two closest points) crosses no
obstacle's interior.

Route hold
----------
The passage rule (:mod:`bvcnav.navigation.passages`) sends a robot it has
admitted to a *staging point* on the passage axis before the mouth; while that
point is hidden behind an obstacle (a route that reaches the passage round a
corner) the robot follows its route instead (``PassageRule.targets``). The
router keeps the leg of every holding robot (``Router.update(hold=...)``), so
the waypoint a staging robot is heading for never advances: a robot admitted
before it turned the corner (the approach test measures distance along the
crossing direction only, so a robot beside the passage, a wall's length away
along the route, is already near) reaches that waypoint and aims at it for
ever, holding on purpose and never flagged stuck.

:func:`route_hold` is the hold the router should apply: waiting robots (parked
for the token) and staging robots that see their staging point keep their leg;
staging robots that do not see it move on along their route like any robot,
until the point comes into sight. Only targets change, so safety (Zhou et al.
2017, Lemma 1) is untouched.
"""

from __future__ import annotations

import numpy as np

__all__ = ["open_passages", "route_hold"]


def open_passages(passages, ws) -> list:
    """The passages whose gate crosses no obstacle's interior.

    Parameters
    ----------
    passages : list of Passage
    ws : Workspace
        Its obstacles (as given, not grown).

    Returns
    -------
    list of Passage
        ``passages`` in order, less the closed ones.
    """
    from ..geometry.convex import segments_clear
    from .routing import inflated_obstacles

    passages = list(passages)
    if not passages or not len(ws.obstacles):
        return passages
    A, b = inflated_obstacles(ws, -ws.margin)  # the obstacles themselves
    a0 = np.array([p.a for p in passages], dtype=float)
    a1 = np.array([p.b for p in passages], dtype=float)
    # a gate ends on the boundaries of its two obstacles: touching them is not crossing
    keep = segments_clear(a0, a1, A, b)
    return [p for p, ok in zip(passages, keep) if ok]


def route_hold(rule) -> np.ndarray:
    """(N,) bool: robots whose route leg the router keeps this step.

    Parameters
    ----------
    rule : PassageRule
        The navigator's one-lane passage rule after its last update.

    Returns
    -------
    (N,) bool array (new)
        ``rule.holding`` less the staging robots whose staging point is out of sight.
    """
    return np.asarray(rule.holding, dtype=bool) & ~(rule.staging & ~rule.staging_in_sight)
