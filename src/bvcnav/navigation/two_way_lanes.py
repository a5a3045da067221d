"""Keep-right lanes through two-way gaps between obstacles (targets only).

A gap whose eroded width ``w - 2 r_s`` is in the two-way band
(``passage_two_way_rs <= w / r_s - 2 < passage_width_rs``,
:func:`bvcnav.navigation.passage_shapes.two_way_gaps`) has no direction token:
both directions enter it at once. Without lanes the two files enter on
whatever side they arrive and meet head-on on one line, where each
buffered Voronoi cell is squeezed between the oncoming robot and the walls
and neither can step aside (the cells of two robots facing each other
across the axis leave each less than a step of lateral room).

Each such gap deeper than ``min_aspect`` times its free width that the
planned routes cross both ways (some route from a start to its goal crosses
the gap's middle cross-section along ``+u`` and another along ``-u``: the two
files will meet inside it) becomes a
corridor between obstacles of :class:`bvcnav.navigation.corridor_lanes.CorridorLanes`
(the rectangle ``|(x - c) . u| <= h``, ``|(x - c) . n| <= w / 2``): a robot
in it or within ``lane_exit_rs`` before a mouth, with oncoming traffic in
the same gap, aims at a carrot ``w / 4`` right of the axis, so the two
directions use the two halves of the gap. Their centres are then ``w / 2``
apart across the axis, at least ``2.5 r_s`` for ``w >= 5 r_s``: more than
the ``2 r_s`` two cells need to pass (Zhou et al. 2017, Lemma 1).

Only targets change: every robot still moves inside its buffered Voronoi
cell, so safety is untouched (Zhou et al. 2017, Theorem 1).

A gap all routes cross one way (a maze whose robots all head for one exit)
keeps its whole width: there, lanes only squeezed a file that met a robot
crossing a junction (Menge's maze 316.1 -> 386.5 s with lanes in every deep
two-way gap).
"""

from __future__ import annotations

import numpy as np

__all__ = ["crossed_both_ways", "two_way_lane_rectangles"]


def crossed_both_ways(gaps, routes) -> np.ndarray:
    """Which gaps some route crosses along ``+u`` and another along ``-u``.

    Parameters
    ----------
    gaps : list of Passage
    routes : (N, m, 2) array_like, m
        Each robot's route as a polyline (start first; repeated points are fine).

    Returns
    -------
    (G,) bool array
        True where the gap's middle cross-section (``c +- w / 2 n``) is crossed both ways.
    """
    r = np.asarray(routes, dtype=float)
    p0, d = r[:, :-1].reshape(-1, 2), np.diff(r, axis=1).reshape(-1, 2)  # route segments p0 + s d
    out = np.zeros(len(gaps), dtype=bool)
    for k, g in enumerate(gaps):
        a = np.asarray(g.center, dtype=float) - 0.5 * g.width * np.asarray(g.n, dtype=float)
        e = g.width * np.asarray(g.n, dtype=float)  # the cross-section a + t e
        den = d[:, 0] * e[1] - d[:, 1] * e[0]
        q = a[None] - p0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (q[:, 0] * e[1] - q[:, 1] * e[0]) / den
            t = (q[:, 0] * d[:, 1] - q[:, 1] * d[:, 0]) / den
        hit = (np.abs(den) > 1e-300) & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
        way = d[hit] @ np.asarray(g.u, dtype=float)
        out[k] = bool((way > 0).any() and (way < 0).any())
    return out


def two_way_lane_rectangles(gaps, min_aspect: float) -> list[np.ndarray]:
    """The lane rectangles of two-way gaps.

    Parameters
    ----------
    gaps : list of Passage
        Two-way gaps (no token): centre ``c``, unit crossing direction ``u``,
        half depth ``h`` along ``u`` and free width ``w`` along ``n``, m.
    min_aspect : float
        Depth ``2 h`` / width ``w`` a gap needs for lanes (``lane_min_aspect``;
        a shallower gap is a doorway crossed in a few steps, and its
        rectangle's long side would not be its axis).

    Returns
    -------
    list of (4, 2) arrays, CCW, m
        One rectangle per deep enough gap: ``w`` across, ``2 h`` along ``u``.
    """
    out = []
    for p in gaps:
        c, u, n = (np.asarray(v, dtype=float) for v in (p.center, p.u, p.n))
        h, w = float(p.half_length), float(p.width)
        if not (w > 0 and 2 * h >= min_aspect * w and 2 * h > w):
            continue
        du, dn = h * u, 0.5 * w * n
        rect = np.array([c - du - dn, c + du - dn, c + du + dn, c - du + dn])
        e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
        out.append(rect if e1[0] * e2[1] - e1[1] * e2[0] > 0 else rect[::-1].copy())
    return out
