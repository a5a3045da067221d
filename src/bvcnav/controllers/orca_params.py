"""ORCA's parameters and walls in the scenario's own units (for :class:`ORCAController`).

RVO2 takes metres and seconds; bvcnav's scenes are stated in units of the
safety radius ``r_s`` and the step ``v_max dt``. Two things follow.

Scale. ORCA's defaults here are ``neighbor_dist = 15 r_s``, ``time_horizon =
10 r_s / v_max`` and ``time_horizon_obst = 5 r_s / v_max`` (RVO2's own 3 m,
2 s and 1 s at bvcnav's default ``r_s = 0.2 m``, ``v_max = 1 m/s``). Fixed
seconds are wrong at other speeds: at ``v_max dt = 10 r_s`` a 2 s horizon
spans ten steps of 2 m, ORCA's reciprocal half-planes then slow every agent
near its goal and a crowd never settles. The horizons are at least one step
``dt`` (van den Berg et al. 2011, Sec. 5: ``tau`` is the time over which
collisions are avoided; less than the step is meaningless), and the
neighbour range covers every pair that can meet within one step,
``2 v_max dt + 2 r_s``.

Walls. RVO2 keeps an agent's *disc* out of its obstacles. In an ``erode =
true`` scene that is bvcnav's rule too (the free space eroded by ``r_s``).
With ``erode = false`` only the robot's *centre* must stay in the free space
(Guo & Zuo's centres-only workspace), and a goal may lie on a wall: RVO2's
walls must then sit ``r_s`` beyond bvcnav's. :func:`wall_rings` dilates the
free space by the radius with mitred corners (an exact offset of every
edge, so eroding it again by the disc gives the free space back, up to the
rounding of its reflex corners, which the shield's cells cut).
"""

from __future__ import annotations

import numpy as np

__all__ = ["orca_defaults", "wall_rings"]

#: Defaults in units of ``r_s`` (distance) and ``r_s / v_max`` (times).
NEIGHBOR_DIST_RS = 15.0
TIME_HORIZON_RS = 10.0
TIME_HORIZON_OBST_RS = 5.0


def orca_defaults(safety_radius: float, max_speed: float, dt: float) -> dict[str, float]:
    """ORCA's ``neighbor_dist`` (m), ``time_horizon`` and ``time_horizon_obst`` (s) for a scene.

    Parameters
    ----------
    safety_radius : float, m
        ``r_s`` (> 0).
    max_speed : float, m/s
        ``v_max`` (> 0).
    dt : float, s

    Returns
    -------
    dict
        ``neighbor_dist = max(15 r_s, 2 v_max dt + 2 r_s)``,
        ``time_horizon = max(10 r_s / v_max, dt)``,
        ``time_horizon_obst = max(5 r_s / v_max, dt)``.

    Examples
    --------
    >>> orca_defaults(0.2, 1.0, 0.2)  # RVO2's 3 m, 2 s, 1 s at bvcnav's default scale
    {'neighbor_dist': 3.0, 'time_horizon': 2.0, 'time_horizon_obst': 1.0}
    """
    rs, v, dt = float(safety_radius), float(max_speed), float(dt)
    return {
        "neighbor_dist": max(NEIGHBOR_DIST_RS * rs, 2 * v * dt + 2 * rs),
        "time_horizon": max(TIME_HORIZON_RS * rs / v, dt),
        "time_horizon_obst": max(TIME_HORIZON_OBST_RS * rs / v, dt),
    }


def wall_rings(sc, radius: float) -> list[np.ndarray]:
    """RVO2 obstacle rings of a centres-only (``erode = false``) scene, moved ``radius`` outward.

    Parameters
    ----------
    sc : Scenario
        With ``workspace``, ``regions`` and / or ``obstacles`` (convex pieces).
    radius : float, m
        The agents' radius (the smallest one of a mixed fleet: larger agents keep part of it).

    Returns
    -------
    list of (K, 2) float arrays, m
        In RVO2's orientation: the free space's outer rings clockwise (bounding
        obstacles), its holes counter-clockwise (solid obstacles). In the open
        plane (no workspace, no regions) only the holes.
    """
    from shapely.geometry import Polygon, box
    from shapely.geometry.polygon import orient
    from shapely.ops import unary_union

    obstacles = [Polygon(np.asarray(o, dtype=float)) for o in (getattr(sc, "obstacles", None) or ())]
    if sc.regions is not None:
        room = unary_union([Polygon(np.asarray(r, dtype=float)) for r in sc.regions])
    elif sc.workspace is not None:
        room = Polygon(np.asarray(sc.workspace, dtype=float))
    else:  # open plane: a box well beyond every obstacle, whose ring is then dropped
        pts = np.vstack([np.asarray(o.exterior.coords) for o in obstacles])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = float((hi - lo).max()) + 4 * radius + 1.0
        room = box(lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad)
    free = room.difference(unary_union(obstacles)) if obstacles else room
    grown = free.buffer(radius, join_style="mitre", mitre_limit=10.0) if radius > 0 else free
    rings: list[np.ndarray] = []
    for part in getattr(grown, "geoms", [grown]):
        part = orient(part, 1.0)  # exterior counter-clockwise, holes clockwise
        if sc.regions is not None or sc.workspace is not None:
            rings.append(np.asarray(part.exterior.coords)[:-1][::-1])
        rings += [np.asarray(h.coords)[:-1][::-1] for h in part.interiors]
    return rings
