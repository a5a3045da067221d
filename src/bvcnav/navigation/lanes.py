"""Keep-right lanes: route waypoints moved to the right of the direction of travel.

Opposing flows through one corridor meet head-on on its centre line (the
roadmap's shortest legs). Moving each interior waypoint ``w_k`` by ``l`` to
the right of the travel direction there (the bisector ``t`` of the incoming
and outgoing leg directions; right normal ``(t_y, -t_x)``) gives each
direction its own lane, and a crossing whose flows all keep right turns into
a counter-clockwise roundabout around its centre (right-hand traffic). A
waypoint is moved only where both legs at it stay clear of the obstacles
(grown by the margin plus half the roadmap clearance, the roadmap's own test)
and inside the leg regions; else ``l / 2``, else it stays. Targets only, so
safety is untouched.
"""

from __future__ import annotations

import numpy as np

from ..geometry.convex import segments_clear

__all__ = ["keep_right"]


def keep_right(route: np.ndarray, start: np.ndarray, lane: float, roadmap) -> np.ndarray:
    """A route with its interior waypoints moved ``lane`` to the right where the legs stay clear.

    Parameters
    ----------
    route : (m, 2) array, m
        Waypoints; the last is the goal (never moved).
    start : (2,) array, m
    lane : float, m
    roadmap : Roadmap
        Gives the obstacle test (``block_A``, ``block_b``) and the workspace.

    Returns
    -------
    (m, 2) array, m (a new array)
    """
    pts = np.vstack([np.asarray(start, dtype=float)[None], np.array(route, dtype=float)])
    ws = roadmap.ws
    for k in range(1, len(pts) - 1):
        d_in, d_out = pts[k] - pts[k - 1], pts[k + 1] - pts[k]
        t = d_in / max(np.hypot(*d_in), 1e-12) + d_out / max(np.hypot(*d_out), 1e-12)
        nt = np.hypot(*t)
        if nt < 1e-9:
            continue
        right = np.array([t[1], -t[0]]) / nt
        for f in (1.0, 0.5):
            q = pts[k] + f * lane * right
            a = np.array([pts[k - 1], q])
            b = np.array([q, pts[k + 1]])
            inside = ws.in_regions(np.array([q])).any()
            if inside and segments_clear(a, b, roadmap.block_A, roadmap.block_b).all():
                pts[k] = q
                break
    return pts[1:]
