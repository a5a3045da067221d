"""The roundabout paths' projection before the tangent shortcut, kept verbatim as the tests' reference.

``_project_one`` (every piece's ``np.hypot`` distance, the arc's cosine and sine for
every robot), ``_segment_projection`` and ``_point_one`` as they were in
``bvcnav.navigation.flow``; ``project_reference`` and ``advance_reference`` are the
loops of ``_path_project`` and ``_advance_range`` around them.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _segment_projection(px, py, ax, ay, bx, by, offset):
    """(arc length, distance) of the point of segment a -> b closest to p."""
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    f = min(max(((px - ax) * ex + (py - ay) * ey) / (ee if ee > 0 else 1.0), 0.0), 1.0)
    return offset + f * np.sqrt(ee), np.hypot(px - (ax + f * ex), py - (ay + f * ey))


@njit(cache=True, inline="always")
def _project_one(i, px, py, angle, s, t1, t2, g, centre, radius, phi, sweep, l1, arc):
    """Arc length of the point of path ``i`` closest to ``(px, py)`` (polar angle ``angle`` about its centre), m."""
    two_pi = 2 * np.pi
    s1, d1 = _segment_projection(px, py, s[i, 0], s[i, 1], t1[i, 0], t1[i, 1], 0.0)
    s3, d3 = _segment_projection(px, py, t2[i, 0], t2[i, 1], g[i, 0], g[i, 1], l1[i] + arc[i])
    x = angle - phi[i]
    # np.mod(x, 2 pi): fmod is exact, so inside (-2 pi, 2 pi) it is x (+ 2 pi below 0)
    da = x if 0.0 < x < two_pi else x + two_pi if -two_pi < x < 0.0 else np.mod(x, two_pi)
    sw = sweep[i]
    if not da <= sw:  # beyond the sweep: the nearer end of the arc
        da = sw if da - sw < two_pi - da else 0.0
    rho = radius[i]
    qx = centre[i, 0] + rho * np.cos(phi[i] + da)
    qy = centre[i, 1] + rho * np.sin(phi[i] + da)
    s2, d2 = l1[i] + rho * da, np.hypot(px - qx, py - qy)
    if d1 <= d2 and d1 <= d3:  # np.argmin: the first of equal distances
        return s1
    if d2 <= d3:
        return s2
    return s3


@njit(cache=True, inline="always")
def _point_one(i, sg_in, s, t1, t2, g, centre, radius, phi, l1, arc, l2):
    """The point at arc length ``sg_in`` of path ``i`` (the array code's arithmetic), m."""
    a1, a2, a3 = l1[i], arc[i], l2[i]
    sg = min(max(sg_in, 0.0), a1 + a2 + a3)
    if sg <= a1:
        f1 = min(sg / a1 if a1 > 0 else 1.0, 1.0)
        return s[i, 0] + f1 * (t1[i, 0] - s[i, 0]), s[i, 1] + f1 * (t1[i, 1] - s[i, 1])
    if sg <= a1 + a2:
        rho = radius[i]
        ang = phi[i] + ((sg - a1) / rho if rho > 0 else 0.0)
        return centre[i, 0] + rho * np.cos(ang), centre[i, 1] + rho * np.sin(ang)
    f2 = min(max((sg - a1 - a2) / a3 if a3 > 0 else 1.0, 0.0), 1.0)
    return t2[i, 0] + f2 * (g[i, 0] - t2[i, 0]), t2[i, 1] + f2 * (g[i, 1] - t2[i, 1])


@njit(cache=True)
def project_reference(p, rows, angle, s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2):
    out = np.empty(len(rows))
    for k in range(len(rows)):
        out[k] = _project_one(rows[k], p[k, 0], p[k, 1], angle[k], s, t1, t2, g, centre, radius, phi, sweep, l1, arc)
    return out


@njit(cache=True)
def advance_reference(p, rows, angle, reach, active, sigma, targets, pieces):
    s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2 = pieces
    left = np.empty(len(rows), dtype=np.bool_)
    for k in range(len(rows)):
        i = rows[k]
        proj = _project_one(i, p[k, 0], p[k, 1], angle[k], s, t1, t2, g, centre, radius, phi, sweep, l1, arc)
        sg = sigma[i]
        if sg != sg or proj != proj:  # np.maximum: NaN wins
            sg = sg + proj
        elif proj > sg:
            sg = proj
        sigma[i] = sg
        left[k] = sg + reach >= l1[i] + arc[i] + l2[i]
        if left[k]:
            active[i] = False
            targets[i, 0] = np.nan
            targets[i, 1] = np.nan
        else:
            targets[i, 0], targets[i, 1] = _point_one(i, sg + reach, s, t1, t2, g, centre, radius, phi, l1, arc, l2)
    return left
