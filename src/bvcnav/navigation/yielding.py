"""Make way: parked robots step off the predicted paths of unfinished robots.

In a dense crowd robots that arrive early park at their goals and wall the
others off: a robot parked within ``2 r_s`` of another's straight line
stops it (their buffered Voronoi cells meet on the line), and one parked a
little further off slows it down (the cell edge between them is at half
their distance minus ``r_s``). The reactive yield of
:class:`bvcnav.navigation.navigator.Navigator` moves a parked robot only
after the mover has stalled for ``stall_steps``. This rule acts before: every
step each *mover* ``i`` (unfinished, not waiting on purpose) predicts its
straight motion towards its current target point for ``H`` steps,

    ``s_i(t) = p_i + t u_i``, ``0 <= t <= L_i = min(d_i, H v dt)``,

(``u_i`` the unit direction to its target, ``d_i`` the distance left to its
nominal target). A parked robot ``j`` is *in the way* of ``i`` when its goal
``g_j`` lies in the strip

    ``-c < (g_j - p_i) . u_i <= L_i``   and   ``|(g_j - p_i) x u_i| < c``,
    ``c = 2 r_s + v dt``

(the mover passes it with one step to spare). In a mixed fleet the strip is
as wide as the pair needs: ``c_ij = r_i + r_j + v dt`` (a large robot's
strip is wider for every robot, and a small robot makes way farther for it). Among the movers it is in the
way of, ``j`` serves the one that reaches it first (smallest
``(g_j - p_i) . u_i``) and aims at its goal moved across that mover's line to
the strip's edge, on the side it is already on (exactly on the line: the
mover's left, since movers detour to the right):

    ``x_j = g_j + (sigma c - (g_j - p_i) x u_i) n_i``,  ``n_i = perp(u_i)``, ``sigma = +-1``.

Once no mover's strip contains ``g_j`` (the mover is ``c`` past it) the robot
heads back to its goal. Only target points change: the controller still
moves every robot inside its own buffered Voronoi cell, so Zhou et al.
(2017), Theorem 1, keeps every pair ``>= 2 r_s`` apart whatever this rule
decides.

A make-way point need not be reachable: in a corridor two lanes wide whose
goals fill both lanes it lies ``< 2 r_s`` from the robot parked in the other
lane (or past the wall), so ``j`` stops half way, on the axis, closing both
lanes, and (being aside on purpose) is never flagged. :func:`make_way_stalls`
ends such an episode: a robot that moved less than a fraction
of its step for ``W`` steps in a row while more than a step short of its make-way point
is no longer aside: it heads back to its goal as a mover (its stalls count,
so it is flagged and the detour rules act on it) and makes way for nobody for
``T`` steps; the mover behind it then meets robots at their goals, where the
reactive yield acts. The navigator uses ``W = T = stall_steps`` (measured on
closed two-lane corridor swaps: cooldowns of 20 and 30 steps jam again, 10
and 25 do not).

Walls. Near a wall ``x_j`` may lie outside the free space: the robot stops
at the wall, still inside the mover's strip, and both stall (in a closed
corridor three lanes wide nearly every point of a robot in an outer lane is
past the wall). :func:`make_way_in_free_space` moves such a point back along
``n`` to the wall; if the mover then has less than ``r_i + r_j`` of room,
the robot makes way across the mover's line instead (lateral ``-sigma c``,
the strip's other edge), and if that is past a wall too it does not make way
(it stays parked; the mover stalls and the reactive yield acts).

Notation: ``p`` positions, ``g`` goals, ``v dt`` one step at full speed,
``r_s`` the safety radius; lengths in m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["MakeWay", "make_way_in_free_space", "make_way_stalls", "make_way_targets"]

#: Floor of a strip's half width, m (a pair of point robots with no extra clearance).
_MIN_WIDTH = 1e-12
#: Margin of a disc's cell range, relative to the coordinates' magnitude over the cell side (rounding).
_CELL_SLACK = 1e-9


@dataclass(frozen=True)
class MakeWay:
    """Which parked robots make way this step, and where they go.

    Attributes
    ----------
    rows : (K,) int array
        Parked robots in the way of some mover.
    targets : (K, 2) array, m
        Their make-way points ``x_j``.
    movers : (K,) int array
        The mover each one makes way for.
    """

    rows: np.ndarray
    targets: np.ndarray
    movers: np.ndarray


def make_way_targets(
    positions: np.ndarray,
    directions: np.ndarray,
    lengths: np.ndarray,
    movers: np.ndarray,
    parked: np.ndarray,
    anchors: np.ndarray,
    clearance: float,
    extra_radii: np.ndarray | None = None,
) -> MakeWay:
    """Make-way points of parked robots in the predicted strips of movers (module docstring).

    Parameters
    ----------
    positions : (N, 2) array_like, m
        Robot positions ``p``.
    directions : (N, 2) array_like
        Unit direction ``u_i`` of each mover's predicted motion (rows of
        non-movers are ignored; zero rows make no strip).
    lengths : (N,) array_like, m
        Length ``L_i`` of each mover's predicted segment.
    movers : (N,) bool array_like
        Robots whose strips count.
    parked : (N,) bool array_like
        Robots that may make way.
    anchors : (N, 2) array_like, m
        Where each parked robot belongs (its goal ``g_j``): the strip test and
        the make-way point use it, so a robot that stepped aside is tested
        where it will return to.
    clearance : float, m
        Half width ``c`` of the strips (``> 0``) between robots of radius ``r_s``.
    extra_radii : (N,) array_like, m, optional
        ``r_i - r_s`` of each robot of a mixed fleet: the strip of mover ``i``
        for parked robot ``j`` is ``c_ij = c + e_i + e_j`` wide (floored at a
        tiny positive width). None: every pair ``c``.

    Returns
    -------
    MakeWay
    """
    p = np.ascontiguousarray(positions, dtype=float)
    u = np.ascontiguousarray(directions, dtype=float)
    length = np.ascontiguousarray(lengths, dtype=float)
    g = np.ascontiguousarray(anchors, dtype=float)
    mv = np.ascontiguousarray(movers, dtype=bool)
    pk = np.ascontiguousarray(parked, dtype=bool)
    e = np.zeros(len(p)) if extra_radii is None else np.ascontiguousarray(extra_radii, dtype=float)
    rows, targets, served = _make_way_kernel(p, u, length, mv, pk, g, float(clearance), e)
    return MakeWay(rows, targets, served)


@njit(cache=True)
def _make_way_kernel(p, u, length, movers, parked, g, c0, e):
    """(rows, targets, movers) of :func:`make_way_targets`, one compiled pass.

    The parked anchors are hashed into square grid cells of side at least the
    largest search radius ``L_i + c``; each mover (in index order) scans the
    cells its disc ``|g_j - p_i| <= L_i + c`` overlaps (widened by a margin
    against the rounding of the cell bounds; each row of cells one contiguous
    range of the sorted anchors), tests the strip and keeps, per parked robot,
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
    mx = np.empty(n_pk)
    my = np.empty(n_pk)
    for j in range(n):  # index order within a cell; positions sorted alongside (contiguous reads)
        if parked[j]:
            members[fill[cell[j]]] = j
            mx[fill[cell[j]]], my[fill[cell[j]]] = g[j, 0], g[j, 1]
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
        # the cells the disc overlaps, widened by a margin far above the rounding of the cell
        # coordinates (a wider range only adds candidates; the disc test below is exact)
        xi, yi = p[i, 0], p[i, 1]
        slack = _CELL_SLACK * (abs(xi) + abs(yi) + abs(x0) + abs(y0) + r) / h + _CELL_SLACK
        fx_lo, fx_hi = (xi - r - x0) / h - slack, (xi + r - x0) / h + slack
        fy_lo, fy_hi = (yi - r - y0) / h - slack, (yi + r - y0) / h + slack
        if not (fx_hi >= 0 and fy_hi >= 0 and fx_lo < nx and fy_lo < ny):
            continue  # also NaN
        lo_x, hi_x = max(int(np.floor(fx_lo)), 0), min(int(np.floor(fx_hi)), nx - 1)
        lo_y, hi_y = max(int(np.floor(fy_lo)), 0), min(int(np.floor(fy_hi)), ny - 1)
        ux, uy = u[i, 0], u[i, 1]
        for cy in range(lo_y, hi_y + 1):
            for m in range(start[cy * nx + lo_x], start[cy * nx + hi_x + 1]):  # a row of cells: one range
                dx = mx[m] - xi
                dy = my[m] - yi
                if dx * dx + dy * dy > r2:  # the disc holding the strip
                    continue
                j = members[m]
                if j == i:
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


def _outside(workspace, x: np.ndarray) -> np.ndarray:
    """(K,) bool: points ``x (K, 2)`` outside the eroded free space of ``workspace``."""
    out = ~workspace.in_regions(x).any(axis=1)
    if len(workspace.obstacles):
        dist, _ = workspace.obstacle_distances(x)
        out |= (dist < workspace.margin).any(axis=1)
    return out


def make_way_in_free_space(mw: MakeWay, positions, anchors, pair, workspace, bisections: int = 10) -> MakeWay:
    """Make-way points moved off walls: as far as the free space allows on the robot's side, else across.

    A point ``x_j = g_j + s n`` (``s`` the shift across the mover's line) past
    a wall cannot be reached: the robot stops at the wall, still in the mover's
    strip. It moves back along ``n`` to the last free point (``bisections``
    halvings); if that leaves the mover less than ``pair`` of room
    (``|lateral| < r_i + r_j``), the robot makes way across the line instead,
    to ``g_j + (s - 2 c sign(s)) n`` (the strip's other edge); if that is past
    a wall too, it does not make way (it stays parked: the mover stalls, and
    the reactive yield and the detours act).

    Parameters
    ----------
    mw : MakeWay
        From :func:`make_way_targets`.
    positions : (N, 2) array_like, m
        Robot positions (the movers' lines go through them).
    anchors : (N, 2) array_like, m
        The parked robots' goals ``g_j``.
    pair : (N,) array_like, m
        ``2 r_i`` of each robot; ``(pair_i + pair_j) / 2`` is the room mover ``i`` needs.
    workspace : bvcnav.workspace.Workspace

    Returns
    -------
    MakeWay (new arrays; rows without a free point dropped)
    """
    if not len(mw.rows):
        return mw
    p = np.asarray(positions, dtype=float)
    g = np.asarray(anchors, dtype=float)[mw.rows]
    x = np.array(mw.targets, dtype=float)
    bad = _outside(workspace, x)
    if not bad.any():
        return mw
    need = (np.asarray(pair, dtype=float)[mw.rows] + np.asarray(pair, dtype=float)[mw.movers]) / 2
    k = np.flatnonzero(bad)
    d = x[k] - g[k]
    shift = np.hypot(d[:, 0], d[:, 1])
    n = d / np.maximum(shift, 1e-300)[:, None]
    lat0 = np.einsum("ij,ij->i", g[k] - p[mw.movers[k]], n)  # signed distance of g from the line, along n
    lo, hi = np.zeros(len(k)), np.ones(len(k))  # fraction of the shift: lo free (g itself is free), hi not
    for _ in range(bisections):
        mid = (lo + hi) / 2
        free = ~_outside(workspace, g[k] + (mid * shift)[:, None] * n)
        lo, hi = np.where(free, mid, lo), np.where(free, hi, mid)
    near = g[k] + (lo * shift)[:, None] * n
    room = lat0 + lo * shift >= need[k] - shift / 2**bisections  # within the bisection's resolution
    c = shift + lat0  # the strip's half width c_ij (g is lat0 >= 0 off the line on the shift's side)
    across = g[k] + (shift - 2 * c)[:, None] * n  # lateral -c: the strip's other edge
    ok_across = ~_outside(workspace, across)
    x[k] = np.where(room[:, None], near, across)
    keep = np.ones(len(x), dtype=bool)
    keep[k] = room | ok_across
    return MakeWay(mw.rows[keep], x[keep], mw.movers[keep])


def make_way_stalls(moved, step_lengths, fraction, gap, tolerance, count, off, window, cooldown):
    """Stall counters of robots making way, and the episodes that end (module docstring).

    Parameters
    ----------
    moved : (N,) array_like, m
        How far each robot moved this step.
    step_lengths : (N,) array_like, m
        One step at each robot's full speed, ``v dt``.
    fraction : float
        A robot that moved less than ``fraction`` of its step stalled.
    gap : (N,) array_like, m
        Distance from each robot to the make-way point it had this step (NaN: none).
    tolerance : float or (N,) array_like, m
        Closer than this to its make-way point a robot is there (waiting, not stalled).
    count : (N,) int array_like
        Consecutive stalled steps so far.
    off : (N,) int array_like
        Steps left during which each robot makes way for nobody.
    window : int, steps
        ``W``: an episode stalled this long ends.
    cooldown : int, steps
        ``T``: how long a robot whose episode ended makes way for nobody.

    Returns
    -------
    count, off : (N,) int arrays (new); ended : (N,) bool, episodes ended this step
    """
    g = np.asarray(gap, dtype=float)
    stalled = (g > tolerance) & (np.asarray(moved, dtype=float) < fraction * np.asarray(step_lengths, dtype=float))
    count = np.where(stalled, np.asarray(count) + 1, 0)
    ended = count >= window
    off = np.where(ended, cooldown, np.maximum(np.asarray(off) - 1, 0))
    return np.where(ended, 0, count), off, ended


@njit(cache=True)
def make_way_stall_pass(p, way_target, moved, step_lengths, fraction, count, off, window, cooldown, aside):
    """:func:`make_way_stalls` of the navigator's state, one compiled pass (bit for bit).

    The gap to each robot's make-way point is ``hypot(p - way_target)`` (NaN
    rows: none) and the tolerance one step, ``step_lengths``; robots whose
    episode ends are no longer aside (``aside`` cleared, in place).

    Parameters
    ----------
    p, way_target : (N, 2) float arrays, m
    moved, step_lengths : (N,) float arrays, m
    fraction : float
    count, off : (N,) int arrays, steps
    window, cooldown : int, steps
    aside : (N,) bool array (modified)

    Returns
    -------
    count, off : (N,) int arrays (new)
    """
    n = p.shape[0]
    new_count = np.empty(n, dtype=np.int64)
    new_off = np.empty(n, dtype=np.int64)
    for i in range(n):
        gap = math.hypot(p[i, 0] - way_target[i, 0], p[i, 1] - way_target[i, 1])
        stalled = gap > step_lengths[i] and moved[i] < fraction * step_lengths[i]
        c = count[i] + 1 if stalled else 0
        if c >= window:  # the episode ends
            new_count[i], new_off[i] = 0, cooldown
            aside[i] = False
        else:
            new_count[i], new_off[i] = c, max(off[i] - 1, 0)
    return new_count, new_off


@njit(cache=True)
def make_way_inputs(p, t, dist, goals, reached, aside, holding, yield_left, detour_left, contracting, reach):
    """Arguments of :func:`make_way_targets` from the navigator's state, one compiled pass.

    A robot back at its goal is parked again (``aside`` is cleared there, in
    place). Parked: home or aside, and neither holding, yielding, detouring nor
    contracting (``contracting`` may be empty: no packing). Movers: neither
    home, aside nor holding, and not yielding. Each mover predicts its motion
    along ``u = (t - p) / |t - p|`` for ``min(max(dist, |p - g|), reach)``.

    Parameters
    ----------
    p, t, goals : (N, 2) float arrays, m
    dist : (N,) float array, ``|t - p|``, m
    reached, aside, holding : (N,) bool arrays (``aside`` modified)
    yield_left, detour_left : (N,) int arrays
    contracting : (N,) or (0,) bool array
    reach : float, m

    Returns
    -------
    u : (N, 2); length : (N,), m; movers, parked : (N,) bool
    """
    n = p.shape[0]
    u = np.empty((n, 2))
    length = np.empty(n)
    movers = np.empty(n, dtype=np.bool_)
    parked = np.empty(n, dtype=np.bool_)
    for i in range(n):
        if reached[i]:
            aside[i] = False
        busy = holding[i] or yield_left[i] > 0 or detour_left[i] > 0 or (len(contracting) > 0 and contracting[i])
        parked[i] = (reached[i] or aside[i]) and not busy
        movers[i] = not (reached[i] or aside[i] or holding[i]) and yield_left[i] == 0
        d = dist[i] if dist[i] > 0 else 1.0
        u[i, 0] = (t[i, 0] - p[i, 0]) / d
        u[i, 1] = (t[i, 1] - p[i, 1]) / d
        dx = p[i, 0] - goals[i, 0]
        dy = p[i, 1] - goals[i, 1]
        remaining = np.sqrt(dx * dx + dy * dy)
        a, b = dist[i], remaining
        m = a + b if (a != a or b != b) else (a if a >= b else b)  # np.maximum
        length[i] = m + reach if (m != m or reach != reach) else (m if m <= reach else reach)  # np.minimum
    return u, length, movers, parked
