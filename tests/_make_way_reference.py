"""Make way's compiled pass before 2026-12-17 (test reference for :mod:`bvcnav.navigation.yielding`).

``bvcnav.navigation.yielding._make_way_kernel`` verbatim as it was: each mover
scanned every cell of its disc's range plus one ring, cell by cell.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from bvcnav.navigation.yielding import _MIN_WIDTH


@njit(cache=True)
def make_way_kernel_reference(p, u, length, movers, parked, g, c0, e):
    """(rows, targets, movers) of :func:`make_way_targets`, one compiled pass.

    The parked anchors are hashed into square grid cells of side at least the
    largest search radius ``L_i + c``; each mover (in index order) scans the
    cells its disc ``|g_j - p_i| <= L_i + c`` overlaps (one ring more, against
    rounding of the cell bounds), tests the strip and keeps, per parked robot,
    the smallest ``along`` (ties: the smallest mover index, the first met).
    """
    n = p.shape[0]
    e_max = 0.0  # the widest strip any parked robot can need: c0 + e_i + e_max
    for j in range(n):
        if parked[j]:
            e_max = max(e_max, e[j])
    n_mv = 0
    r_max = 0.0
    for i in range(n):
        if movers[i] and length[i] > 0 and (abs(u[i, 0]) + abs(u[i, 1])) > 0:
            n_mv += 1
            r_max = max(r_max, length[i] + max(c0 + e[i] + e_max, _MIN_WIDTH))
    n_pk = 0
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for j in range(n):
        if parked[j]:
            n_pk += 1
            x0, y0 = min(x0, g[j, 0]), min(y0, g[j, 1])
            x1, y1 = max(x1, g[j, 0]), max(y1, g[j, 1])
    if n_mv == 0 or n_pk == 0:
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64)
    # grid: at most 1024 cells a side, each no smaller than the largest disc radius
    h = max(r_max, (x1 - x0) / 1024.0, (y1 - y0) / 1024.0, 1e-300)
    nx = min(int((x1 - x0) / h) + 1, 1025)
    ny = min(int((y1 - y0) / h) + 1, 1025)
    start = np.zeros(nx * ny + 1, np.int64)
    cell = np.empty(n, np.int64)
    for j in range(n):
        if parked[j]:
            cx = min(int((g[j, 0] - x0) / h), nx - 1)
            cy = min(int((g[j, 1] - y0) / h), ny - 1)
            cell[j] = cy * nx + cx
            start[cell[j] + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    members = np.empty(n_pk, np.int64)
    for j in range(n):  # index order within a cell
        if parked[j]:
            members[fill[cell[j]]] = j
            fill[cell[j]] += 1
    best_along = np.full(n, np.inf)
    best_lat = np.zeros(n)
    best_c = np.zeros(n)
    best_i = np.full(n, -1, np.int64)
    for i in range(n):
        if not (movers[i] and length[i] > 0 and (abs(u[i, 0]) + abs(u[i, 1])) > 0):
            continue
        r = length[i] + max(c0 + e[i] + e_max, _MIN_WIDTH)
        r2 = r * r
        lo_x = int(np.floor((p[i, 0] - r - x0) / h)) - 1
        hi_x = int(np.floor((p[i, 0] + r - x0) / h)) + 1
        lo_y = int(np.floor((p[i, 1] - r - y0) / h)) - 1
        hi_y = int(np.floor((p[i, 1] + r - y0) / h)) + 1
        if hi_x < 0 or hi_y < 0 or lo_x >= nx or lo_y >= ny:
            continue
        lo_x, hi_x = max(lo_x, 0), min(hi_x, nx - 1)
        lo_y, hi_y = max(lo_y, 0), min(hi_y, ny - 1)
        ux, uy = u[i, 0], u[i, 1]
        for cy in range(lo_y, hi_y + 1):
            for cx in range(lo_x, hi_x + 1):
                k = cy * nx + cx
                for m in range(start[k], start[k + 1]):
                    j = members[m]
                    if j == i:
                        continue
                    dx = g[j, 0] - p[i, 0]
                    dy = g[j, 1] - p[i, 1]
                    if dx * dx + dy * dy > r2:  # the disc holding the strip
                        continue
                    c = max(c0 + e[i] + e[j], _MIN_WIDTH)
                    along = dx * ux + dy * uy
                    lateral = ux * dy - uy * dx  # > 0: j left of i's line
                    if along > -c and along <= length[i] and abs(lateral) < c and along < best_along[j]:
                        best_along[j] = along
                        best_lat[j] = lateral
                        best_c[j] = c
                        best_i[j] = i
    k_out = 0
    for j in range(n):
        if best_i[j] >= 0:
            k_out += 1
    rows = np.empty(k_out, np.int64)
    served = np.empty(k_out, np.int64)
    targets = np.empty((k_out, 2))
    k = 0
    for j in range(n):
        i = best_i[j]
        if i < 0:
            continue
        side = 1.0 if best_lat[j] >= 0 else -1.0
        shift = (side * best_c[j] - best_lat[j]) * 1.0
        targets[k, 0] = g[j, 0] + shift * -u[i, 1]  # left of the mover's heading
        targets[k, 1] = g[j, 1] + shift * u[i, 0]
        rows[k] = j
        served[k] = i
        k += 1
    return rows, targets, served
