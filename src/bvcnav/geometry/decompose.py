"""Convex pieces of non-convex polygons: a horizontal slab (trapezoid) decomposition.

Our obstacles are convex (one separating half-plane per robot each,
:mod:`bvcnav.workspace`); imported scenes (Menge's obstacles, nav-mesh
boundaries) have non-convex ones. Notation: loops ``L_1 .. L_m``, closed
polygons (m); the filled set ``F`` is the even-odd interior of their union
(a point is in ``F`` when a ray from it crosses the loops an odd number of
times), so ``[box, P]`` fills the box minus ``P``.

Cut ``F`` by horizontal lines through every vertex. Between two consecutive
cut heights ``y_a < y_b`` no edge starts or ends, so the edges that cross the
slab are ordered by ``x`` along it and ``F``'s part of the slab is the union
of the trapezoids between the crossing edges ``(e_1, e_2), (e_3, e_4), ...``
(even-odd). A trapezoid is convex. A trapezoid of the next slab bounded by
the same two edges continues it (both sides are the same straight edges), so
the two merge into one convex piece; this keeps rectilinear walls to one
rectangle per straight run. The pieces cover ``F`` exactly and overlap only
on their boundaries (de Berg et al., *Computational Geometry*, ch. 6).
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["convex_pieces"]


def _edges(loops) -> np.ndarray:
    """Every non-horizontal edge of the loops as ``(x0, y0, x1, y1)`` with ``y0 < y1``, (E, 4) m."""
    rows = []
    for loop in loops:
        p = np.asarray(loop, dtype=float).reshape(-1, 2)
        q = np.roll(p, -1, axis=0)
        seg = np.c_[p, q]
        seg = seg[seg[:, 1] != seg[:, 3]]
        flip = seg[:, 1] > seg[:, 3]
        seg[flip] = seg[flip][:, [2, 3, 0, 1]]
        rows.append(seg)
    return np.concatenate(rows) if rows else np.empty((0, 4))


def _x_at(edge: np.ndarray, y: float) -> float:
    x0, y0, x1, y1 = edge
    return float(x0 + (x1 - x0) * (y - y0) / (y1 - y0))


def _piece(edges: np.ndarray, left: int, right: int, ya: float, yb: float) -> np.ndarray:
    """The trapezoid between edges ``left`` and ``right`` from ``ya`` to ``yb``, CCW, repeats dropped."""
    el, er = edges[left], edges[right]
    pts = np.array([(_x_at(el, ya), ya), (_x_at(er, ya), ya), (_x_at(er, yb), yb), (_x_at(el, yb), yb)])
    keep = np.r_[True, np.any(np.abs(np.diff(pts, axis=0)) > 1e-12, axis=1)]
    pts = pts[keep]
    if len(pts) > 1 and np.all(np.abs(pts[0] - pts[-1]) <= 1e-12):
        pts = pts[:-1]
    return pts


def convex_pieces(loops, *, min_area: float = 1e-12) -> list[np.ndarray]:
    """Convex polygons that tile the even-odd fill of ``loops``: horizontal or vertical slabs, fewer pieces.

    Parameters
    ----------
    loops : sequence of (M_k, 2) array_like, m
        Closed polygons (either orientation; the last vertex is not repeated).
        One simple polygon gives its interior; a box and a polygon inside it
        give the box minus the polygon.
    min_area : float, m^2
        Pieces of smaller area (slivers of degenerate slabs) are dropped.

    Returns
    -------
    list of (K_j, 2) float arrays, m
        Convex pieces (3 or 4 vertices, CCW) whose union is the fill and whose
        interiors are disjoint.

    Examples
    --------
    >>> u = [(0, 0), (3, 0), (3, 2), (2, 2), (2, 1), (1, 1), (1, 2), (0, 2)]
    >>> [p.tolist() for p in convex_pieces([u])]
    [[[0.0, 0.0], [3.0, 0.0], [3.0, 1.0], [0.0, 1.0]], [[0.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]], \
[[2.0, 1.0], [3.0, 1.0], [3.0, 2.0], [2.0, 2.0]]]
    """
    loops = [np.asarray(loop, dtype=float).reshape(-1, 2) for loop in loops]
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])  # +90 degrees: vertical slabs are horizontal ones of the turned loops
    flat = _slab_pieces(loops, min_area)
    turned = [p @ rot for p in _slab_pieces([loop @ rot.T for loop in loops], min_area)]
    return turned if len(turned) < len(flat) else flat


def _slab_pieces(loops, min_area: float) -> list[np.ndarray]:
    """:func:`convex_pieces` with horizontal slabs."""
    edges = _edges(loops)
    ys = np.unique(np.r_[edges[:, 1], edges[:, 3]])
    pieces: list[np.ndarray] = []
    open_: dict[tuple[int, int], float] = {}  # (left edge, right edge) -> the piece's bottom height
    for ya, yb in itertools.pairwise(ys):
        crossing = np.flatnonzero((edges[:, 1] <= ya) & (edges[:, 3] >= yb))
        mid = 0.5 * (ya + yb)
        order = crossing[np.argsort([_x_at(edges[e], mid) for e in crossing], kind="stable")]
        pairs = {(int(order[k]), int(order[k + 1])): float(ya) for k in range(0, len(order) - 1, 2)}
        for key, bottom in open_.items():  # pieces that do not continue end at ya
            if key not in pairs:
                pieces.append(_piece(edges, *key, bottom, float(ya)))
        open_ = {key: open_.get(key, bottom) for key, bottom in pairs.items()}
    for key, bottom in open_.items():
        pieces.append(_piece(edges, *key, bottom, float(ys[-1])))
    out = []
    for p in pieces:
        if len(p) >= 3:
            q = p - p[0]  # area in a local frame: at UTM-size coordinates the absolute one rounds to 1e-3 m^2
            x, y = q[:, 0], q[:, 1]
            if 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) > min_area:
                out.append(p)
    return out
