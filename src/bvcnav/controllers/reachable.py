"""The closest reachable point: the one-step greedy optimum inside the buffered Voronoi cell.

Zhou et al. (2017, Algorithm 1) move robot ``i`` from ``p_i`` toward
``g*_i``, the point of its cell closest to the target, by at most
``v_i dt``. When the target lies far beyond a cell edge, ``g*_i`` is far
along that edge and the step follows the edge even where a step straight at
the target is also inside the cell: robots behind a neighbour moving the same
way slide sideways along the bisector for many steps.

This module steps instead to the point of ``cell ∩ disc(p_i, v_i dt)``
closest to the target: among the points the robot can reach this step
without leaving its cell, the one nearest the target (what ORCA does in
velocity space: the allowed velocity closest to the preferred one). The set
is convex (cell and disc), so the minimiser is unique; it is found exactly:

1. if ``g*_i`` is within ``v_i dt``, it is the answer (the same step as
   Zhou's);
2. else, if the disc's closest point to the target ``p_i + v_i dt (t - p_i) /
   |t - p_i|`` is in the cell, it is the answer;
3. else the minimiser lies on the cell's boundary inside the disc: each edge
   is clipped to the disc (a quadratic in the edge parameter) and the target
   projected onto the clipped segment; the nearest of these.

With ``slide`` true (``step="direct"``) case 3 takes Zhou's capped step
toward ``g*_i`` instead: the robot goes straight where it can and keeps
Zhou's slide along the blocking edge where it cannot.

The result is in the cell (a convex combination of the cell's boundary
points, or a point tested inside) and within ``v_i dt`` of ``p_i`` (the
clipped parameters; a last rescale guards the square root's rounding).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..geometry.clipping import closest_point

__all__ = ["reachable_kernel", "reachable_kernel_threaded"]


@njit(cache=True, inline="always")
def _reachable_one(i, vertices, offsets, positions, targets, max_step, out, slide):
    """Robot i's closest reachable point to its target (``slide``: Zhou's step in case 3); returns 1 if projected."""
    a = offsets[i]
    k = offsets[i + 1] - a
    px = positions[i, 0]
    py = positions[i, 1]
    if k < 2:  # empty (or a single point): the only safe move is none
        out[i, 0] = px
        out[i, 1] = py
        return 0
    tx = targets[i, 0]
    ty = targets[i, 1]
    big_r = max_step[i]
    cx, cy, _ = closest_point(vertices, a, k, tx, ty)
    dx = cx - px
    dy = cy - py
    _, _, p_inside = closest_point(vertices, a, k, px, py)
    if not p_inside:  # rounding left p_i a hair outside: Zhou's capped step, projected back in
        dist = np.sqrt(dx * dx + dy * dy)
        if dist > big_r:
            cx = px + dx * big_r / dist
            cy = py + dy * big_r / dist
        qx, qy, q_inside = closest_point(vertices, a, k, cx, cy)
        out[i, 0] = qx
        out[i, 1] = qy
        return 0 if q_inside else 1
    if dx * dx + dy * dy <= big_r * big_r:  # case 1
        out[i, 0] = cx
        out[i, 1] = cy
        return 0
    gx = tx - px
    gy = ty - py
    gl = np.sqrt(gx * gx + gy * gy)  # > big_r: the target is farther than g*
    ax = px + gx * (big_r / gl)
    ay = py + gy * (big_r / gl)
    _, _, a_inside = closest_point(vertices, a, k, ax, ay)
    if a_inside:  # case 2
        out[i, 0] = ax
        out[i, 1] = ay
        return 0
    if slide:  # case 3 with Zhou's step: toward g*, capped (the segment p g* is in the convex cell)
        dist = np.sqrt(dx * dx + dy * dy)
        out[i, 0] = px + dx * (big_r / dist)
        out[i, 1] = py + dy * (big_r / dist)
        return 0
    best = np.inf  # case 3: the cell's boundary inside the disc
    bx = px
    by = py
    for e in range(k):
        e2 = a + (e + 1 if e + 1 < k else 0)
        x1 = vertices[a + e, 0]
        y1 = vertices[a + e, 1]
        ex = vertices[e2, 0] - x1
        ey = vertices[e2, 1] - y1
        ll = ex * ex + ey * ey
        if ll == 0.0:
            continue
        fx = x1 - px
        fy = y1 - py
        half_b = fx * ex + fy * ey
        disc = half_b * half_b - ll * (fx * fx + fy * fy - big_r * big_r)
        if disc < 0.0:
            continue  # the edge's line misses the disc
        root = np.sqrt(disc)
        s0 = max((-half_b - root) / ll, 0.0)
        s1 = min((-half_b + root) / ll, 1.0)
        if s0 > s1:
            continue  # the edge itself misses the disc
        s = min(max(((tx - x1) * ex + (ty - y1) * ey) / ll, s0), s1)
        qx = x1 + s * ex
        qy = y1 + s * ey
        d = (qx - tx) * (qx - tx) + (qy - ty) * (qy - ty)
        if d < best:
            best = d
            bx = qx
            by = qy
    dx = bx - px
    dy = by - py
    dist = np.sqrt(dx * dx + dy * dy)
    if dist > big_r:  # the root's rounding: stay within the step bound
        bx = px + dx * (big_r / dist)
        by = py + dy * (big_r / dist)
    out[i, 0] = bx
    out[i, 1] = by
    return 0


@njit(cache=True)
def reachable_kernel(vertices, offsets, positions, targets, max_step, out, slide):
    """Closest reachable points (``slide``: Zhou's step in case 3) of all robots into ``out`` ``(N, 2)``.

    Returns the number of robots projected back into their cell.
    """
    projected = 0
    for i in range(positions.shape[0]):
        projected += _reachable_one(i, vertices, offsets, positions, targets, max_step, out, slide)
    return projected


@njit(cache=True, parallel=True)
def reachable_kernel_threaded(vertices, offsets, positions, targets, max_step, out, slide, chunks):
    """:func:`reachable_kernel` over ``chunks`` contiguous blocks of robots in parallel."""
    n = positions.shape[0]
    projected = 0
    for c in prange(chunks):
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            projected += _reachable_one(i, vertices, offsets, positions, targets, max_step, out, slide)
    return projected
