"""Which workspace regions are corridors for the keep-right lane rule.

A convex region ``R`` with minimum width ``W`` (rotating calipers, see
:func:`bvcnav.navigation.corridor_lanes.corridor_axes`) and length ``L``
along the edge it is thinnest across is a *corridor* when

* ``min_width <= W <= max_width`` and ``L >= min_aspect * W`` (its shape), and
* its free cross-section at every position along its axis is the whole
  width ``W``: no obstacle ``O_j`` overlaps its interior,
  ``area(R ∩ O_j) = 0`` (up to slivers thinner than ``tol``).

The second condition is what makes a region one corridor *along its length*.
A workspace given as a box with obstacles has one base region, the box: a
wall with a door across it splits it into two rooms, and a keep-right lane
``W / 4`` right of the box's centre line then runs into the wall beside the
door. Any obstacle inside a region narrows some cross-section below ``W``, so
the region's straight lanes are not free there; such a region is a room for
the lane rule. Corridors between obstacles are found separately
(:func:`bvcnav.navigation.corridor_lanes.obstacle_corridors`) and are still
used inside it. Only targets depend on this classification: every robot still
moves inside its buffered Voronoi cell (Zhou et al. 2017, Theorem 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["obstacle_free", "region_corridors"]


def obstacle_free(region, obstacles, tol: float) -> bool:
    """Whether no obstacle overlaps the convex region's interior thicker than ``tol``.

    Parameters
    ----------
    region : (M, 2) array_like, m
        A convex region (either orientation).
    obstacles : sequence of (E_j, 2) array_like convex polygons, m (either orientation)
    tol : float, m
        Overlaps whose minimum width (rotating calipers) is at most ``tol`` are
        slivers (an obstacle touching the region's boundary), not obstacles inside.

    Returns
    -------
    bool
        True when every cross-section of the region is free of obstacles.
    """
    from ..geometry.convex import intersect_convex
    from ..geometry.polygon import polygon_area
    from .corridor_lanes import corridor_axes

    r = np.asarray(region, dtype=float)
    if not len(obstacles):
        return True
    obs = [np.asarray(o, dtype=float) for o in obstacles]
    o_lo = np.array([o.min(axis=0) for o in obs])  # (K, 2) bounding boxes
    o_hi = np.array([o.max(axis=0) for o in obs])
    near = ((o_lo < r.max(axis=0) - tol) & (o_hi > r.min(axis=0) + tol)).all(axis=1)
    for k in np.flatnonzero(near):  # the others' boxes are apart from the region's (or only touch it)
        o = obs[k]
        if polygon_area(o) < 0:
            o = o[::-1]  # the clipping half-planes need it CCW
        piece = intersect_convex(r, o)
        if len(piece) >= 3 and corridor_axes(piece)[2] > tol:
            return False
    return True


def region_corridors(regions, obstacles, min_width: float, max_width: float, min_aspect: float) -> np.ndarray:
    """Which regions are corridors for the lane rule (see the module docstring).

    Parameters
    ----------
    regions : sequence of (M_k, 2) array_like convex polygons, CCW, m
        The workspace regions (as given, not eroded).
    obstacles : sequence of (E_j, 2) array_like convex polygons, CCW, m
        The workspace's obstacles (pockets of a non-convex polygon included).
    min_width, max_width : float, m
        Width range of a corridor (narrower: no room for two lanes; wider: a room).
    min_aspect : float
        Length / width a corridor needs.

    Returns
    -------
    (K,) bool array
    """
    from .corridor_lanes import corridor_axes

    out = np.zeros(len(regions), dtype=bool)
    for k, poly in enumerate(regions):
        _, _, w, length = corridor_axes(poly)
        if min_width <= w <= max_width and length >= min_aspect * w:
            # slivers: an obstacle edge on the region's boundary, up to rounding
            out[k] = obstacle_free(poly, obstacles, 1e-6 * w)
    return out
