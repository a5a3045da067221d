"""Predictive right offset: every robot turns right by the same rule once it predicts a conflict.

Symmetric crowds (antipodal circles, head-on rows) stall when every robot
heads straight for its goal: they meet on the boundaries of their cells, stop,
and only then the right-hand detour of :mod:`bvcnav.navigation.navigator`
starts them circulating. Here each robot looks ahead instead, the way a
velocity obstacle does (Fiorini & Shiller 1998), on the *targets* only.

Notation (per step; lengths in m, "velocities" in m per step): ``p_i``
position, ``n_i`` nominal target, ``s_i = min(|n_i - p_i|, v dt) u_i`` the
nominal step, ``w_j`` neighbour ``j``'s last step (its measured velocity times
dt), ``c = clearance * r_s`` and ``H`` the horizon in steps.

For each candidate angle ``a`` in ``0, da, 2 da, ..., a_max`` (clockwise, the
same for every robot) robot ``i`` would step ``R(-a) s_i``. Its first conflict
time with neighbour ``j`` is the first ``t`` in ``[0, H]`` with
``|d + t r| < c``, where ``d = p_j - p_i`` and ``r = w_j - R(-a) s_i``
(straight-line motion at the current velocities; ``+inf`` if none). The
robot takes the smallest angle whose first conflict time over its ``k``
nearest neighbours is beyond ``H``; if every angle conflicts, the angle with
the latest first conflict (the smallest such angle on ties). Its target is
then ``p_i + R(-a) (n_i - p_i)``.

Everyone applies the same clockwise rule, so a head-on pair passes right side
to right side and a ring swap turns into a roundabout before anyone stops
(the "right-hand rule" of Zhou et al. 2017, III-D, made preventive). The
targets are all this changes: the controller still moves each robot inside
its buffered Voronoi cell, so safety (Zhou et al. 2017, Theorem 1) is
untouched.

Crowds
------
In a dense crowd every candidate angle conflicts, and "the latest conflict"
turns a robot by ``a_max`` for a conflict only marginally later, one step
after another: robots zig-zag at full speed and make little progress. With a
penalty ``w > 0`` (m) robot ``i`` takes instead the angle of least RVO
penalty (van den Berg, Lin & Manocha 2008, section 5)

    ``w / t(a) + |s_i - R(-a) s_i|``,   ``|s_i - R(-a) s_i| = 2 |s_i| sin(a / 2)``,

``t(a)`` its first conflict time (no term if beyond the horizon, ``inf`` if
now): a far conflict is worth a small turn, only an imminent one a large one.

Who turns: with ``rank`` (each robot's remaining distance to its goal) and a
margin ``m``, neighbour ``j`` is no conflict of robot ``i`` when
``rank_j < rank_i - m``. The responsibility ORCA shares half and half goes to
the robot with less far to go (``j`` still sees ``i``); robots with the
farthest to go, which set the makespan, keep their lines. Robots with ranks
within ``m`` of each other (a symmetric ring) still both turn right.

Reciprocity: a conflict between two robots of (nearly) the same rank is
resolved by both, as in reciprocal velocity obstacles (van den Berg et al.
2008): such a moving neighbour is predicted to turn its own nominal step
``s_j`` by the same candidate angle, so the small turn both will make is seen to
suffice (a head-on pair or a ring of three turns early instead of when the
conflict is imminent).

Speed candidates
----------------
A heading alone cannot resolve a neighbour that cuts across just ahead: every
candidate angle on either side conflicts, and the robot is carried along the
neighbour's cell edge. RVO samples velocities, not headings (van den Berg et
al. 2008, section 5): with speed fractions ``u`` the candidates are
``v = u R(-a) s_i``, the penalty ``w / t(v) + |s_i - v|`` (``|s_i - v| =
|s_i| sqrt(1 + u^2 - 2 u cos a)``), full speed first on ties. The robot's
target is then ``p_i + v``, within one step, so the controller (still inside
the buffered Voronoi cell) realises the speed. Reciprocal neighbours are
predicted to turn at full speed: only the robot itself decides to wait.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..geometry.hashgrid import NeighbourLists, list_holds, refresh_list, scan_list
from ..geometry.hashgrid import bucket as _bucket
from ..geometry.hashgrid import hash_grid as _hash_grid
from ..geometry.hashgrid import nearest as _nearest
from ..threads import n_chunks

__all__ = [
    "RoundaboutPaths",
    "first_conflict_times",
    "right_offset_angles",
    "right_offset_angles_until",
    "right_offset_velocities",
    "roundabout_paths",
    "via_points",
]


def first_conflict_times(d: np.ndarray, r: np.ndarray, clearance: float, horizon: float | np.ndarray) -> np.ndarray:
    """First time ``t in [0, horizon]`` with ``|d + t r| < clearance`` (``inf`` if none).

    Parameters
    ----------
    d : (..., 2) array, m
        Relative positions ``p_j - p_i``.
    r : (..., 2) array, m per step
        Relative velocities ``w_j - w_i``.
    clearance : float, m
    horizon : float or (...) array, steps

    Returns
    -------
    (...) array, steps
    """
    dd = np.einsum("...j,...j->...", d, d)
    dr = np.einsum("...j,...j->...", d, r)
    rr = np.einsum("...j,...j->...", r, r)
    c2 = clearance * clearance
    inside = dd < c2
    disc = dr * dr - rr * (dd - c2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-dr - np.sqrt(np.maximum(disc, 0.0))) / rr
    hit = (disc > 0) & (rr > 0) & (t1 >= 0) & (t1 <= horizon)
    # Already closer than the clearance: a conflict now if still closing.
    t = np.where(hit, t1, np.inf)
    return np.where(inside, np.where(dr < 0, 0.0, np.inf), t)


#: The one speed candidate of the heading-only rule: the nominal step's length.
_FULL_SPEED = np.ones(1)

#: The ``lists`` argument of the offset kernels without neighbour lists (every query searches the grid).
_NO_LISTS = (
    np.zeros((0, 1), dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0), 0.0, 1.0,
)  # fmt: skip
#: Grid cell side: this fraction of the reach, at most this multiple of the mean spacing.
_CELL_OF_REACH, _CELL_OF_SPACING = 1.0, 2.0
#: Most rings of cells a neighbour query searches before the block holds the reach.
_MAX_RINGS = 8.0


@njit(cache=True)
def _offset_one(i, p, steps, vel, nb, count, cos_a, sin_a, c2, horizon):
    """Index of robot ``i``'s smallest conflict-free angle, else of its latest conflict.

    The loops of :func:`first_conflict_times` over angles and neighbours
    ``nb[:count]``, with the same arithmetic.
    """
    sx, sy = steps[i, 0], steps[i, 1]
    best, best_t = 0, -1.0
    for a in range(len(cos_a)):
        cx = cos_a[a] * sx + sin_a[a] * sy  # R(-a) s_i
        cy = -sin_a[a] * sx + cos_a[a] * sy
        t_min = np.inf
        for kk in range(count):
            j = nb[kk]
            dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
            rx, ry = vel[j, 0] - cx, vel[j, 1] - cy
            dd, dr, rr = dx * dx + dy * dy, dx * rx + dy * ry, rx * rx + ry * ry
            if dd < c2:
                t = 0.0 if dr < 0 else np.inf  # already too close: a conflict now if still closing
            else:
                t = np.inf
                disc = dr * dr - rr * (dd - c2)
                if disc > 0 and rr > 0:
                    t1 = (-dr - np.sqrt(disc)) / rr
                    if 0 <= t1 <= horizon:
                        t = t1
            t_min = min(t_min, t)
            if t_min <= best_t:
                break  # neither conflict-free nor later than the best so far: the choice cannot change
        if t_min > horizon:
            return a
        if t_min > best_t:  # ties: the smallest angle
            best, best_t = a, t_min
    return best


@njit(cache=True, inline="always")
def _angle_conflict(i, a, p, steps, vel, nb, count, cos_a, sin_a, c2, horizon, nb_turns, t_cut, speed=1.0):
    """First conflict time of robot ``i`` stepping ``speed R(-a) s_i`` (``inf`` if none; stops at ``<= t_cut``).

    Neighbours that turn with ``i`` (``nb_turns``) turn their nominal steps by ``a`` at full length.
    """
    sx, sy = steps[i, 0], steps[i, 1]
    cx = speed * (cos_a[a] * sx + sin_a[a] * sy)  # speed R(-a) s_i
    cy = speed * (-sin_a[a] * sx + cos_a[a] * sy)
    t_min = np.inf
    for kk in range(count):
        j = nb[kk]
        dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
        if nb_turns[kk]:  # j applies the same rule: it turns its nominal step by a too
            rx = cos_a[a] * steps[j, 0] + sin_a[a] * steps[j, 1] - cx
            ry = -sin_a[a] * steps[j, 0] + cos_a[a] * steps[j, 1] - cy
        else:
            rx, ry = vel[j, 0] - cx, vel[j, 1] - cy
        dd, dr, rr = dx * dx + dy * dy, dx * rx + dy * ry, rx * rx + ry * ry
        if dd < c2:
            t = 0.0 if dr < 0 else np.inf  # already too close: a conflict now if still closing
        else:
            t = np.inf
            disc = dr * dr - rr * (dd - c2)
            if disc > 0 and rr > 0:
                t1 = (-dr - np.sqrt(disc)) / rr
                if 0 <= t1 <= horizon:
                    t = t1
        t_min = min(t_min, t)
        if t_min <= t_cut:
            break
    return t_min


@njit(cache=True, inline="always")
def _penalty(t_min, turn, horizon, w):
    """RVO penalty ``w / t + turn`` of a first conflict time ``t_min`` (no term beyond ``horizon``; ``inf`` now)."""
    if t_min > horizon:
        return turn
    if t_min > 0:
        return turn + w / t_min
    return np.inf


@njit(cache=True)
def _offset_one_penalised(
    i, p, steps, vel, nb, count, cos_a, sin_a, c2, horizon, w, nb_turns, keep=-1, hysteresis=0.0,
    speeds=_FULL_SPEED, min_speed=0.0,
):  # fmt: skip
    """Robot ``i``'s candidate ``(angle, speed)`` indices of least RVO penalty ``w / t + |s_i - v|``.

    Candidates are ``v = speeds[k] R(-a) s_i`` (``speeds[0] = 1`` first, then
    the slower ones; those below ``min_speed`` are skipped) and ``t`` the first
    conflict time of ``v`` (as in :func:`_offset_one`; none within the
    horizon: no conflict term); ties go to the faster speed, then the smaller
    angle. Neighbours ``nb[kk]`` with ``nb_turns[kk]`` move at ``R(-a) s_j``
    (they apply the same rule), the others at their last step ``w_j``.
    Hysteresis: with ``keep >= 0`` (the previous step's angle index, at full
    speed) that angle stays unless the best penalty is lower than its own by
    more than ``hysteresis`` (m).
    """
    sx, sy = steps[i, 0], steps[i, 1]
    s_len = np.sqrt(sx * sx + sy * sy)
    best, best_k, best_cost = 0, 0, np.inf
    for k in range(len(speeds)):
        u = speeds[k]
        if k > 0 and u < min_speed:
            continue  # bounded waiting
        # |s - u R(-a) s| = |s| sqrt(1 + u^2 - 2 u cos a): at least |s| (1 - u), increasing in a
        if s_len * (1.0 - u) >= best_cost:
            continue
        for a in range(len(cos_a)):
            turn = s_len * np.sqrt(max(1.0 + u * u - 2.0 * u * cos_a[a], 0.0))
            if turn >= best_cost:
                break  # the turn alone costs more: larger angles cannot win
            # a conflict before t_cut costs at least best_cost: this candidate cannot win
            t_cut = w / (best_cost - turn) if best_cost < np.inf else 0.0
            t_min = _angle_conflict(i, a, p, steps, vel, nb, count, cos_a, sin_a, c2, horizon, nb_turns, t_cut, u)
            cost = _penalty(t_min, turn, horizon, w)
            if cost < best_cost:
                best, best_k, best_cost = a, k, cost
    if keep >= 0 and (keep != best or best_k != 0) and best_cost < np.inf:
        turn = s_len * np.sqrt(max(2.0 * (1.0 - cos_a[keep]), 0.0))
        t_min = _angle_conflict(i, keep, p, steps, vel, nb, count, cos_a, sin_a, c2, horizon, nb_turns, 0.0)
        if _penalty(t_min, turn, horizon, w) <= best_cost + hysteresis:
            return keep, 0
    return best, best_k


@njit(cache=True)
def _behind_side(i, p, steps, vel, nb, count, c2, horizon, cos_cross):
    """Which way robot ``i`` turns to pass behind a crossing neighbour: ``(side, j)``.

    ``j`` is the neighbour of ``i``'s earliest predicted conflict (straight on,
    at the current velocities), if it crosses ``i``'s line (``|cos|`` of the
    angle between ``s_i`` and ``w_j`` at most ``cos_cross``) and reaches the
    crossing point of the two lines first. The side of its velocity obstacle
    that passes behind it is the side ``j`` comes from: ``side = -1``
    (counter-clockwise) if ``j`` moves to ``i``'s right, else ``+1`` (the
    right offset's own side). ``(1, -1)``: no such neighbour.
    """
    sx, sy = steps[i, 0], steps[i, 1]
    s2 = sx * sx + sy * sy
    if not s2 > 0:
        return 1, -1
    first, t_first = -1, np.inf
    for kk in range(count):
        j = nb[kk]
        dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
        rx, ry = vel[j, 0] - sx, vel[j, 1] - sy
        dd, dr, rr = dx * dx + dy * dy, dx * rx + dy * ry, rx * rx + ry * ry
        if dd < c2:
            t = 0.0 if dr < 0 else np.inf
        else:
            t = np.inf
            disc = dr * dr - rr * (dd - c2)
            if disc > 0 and rr > 0:
                t1 = (-dr - np.sqrt(disc)) / rr
                if 0 <= t1 <= horizon:
                    t = t1
        if t < t_first:
            first, t_first = j, t
    if first < 0:
        return 1, -1
    wx, wy = vel[first, 0], vel[first, 1]
    w2 = wx * wx + wy * wy
    cross = sx * wy - sy * wx  # > 0: j moves to i's left
    if not w2 > 0 or abs(sx * wx + sy * wy) > cos_cross * np.sqrt(s2 * w2):
        return 1, -1  # standing, or not crossing (head on or alongside: the right offset's case)
    # the lines p_i + t s_i and p_j + u w_j meet at t = cross(d, w) / cross(s, w), u = cross(d, s) / cross(s, w)
    dx, dy = p[first, 0] - p[i, 0], p[first, 1] - p[i, 1]
    t_i = (dx * wy - dy * wx) / cross
    u_j = (dx * sy - dy * sx) / cross
    if not u_j < t_i:
        return 1, -1  # i reaches the crossing first: it passes in front
    return (-1 if cross < 0 else 1), first


@njit(cache=True)
def _offset_range(
    lo,
    hi,
    idx,
    p,
    steps,
    vel,
    grid,
    x0,
    y0,
    h,
    mask,
    reach,
    k,
    cos_a,
    sin_a,
    c2,
    horizons,
    choice,
    w,
    rank,
    margin,
    turns,
    recip_margin,
    rules,
    lists,
):
    """Signed angle index of active robots ``lo..hi-1`` (``horizons[m]``: active robot ``m``'s look-ahead, steps).

    Neighbours ``j`` with ``rank[j] < rank[i] - margin`` give way to ``i`` and are not its conflicts;
    with a penalty ``w > 0``, those with ``turns[j]`` and ``|rank[j] - rank[i]| <= recip_margin`` turn with it.
    ``rules = (prev, hysteresis, behind, cos_cross, group, centre, group_r2, speeds, min_speed,
    speed_choice)`` (module docstring, "Hysteresis and crossing neighbours", "Speed candidates"):
    ``prev`` (N,) each robot's previous signed index; ``group`` (N,) robots on roundabouts of
    centre ``centre`` (N, 2): two of them with centres closer than ``sqrt(group_r2)`` are one
    symmetric crowd, no conflict of each other's; ``speeds`` (S,) the speed candidates (fractions
    of the nominal step, ``speeds[0] = 1``), those below ``min_speed[i]`` skipped for robot ``i``,
    and active robot ``m``'s chosen speed index into ``speed_choice[m]``.
    A negative index ``-a`` is the angle ``a`` counter-clockwise (passing behind a crossing neighbour).
    ``lists``: the neighbour lists of :func:`bvcnav.geometry.hashgrid.refresh_list` (an empty
    candidate array: every query searches the grid); the neighbours are the same either way.
    """
    prev, hysteresis, behind, cos_cross, group, centre, group_r2, speeds, min_speed, speed_choice = rules
    nb_d2 = np.empty(k)
    nb_j = np.empty(k, dtype=np.int64)
    nb_turns = np.zeros(k, dtype=np.bool_)
    cand, n_cand, built, r_k, r_cover, drift, reach_factor = lists  # once: not per robot
    listed = cand.shape[0] == p.shape[0]
    big_d2 = np.empty(cand.shape[1])
    big_j = np.empty(cand.shape[1], dtype=np.int64)
    refreshed = 0  # lists made anew by a grid search
    sin_ccw = -sin_a  # R(+a): the counter-clockwise candidates
    gx_max, gy_max = 0, 0  # the cells of the robots are 0..gx_max, 0..gy_max (an empty grid: no search)
    if grid[0].shape[0] > 0:
        gx_max, gy_max = grid[0].max(), grid[1].max()
    for m in range(lo, hi):
        i = idx[m]
        if listed and list_holds(i, reach, built, r_k, r_cover, drift):
            count = scan_list(i, p, cand, n_cand, reach, big_d2, big_j, nb_d2, nb_j)
        elif listed:
            refreshed += 1
            count = refresh_list(
                i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j,
                cand, n_cand, built, r_k, r_cover, drift, reach_factor, big_d2, big_j,
            )  # fmt: skip
        else:
            count = _nearest(i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j)
        side, jb = 1, -1
        if behind and w[i] > 0:  # before the priority filter: a crossing neighbour ahead is a conflict
            side, jb = _behind_side(i, p, steps, vel, nb_j, count, c2, horizons[m], cos_cross)
        if margin < np.inf or group[i]:  # keep the neighbours that do not give way, in order
            kept = 0
            for kk in range(count):
                j = nb_j[kk]
                if j != jb and margin < np.inf and rank[j] < rank[i] - margin:
                    continue
                if group[i] and group[j]:
                    gx, gy = centre[j, 0] - centre[i, 0], centre[j, 1] - centre[i, 1]
                    if gx * gx + gy * gy < group_r2:
                        continue  # the same roundabout: its paths already keep them apart
                nb_j[kept] = j
                kept += 1
            count = kept
        for kk in range(count):  # reciprocal: active neighbours of i's rank (within the margin) turn with it
            j = nb_j[kk]
            nb_turns[kk] = turns[j] and abs(rank[j] - rank[i]) <= recip_margin
        if w[i] > 0:
            keep = -1
            if hysteresis > 0 and (prev[i] == 0 or (prev[i] > 0) == (side > 0)):
                keep = abs(prev[i])
            sn = sin_a if side > 0 else sin_ccw
            a, ks = _offset_one_penalised(
                i, p, steps, vel, nb_j, count, cos_a, sn, c2, horizons[m], w[i], nb_turns, keep, hysteresis,
                speeds, min_speed[i],
            )  # fmt: skip
            choice[m] = side * a
            speed_choice[m] = ks
        else:
            choice[m] = _offset_one(i, p, steps, vel, nb_j, count, cos_a, sin_a, c2, horizons[m])
            speed_choice[m] = 0
    return refreshed


@njit(cache=True)
def _offset_setup(idx, p, steps, vel, clearance, horizon, n_buckets, lists):
    """Reach, grid cell side and hashed grid of the robots.

    The reach ``clearance + horizon * (max |s_i| + max |w_j|)`` bounds where a
    neighbour can conflict within the horizon (relative speed at most the
    sum); the cell side is the reach, at most ``_CELL_OF_SPACING`` mean
    spacings of the bounding box, at least ``1 / _MAX_RINGS`` of the reach.
    When every active robot's neighbour list holds (``lists``, the usual step
    on a steady crowd), no query searches the grid: it is left empty.
    """
    speed = 0.0
    for m in range(len(idx)):
        i = idx[m]
        speed = max(speed, np.sqrt(steps[i, 0] * steps[i, 0] + steps[i, 1] * steps[i, 1]))
    vmax = 0.0
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(p.shape[0]):
        vmax = max(vmax, np.sqrt(vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1]))
        x0, x1 = min(x0, p[i, 0]), max(x1, p[i, 0])
        y0, y1 = min(y0, p[i, 1]), max(y1, p[i, 1])
    reach = clearance + horizon * (speed + vmax)
    h = min(reach * _CELL_OF_REACH, _CELL_OF_SPACING * np.sqrt(max((x1 - x0) * (y1 - y0), 0.0) / p.shape[0]))
    # at most _MAX_RINGS rings of cells to the reach (robots on a line have a bounding box of no area)
    h = max(h, reach / _MAX_RINGS)
    if not h > 0:
        h = 1.0  # every robot at one point and nothing moving: any cell side
    mask = n_buckets - 1
    if _lists_hold(idx, p, reach, lists):
        return reach, x0, y0, h, mask, _hash_grid(p[:0], x0, y0, h, 0)
    return reach, x0, y0, h, mask, _hash_grid(p, x0, y0, h, mask)


@njit(cache=True)
def _lists_hold(idx, p, reach, lists):
    """Whether every robot ``idx`` has a neighbour list that holds its answer (:func:`list_holds`)."""
    cand, _, built, r_k, r_cover, drift, _ = lists
    if cand.shape[0] != p.shape[0]:
        return False  # no lists this round: every query searches the grid
    for m in range(len(idx)):
        if not list_holds(idx[m], reach, built, r_k, r_cover, drift):
            return False
    return True


@njit(cache=True)
def _offset_kernel(
    idx, p, steps, vel, k, cos_a, sin_a, clearance, horizons, n_buckets, choice, w, rank, margin, turns, recip_margin,
    rules, lists,
):  # fmt: skip
    """Angle index of every active robot ``idx``: its k nearest neighbours, then :func:`_offset_one`.

    Returns the number of neighbour lists made anew.
    """
    reach, x0, y0, h, mask, grid = _offset_setup(idx, p, steps, vel, clearance, horizons.max(), n_buckets, lists)
    c2 = clearance * clearance
    return _offset_range(
        0,
        len(idx),
        idx,
        p,
        steps,
        vel,
        grid,
        x0,
        y0,
        h,
        mask,
        reach,
        k,
        cos_a,
        sin_a,
        c2,
        horizons,
        choice,
        w,
        rank,
        margin,
        turns,
        recip_margin,
        rules,
        lists,
    )


@njit(cache=True, parallel=True)
def _offset_kernel_threaded(
    idx,
    p,
    steps,
    vel,
    k,
    cos_a,
    sin_a,
    clearance,
    horizons,
    n_buckets,
    choice,
    w,
    rank,
    margin,
    turns,
    recip_margin,
    rules,
    lists,
    chunks,
):
    """:func:`_offset_kernel` over ``chunks`` contiguous blocks of active robots, one per thread."""
    reach, x0, y0, h, mask, grid = _offset_setup(idx, p, steps, vel, clearance, horizons.max(), n_buckets, lists)
    c2 = clearance * clearance
    n = len(idx)
    refreshed = np.zeros(chunks, dtype=np.int64)
    for c in prange(chunks):
        lo, hi = c * n // chunks, (c + 1) * n // chunks
        refreshed[c] = _offset_range(
            lo,
            hi,
            idx,
            p,
            steps,
            vel,
            grid,
            x0,
            y0,
            h,
            mask,
            reach,
            k,
            cos_a,
            sin_a,
            c2,
            horizons,
            choice,
            w,
            rank,
            margin,
            turns,
            recip_margin,
            rules,
            lists,
        )
    return refreshed.sum()


@functools.lru_cache(maxsize=16)
def _candidate_angles(max_angle: float, n_angles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C,) candidate angles ``0 .. max_angle`` (rad), their cosines and sines (cached: never write to them)."""
    angles = np.linspace(0.0, max_angle, n_angles + 1)
    return angles, np.cos(angles), np.sin(angles)


def right_offset_angles(
    positions: np.ndarray,
    steps: np.ndarray,
    velocities: np.ndarray,
    active: np.ndarray,
    *,
    clearance: float,
    horizon: float,
    max_angle: float,
    n_angles: int,
    k_neighbours: int,
    penalty: float | np.ndarray = 0.0,
    rank: np.ndarray | None = None,
    rank_margin: float = np.inf,
    reciprocal: float = 0.0,
    previous: np.ndarray | None = None,
    hysteresis: float = 0.0,
    behind_deg: float = 0.0,
    group: np.ndarray | None = None,
    centres: np.ndarray | None = None,
    group_radius: float = 0.0,
) -> np.ndarray:
    """Clockwise offset angle of each robot's target (module docstring), rad.

    Parameters
    ----------
    positions : (N, 2) array, m
    steps : (N, 2) array, m
        Nominal step ``s_i`` of each robot (towards its nominal target, at most ``v dt``).
    velocities : (N, 2) array, m per step
        Each robot's last step ``w_j`` (what its neighbours assume it keeps doing).
    active : (N,) bool array
        Robots that may offset; the others get angle 0.
    clearance : float, m
        Distance below which two robots are in conflict.
    horizon : float, steps
    max_angle : float, rad
    n_angles : int
        Candidate angles ``0, max_angle / n_angles, ..., max_angle`` (``n_angles + 1`` of them).
    k_neighbours : int
        Nearest neighbours each robot checks.
    penalty : float or (N,) array, m
        ``w`` of the RVO penalty (module docstring, "Crowds"), per robot or for all;
        0: the smallest conflict-free angle, else the latest conflict.
    rank : (N,) array, m, optional
        Priority of each robot (e.g. its remaining distance); with ``rank_margin``
        a neighbour ``j`` with ``rank[j] < rank[i] - rank_margin`` gives way to
        ``i`` and is no conflict of ``i``'s (module docstring, "Crowds").
    rank_margin : float, m
        ``inf``: every neighbour is a conflict.
    reciprocal : float, m
        With ``penalty > 0``: an active neighbour ``j`` with ``|rank_j - rank_i| <=
        reciprocal`` (every active neighbour without ``rank``) is predicted to turn
        its own step ``s_j`` by the same candidate angle (module docstring,
        "Crowds"); 0: neighbours keep their last step ``w_j``.
    previous : (N,) array, rad, optional
        Each robot's angle of the previous step (signed as returned), for ``hysteresis``.
    hysteresis : float, m
        With ``penalty > 0``: a robot keeps its previous angle unless another
        candidate's penalty is lower by more than this (module docstring,
        "Hysteresis and crossing neighbours"); 0: off.
    behind_deg : float, degrees
        With ``penalty > 0`` and ``> 0``: a robot whose earliest conflict is a
        neighbour crossing its line at more than this angle (and less than
        ``180 - behind_deg``), which reaches the crossing first, takes the
        candidate angles on the side that passes behind it (counter-clockwise,
        negative, when it moves to the robot's right); 0: off.
    group : (N,) bool array, optional
        Robots on roundabout paths; two of them whose ``centres`` (N, 2), m,
        are closer than ``group_radius`` (m) follow one roundabout and are no
        conflict of each other's.
    centres : (N, 2) array, m, optional
    group_radius : float, m

    Returns
    -------
    (N,) array, rad (> 0 clockwise; < 0 counter-clockwise, only with ``behind_deg``)
    """
    n = len(np.asarray(positions))
    return _run_offset(
        positions, steps, velocities, active, np.full(n, float(horizon)), clearance, max_angle, n_angles, k_neighbours,
        penalty, rank, rank_margin, reciprocal, previous, hysteresis, behind_deg, group, centres, group_radius,
    )[0]  # fmt: skip


def _per_robot(value, n: int) -> np.ndarray:
    """A scalar or ``(n,)`` array_like as a contiguous ``(n,)`` float64 array."""
    if np.ndim(value) == 0:
        return np.full(n, float(value))
    return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=float), (n,)))


def _run_offset(
    positions,
    steps,
    velocities,
    active,
    horizons,
    clearance,
    max_angle,
    n_angles,
    k_neighbours,
    penalty,
    rank,
    margin,
    reciprocal=0.0,
    previous=None,
    hysteresis=0.0,
    behind_deg=0.0,
    group=None,
    centres=None,
    group_radius=0.0,
    speeds=None,
    min_speed=None,
    neighbour_lists=None,
):
    """The offset kernels for robots ``active`` with look-ahead ``horizons[i]`` (steps).

    Returns (N,) angles, rad, and (N,) speed fractions (1 where not active).
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    out = np.zeros(n)
    fraction = np.ones(n)
    idx = np.flatnonzero(active)
    if len(idx) == 0 or n < 2:
        return out, fraction
    k = min(k_neighbours, n - 1)
    angles, cos_a, sin_a = _candidate_angles(float(max_angle), int(n_angles))
    choice = np.empty(len(idx), dtype=np.int64)
    speed_choice = np.zeros(len(idx), dtype=np.int64)
    cand = _speed_candidates(speeds)
    floor = np.zeros(n) if min_speed is None else _per_robot(min_speed, n)
    args = (
        idx,
        np.ascontiguousarray(p),
        np.ascontiguousarray(steps, dtype=float),
        np.ascontiguousarray(velocities, dtype=float),
        k,
        cos_a,
        sin_a,
        float(clearance),
        np.ascontiguousarray(np.asarray(horizons, dtype=float)[idx]),
        1 << max(int(2 * n - 1).bit_length(), 4),  # >= 2n hash buckets
        choice,
        _per_robot(penalty, n),
        np.zeros(n) if rank is None else np.ascontiguousarray(rank, dtype=float),
        np.inf if rank is None else float(margin),
        np.ascontiguousarray(active, dtype=bool) if reciprocal > 0 else np.zeros(n, dtype=bool),
        float(reciprocal),
        _rules(n, max_angle, n_angles, previous, hysteresis, behind_deg, group, centres, group_radius)
        + (cand, floor, speed_choice),
    )
    lists = _NO_LISTS if neighbour_lists is None else neighbour_lists.arrays(args[1], k, _NO_LISTS)
    chunks = n_chunks(len(idx))
    if chunks == 1:
        refreshed = _offset_kernel(*args, lists)
    else:
        refreshed = _offset_kernel_threaded(*args, lists, chunks)
    if neighbour_lists is not None:
        neighbour_lists.record(len(idx), int(refreshed))
    out[idx] = angles[np.abs(choice)]
    ccw = choice < 0
    if ccw.any():
        out[idx[ccw]] *= -1.0
    fraction[idx] = cand[speed_choice]
    return out, fraction


def _speed_candidates(speeds) -> np.ndarray:
    """(S,) speed candidates, the full speed 1 first, then the others in the order given (duplicates of 1 dropped)."""
    if speeds is None:
        return _FULL_SPEED
    u = np.asarray(speeds, dtype=float).reshape(-1)
    if not np.all((u >= 0) & (u <= 1)):
        raise ValueError(f"speeds: expected fractions in [0, 1], got {u.tolist()}")
    return np.concatenate([_FULL_SPEED, u[u < 1]])


def _rules(n, max_angle, n_angles, previous, hysteresis, behind_deg, group, centres, group_radius) -> tuple:
    """The ``rules`` tuple of :func:`_offset_range` (hysteresis, behind, roundabout groups)."""
    if previous is None or not hysteresis > 0:
        prev = np.zeros(n, dtype=np.int64)
    else:  # the previous angles as signed candidate indices
        da = max_angle / n_angles if n_angles > 0 and max_angle > 0 else 1.0
        prev = np.rint(np.asarray(previous, dtype=float) / da).astype(np.int64)
        prev = np.clip(prev, -n_angles, n_angles)
    grouped = np.zeros(n, dtype=bool) if group is None else np.ascontiguousarray(group, dtype=bool)
    c = np.zeros((n, 2)) if centres is None else np.ascontiguousarray(centres, dtype=float)
    cos_cross = float(np.cos(np.deg2rad(behind_deg))) if behind_deg > 0 else 1.0
    return (prev, float(hysteresis), bool(behind_deg > 0), cos_cross, grouped, c, float(group_radius) ** 2)


def right_offset_angles_until(
    positions: np.ndarray,
    steps: np.ndarray,
    velocities: np.ndarray,
    active: np.ndarray,
    horizons: np.ndarray,
    *,
    clearance: float,
    max_angle: float,
    n_angles: int,
    k_neighbours: int,
    penalty: float | np.ndarray = 0.0,
    rank: np.ndarray | None = None,
    rank_margin: float = np.inf,
    reciprocal: float = 0.0,
    previous: np.ndarray | None = None,
    hysteresis: float = 0.0,
    behind_deg: float = 0.0,
    group: np.ndarray | None = None,
    centres: np.ndarray | None = None,
    group_radius: float = 0.0,
    neighbour_lists: NeighbourLists | None = None,
) -> np.ndarray:
    """:func:`right_offset_angles` with a look-ahead per robot.

    A robot predicted to move straight on does not keep going once it reaches
    its target (it stops, or, at a center region, turns to its goal): only
    conflicts before then are its to avoid. ``horizons[i]`` is robot ``i``'s
    look-ahead in steps (e.g. ``min(H, time to its target)``); with every
    horizon equal to ``H`` the angles are those of :func:`right_offset_angles`.

    Parameters
    ----------
    positions, steps, velocities, active
        As for :func:`right_offset_angles`.
    horizons : (N,) array, steps
    clearance, max_angle, n_angles, k_neighbours, penalty, rank, rank_margin, reciprocal
        As for :func:`right_offset_angles`.
    previous, hysteresis, behind_deg, group, centres, group_radius
        As for :func:`right_offset_angles`.
    neighbour_lists : NeighbourLists, optional
        Kept by the caller from one call to the next (e.g. one per simulator
        run): each robot's neighbours come from its list while that provably
        holds them (:mod:`bvcnav.geometry.hashgrid`), so the angles are the same
        bit for bit, found faster.

    Returns
    -------
    (N,) array, rad (>= 0, clockwise)
    """
    return _run_offset(
        positions, steps, velocities, active, horizons, clearance, max_angle, n_angles, k_neighbours, penalty, rank,
        rank_margin, reciprocal, previous, hysteresis, behind_deg, group, centres, group_radius,
        neighbour_lists=neighbour_lists,
    )[0]  # fmt: skip


def right_offset_velocities(
    positions: np.ndarray,
    steps: np.ndarray,
    velocities: np.ndarray,
    active: np.ndarray,
    horizons: np.ndarray,
    *,
    clearance: float,
    max_angle: float,
    n_angles: int,
    k_neighbours: int,
    penalty: float | np.ndarray,
    speeds: np.ndarray,
    min_speed: float | np.ndarray = 0.0,
    rank: np.ndarray | None = None,
    rank_margin: float = np.inf,
    reciprocal: float = 0.0,
    previous: np.ndarray | None = None,
    hysteresis: float = 0.0,
    behind_deg: float = 0.0,
    group: np.ndarray | None = None,
    centres: np.ndarray | None = None,
    group_radius: float = 0.0,
    neighbour_lists: NeighbourLists | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`right_offset_angles_until` over RVO's sampled velocities: angles and speeds.

    Each robot with ``penalty > 0`` takes the candidate velocity
    ``v = u R(-a) s_i`` of least ``w / t(v) + |s_i - v|`` over the angles
    ``a`` and the speed fractions ``u`` in ``1`` and ``speeds`` (van den Berg,
    Lin & Manocha 2008, section 5; module docstring, "Speed candidates"). A
    robot that predicts a conflict at every heading can thus let the
    neighbour pass first. With ``speeds`` empty the angles are those of
    :func:`right_offset_angles_until`.

    Parameters
    ----------
    positions, steps, velocities, active, horizons
        As for :func:`right_offset_angles_until`.
    clearance, max_angle, n_angles, k_neighbours, penalty, rank, rank_margin, reciprocal
        As for :func:`right_offset_angles`.
    speeds : (S,) array_like, fractions of the nominal step in [0, 1]
        The slower candidates (the full speed 1 is always one).
    min_speed : float or (N,) array, fraction
        Robot ``i`` skips the speed candidates below ``min_speed[i]`` (bounded waiting).
    previous, hysteresis, behind_deg, group, centres, group_radius
        As for :func:`right_offset_angles`; hysteresis keeps the previous angle at full speed.
    neighbour_lists : NeighbourLists, optional
        Kept by the caller from one call to the next (e.g. one per simulator
        run): each robot's neighbours come from its list while that provably
        holds them (:mod:`bvcnav.geometry.hashgrid`), so the angles are the same
        bit for bit, found faster.

    Returns
    -------
    angles : (N,) array, rad (> 0 clockwise; < 0 counter-clockwise, only with ``behind_deg``)
    fractions : (N,) array
        Chosen speed, a fraction of each robot's nominal step (1 for inactive robots
        and robots without a penalty).
    """
    return _run_offset(
        positions, steps, velocities, active, horizons, clearance, max_angle, n_angles, k_neighbours, penalty, rank,
        rank_margin, reciprocal, previous, hysteresis, behind_deg, group, centres, group_radius, speeds, min_speed,
        neighbour_lists,
    )  # fmt: skip


@njit(cache=True)
def _crowd_kernel(s, u, length, speed, times, clearance, n_buckets, best, when):
    """Largest crowd ``K_i`` around each robot's predicted position over ``times``, and when (see :func:`via_points`).

    Per sample: the robots still moving are hashed into cells a hair larger
    than ``clearance`` (so a robot within ``clearance`` is in one of the 3 x 3
    cells around), and each counts the moving robots within ``clearance`` of
    it, itself included. ``best`` / ``when`` are updated in place.
    """
    n = s.shape[0]
    mask = n_buckets - 1
    c2 = clearance * clearance
    h = clearance * (1.0 + 1e-9)
    q = np.empty((n, 2))
    rows = np.empty(n, dtype=np.int64)
    for t in times:
        reach = speed * t
        m = 0
        for i in range(n):
            if reach < length[i]:  # robots already home are not part of a crossing crowd
                q[m, 0] = s[i, 0] + reach * u[i, 0]
                q[m, 1] = s[i, 1] + reach * u[i, 1]
                rows[m] = i
                m += 1
        if m == 0:
            continue
        qm = q[:m]
        x0, y0 = qm[:, 0].min(), qm[:, 1].min()
        cx, cy, start, _, sx, sy, scx, scy = _hash_grid(qm, x0, y0, h, mask)
        for a in range(m):
            xa, ya = qm[a, 0], qm[a, 1]
            count = 0
            for gx in range(cx[a] - 1, cx[a] + 2):
                for gy in range(cy[a] - 1, cy[a] + 2):
                    b = _bucket(gx, gy, mask)
                    for k in range(start[b], start[b + 1]):
                        if scx[k] == gx and scy[k] == gy:
                            dx, dy = sx[k] - xa, sy[k] - ya
                            if dx * dx + dy * dy <= c2:
                                count += 1
            i = rows[a]
            if count > best[i]:
                best[i] = count
                when[i] = t


def via_points(
    starts: np.ndarray,
    goals: np.ndarray,
    speed: float,
    clearance: float,
    min_crowd: int,
    max_offset_fraction: float = 0.5,
) -> np.ndarray:
    """Right-offset via points where straight-line motion would crowd robots together.

    Every robot is predicted to move straight to its goal at ``speed``
    (``q_i(t) = s_i + min(speed t, |g_i - s_i|) u_i``), sampled every
    ``clearance / (2 speed)`` so that no robot passes a point between two
    samples unseen. ``K_i`` is the largest number of robots (``i`` included)
    within ``clearance`` of ``q_i(t)`` over the samples, at the time ``t_i`` of
    that maximum. ``K_i`` robots meeting at one point can pass it side by side
    on a circle of circumference ``K_i * clearance``, so a robot with
    ``K_i >= min_crowd`` gets the via point ``q_i(t_i) + b_i right(u_i)`` with
    ``b_i = K_i clearance / (2 pi)`` (at most ``max_offset_fraction`` times
    its travel distance). On a symmetric ring all robots turn the same
    rotational way, which is the roundabout a circle swap needs; the detour
    of the polyline ``s -> via -> g`` is ``sqrt(1 + (2 b / D)^2)`` of the
    straight length ``D`` when ``t_i`` is halfway.

    Parameters
    ----------
    starts, goals : (N, 2) arrays, m
    speed : float, m/s
    clearance : float, m
    min_crowd : int
    max_offset_fraction : float

    Returns
    -------
    (N, 2) array, m; NaN rows for robots without a via point
    """
    s = np.asarray(starts, dtype=float)
    g = np.asarray(goals, dtype=float)
    n = len(s)
    out = np.full((n, 2), np.nan)
    rel = g - s
    length = np.hypot(rel[:, 0], rel[:, 1])
    if n < min_crowd or length.max(initial=0.0) <= 0:
        return out
    u = rel / np.where(length > 0, length, 1.0)[:, None]
    dt = clearance / (2 * speed)
    times = np.arange(1, int(np.ceil(length.max() / speed / dt))) * dt
    best = np.zeros(n, dtype=np.int64)
    when = np.zeros(n)
    buckets = 1 << max(int(2 * n - 1).bit_length(), 4)  # >= 2n hash buckets
    _crowd_kernel(np.ascontiguousarray(s), u, length, float(speed), times, float(clearance), buckets, best, when)
    has = best >= min_crowd
    with np.errstate(invalid="ignore"):  # inf * 0: an uncapped robot at its goal gets no offset
        cap = np.where(length > 0, max_offset_fraction * length, 0.0)
    b = np.minimum(best * clearance / (2 * np.pi), cap)
    right = np.column_stack([u[:, 1], -u[:, 0]])
    at = s + (speed * when)[:, None] * u
    out[has] = at[has] + b[has, None] * right[has]
    return out


@dataclass(frozen=True, eq=False)
class RoundaboutPaths:
    """Per robot, the shortest path from its start to its goal keeping a disc on its left.

    Each path is a segment ``s -> t1`` tangent to the circle of centre ``m``
    and radius ``rho``, the counter-clockwise arc of that circle from ``t1``
    (angle ``phi``) through ``sweep`` rad to ``t2``, and the tangent segment
    ``t2 -> g``. Arc length ``sigma`` runs from 0 at ``s`` to ``length`` at
    ``g``. Rows with ``active`` False have no path.

    Attributes
    ----------
    active : (N,) bool
    start, goal, centre, t1, t2 : (N, 2) arrays, m
    radius, phi, sweep : (N,) arrays, m, rad, rad
    l1, arc, l2 : (N,) arrays, m
        Lengths of the three pieces.
    """

    active: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    t1: np.ndarray
    t2: np.ndarray
    phi: np.ndarray
    sweep: np.ndarray
    l1: np.ndarray
    arc: np.ndarray
    l2: np.ndarray

    @property
    def length(self) -> np.ndarray:
        """(N,) path lengths, m."""
        return self.l1 + self.arc + self.l2

    def point(self, sigma: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(K, 2) points at arc length ``sigma`` (K,) of the paths ``rows`` (K,) int, m."""
        sg = np.ascontiguousarray(sigma, dtype=float).reshape(-1)
        idx = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1)
        return _path_points(sg, idx, *self._pieces())

    def project(self, p: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(K,) arc length of the point of each path ``rows`` closest to ``p`` (K, 2), m."""
        q = np.ascontiguousarray(p, dtype=float).reshape(-1, 2)
        idx = np.ascontiguousarray(rows, dtype=np.int64).reshape(-1)
        return _path_project(q, idx, self._angles(q, idx), *self._pieces())

    def advance(
        self, p: np.ndarray, active: np.ndarray, sigma: np.ndarray, targets: np.ndarray, reach: float
    ) -> np.ndarray:
        """Move followers on along their paths (in place); return the rows that reached their path's end.

        For every row ``i`` with ``active[i]``: ``sigma[i]`` becomes
        ``max(sigma[i], project(p[i]))`` (progress never goes back) and
        ``targets[i]`` the path point ``reach`` further on; a row whose
        ``sigma + reach`` reaches the path's length leaves the path
        (``active[i] = False``, ``targets[i] = NaN``).

        Parameters
        ----------
        p : (N, 2) array, m
        active : (N,) bool array, modified
        sigma : (N,) float array, m, modified
        targets : (N, 2) float array, m, modified
        reach : float, m

        Returns
        -------
        (D,) int array, the rows that left their paths
        """
        rows = np.flatnonzero(active)
        q = np.ascontiguousarray(p[rows], dtype=float)
        args = (q, rows, self._angles(q, rows), float(reach), active, sigma, targets, self._pieces())
        chunks = n_chunks(len(rows))
        left = _path_advance(*args) if chunks == 1 else _path_advance_threaded(*args, chunks)
        return rows[left]

    def remaining(
        self, p: np.ndarray, active: np.ndarray, sigma: np.ndarray, targets: np.ndarray, dist: np.ndarray
    ) -> np.ndarray:
        """``dist`` (N,) with each active row's replaced by ``length - sigma + |p - target|``, m (a new array)."""
        q = np.ascontiguousarray(p, dtype=float)
        return _path_remaining(q, active, sigma, targets, np.asarray(dist, dtype=float), self.l1, self.arc, self.l2)

    def _pieces(self) -> tuple:
        """The path arrays in the kernels' argument order."""
        return (self.start, self.t1, self.t2, self.goal, self.centre, self.radius, self.phi, self.sweep, self.l1,
                self.arc, self.l2)  # fmt: skip

    def _angles(self, q: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(K,) polar angles of points ``q`` (K, 2) about the centres of paths ``idx``, rad.

        numpy's arctan2 (SIMD on some CPUs) can differ from the scalar libm one
        by an ulp: the angles come from numpy, the rest from the kernels.
        """
        rel = q - self.centre[idx]
        return np.arctan2(rel[:, 1], rel[:, 0])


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
def _path_points(sigma, rows, s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2):
    """:meth:`RoundaboutPaths.point`, row by row with the array code's arithmetic."""
    out = np.empty((len(rows), 2))
    for k in range(len(rows)):
        out[k, 0], out[k, 1] = _point_one(rows[k], sigma[k], s, t1, t2, g, centre, radius, phi, l1, arc, l2)
    return out


@njit(cache=True, inline="always")
def _segment_projection(px, py, ax, ay, bx, by, offset):
    """(arc length, distance) of the point of segment a -> b closest to p."""
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    f = min(max(((px - ax) * ex + (py - ay) * ey) / (ee if ee > 0 else 1.0), 0.0), 1.0)
    return offset + f * np.sqrt(ee), np.hypot(px - (ax + f * ex), py - (ay + f * ey))


#: Relative margin (of the coordinates' magnitude) of :func:`_tangent_projection`'s decisions.
_ARC_MARGIN = 1e-9
#: Smallest margin it decides with (below, squares of the differences could lose digits to underflow), m.
_MIN_MARGIN = 1e-140
#: Largest distance it decides with (a smaller sum of squares cannot have overflowed), m.
_MAX_DISTANCE = 1e150


@njit(cache=True, inline="always")
def _tangent_projection(i, px, py, s, t1, t2, g, centre, radius, l1, arc):
    """``(True, arc length)`` if a tangent of path ``i`` is provably :func:`_project_one`'s answer, else ``(False, 0)``.

    :func:`_project_one` takes the nearest of three pieces by ``np.hypot``
    distances ``d1, d2, d3`` (first of equals). Here ``d1, d3`` are taken as
    ``sqrt(dx^2 + dy^2)`` (within two ulps of ``np.hypot``'s) and the arc's
    ``d2`` by its lower bound ``| |p - c| - rho |`` (no point of the circle is
    nearer, the triangle inequality; the arc's point as computed there is on it
    to a few ulps of the coordinates' magnitude ``S``). When the tangents
    differ by more than ``1e-9 S`` and the nearer one beats the bound by as
    much, every comparison of :func:`_project_one` comes out the same, so its
    arc length is returned without a ``hypot``, cosine or sine (most robots on
    a roundabout path are on a tangent: 98 % at 10,000 random robots). The arc
    lengths are :func:`_segment_projection`'s arithmetic.
    """
    cx, cy, rho = centre[i, 0], centre[i, 1], radius[i]
    margin = _ARC_MARGIN * (abs(px) + abs(py) + abs(cx) + abs(cy) + rho)
    if not margin >= _MIN_MARGIN:  # also NaN
        return False, 0.0
    ax, ay, bx, by = s[i, 0], s[i, 1], t1[i, 0], t1[i, 1]
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    f = min(max(((px - ax) * ex + (py - ay) * ey) / (ee if ee > 0 else 1.0), 0.0), 1.0)
    qx, qy = px - (ax + f * ex), py - (ay + f * ey)
    d1 = np.sqrt(qx * qx + qy * qy)
    s1 = 0.0 + f * np.sqrt(ee)  # _segment_projection's offset 0.0 (which also turns -0.0 into 0.0)
    ax, ay, bx, by = t2[i, 0], t2[i, 1], g[i, 0], g[i, 1]
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    f = min(max(((px - ax) * ex + (py - ay) * ey) / (ee if ee > 0 else 1.0), 0.0), 1.0)
    qx, qy = px - (ax + f * ex), py - (ay + f * ey)
    d3 = np.sqrt(qx * qx + qy * qy)
    s3 = (l1[i] + arc[i]) + f * np.sqrt(ee)
    rx, ry = px - cx, py - cy
    bound = abs(np.sqrt(rx * rx + ry * ry) - rho)
    if not (d1 < _MAX_DISTANCE and d3 < _MAX_DISTANCE and bound < _MAX_DISTANCE):  # also NaN; no square overflowed
        return False, 0.0
    if not (abs(d1 - d3) > margin and min(d1, d3) + margin < bound):
        return False, 0.0
    return True, (s1 if d1 < d3 else s3)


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


@njit(cache=True)
def _path_project(p, rows, angle, s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2):
    """:meth:`RoundaboutPaths.project`, row by row with the array code's arithmetic.

    ``angle`` (K,): the polar angle of each point about its path's centre, rad.
    """
    out = np.empty(len(rows))
    for k in range(len(rows)):
        i = rows[k]
        decided, sg = _tangent_projection(i, p[k, 0], p[k, 1], s, t1, t2, g, centre, radius, l1, arc)
        if not decided:
            sg = _project_one(i, p[k, 0], p[k, 1], angle[k], s, t1, t2, g, centre, radius, phi, sweep, l1, arc)
        out[k] = sg
    return out


@njit(cache=True, inline="always")
def _advance_range(lo, hi, p, rows, angle, reach, active, sigma, targets, left, pieces):
    """:meth:`RoundaboutPaths.advance` for rows ``rows[lo:hi]``; ``left[k]``: row ``rows[k]`` left its path."""
    s, t1, t2, g, centre, radius, phi, sweep, l1, arc, l2 = pieces
    for k in range(lo, hi):
        i = rows[k]
        decided, proj = _tangent_projection(i, p[k, 0], p[k, 1], s, t1, t2, g, centre, radius, l1, arc)
        if not decided:  # the arc may be nearest: all three pieces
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


@njit(cache=True)
def _path_advance(p, rows, angle, reach, active, sigma, targets, pieces):
    """:meth:`RoundaboutPaths.advance` for rows ``rows`` at points ``p`` (K, 2); (K,) bool: left the path."""
    left = np.empty(len(rows), dtype=np.bool_)
    _advance_range(0, len(rows), p, rows, angle, reach, active, sigma, targets, left, pieces)
    return left


@njit(cache=True, parallel=True)
def _path_advance_threaded(p, rows, angle, reach, active, sigma, targets, pieces, chunks):
    """:func:`_path_advance` over ``chunks`` contiguous blocks of rows, one per thread."""
    left = np.empty(len(rows), dtype=np.bool_)
    n = len(rows)
    for c in prange(chunks):
        lo, hi = c * n // chunks, (c + 1) * n // chunks
        _advance_range(lo, hi, p, rows, angle, reach, active, sigma, targets, left, pieces)
    return left


@njit(cache=True)
def _path_remaining(p, active, sigma, targets, dist, l1, arc, l2):
    out = dist.copy()
    for i in range(len(out)):
        if active[i]:
            dx = p[i, 0] - targets[i, 0]
            dy = p[i, 1] - targets[i, 1]
            out[i] = (l1[i] + arc[i] + l2[i] - sigma[i]) + np.sqrt(dx * dx + dy * dy)
    return out


def roundabout_paths(
    starts: np.ndarray,
    goals: np.ndarray,
    via: np.ndarray,
    radius_scale: float = 1.0,
    max_radius_fraction: float = 0.9,
) -> RoundaboutPaths:
    """Roundabout paths around the crowd points found by :func:`via_points`.

    A via point ``v_i = q_i + b_i right(u_i)`` names the crowd point ``q_i``
    (on the straight path, where ``K_i`` robots would meet) and the radius
    ``b_i = K_i c / (2 pi)`` of a circle on which they pass side by side.
    Instead of the polyline ``s -> v -> g`` (whose segments cut inside that
    circle, to ``b D / sqrt(D^2 + 4 b^2)`` from ``q`` for a travel distance
    ``D``, where the ring is denser than ``c``), each robot follows the
    shortest path from ``s`` to ``g`` that keeps the disc of radius
    ``rho_i = radius_scale * b_i`` around ``q_i`` on its left: a tangent, a
    counter-clockwise arc, a tangent (every robot drives round the same way:
    a roundabout). On a symmetric ring the paths are rotated copies of one
    another, so robots moving along them at one speed stay a regular polygon
    of radius at least ``rho``, spaced ``2 pi rho / K`` apart; the length is
    ``2 sqrt(R^2 - rho^2) + rho (pi - 2 acos(rho / R))`` for a ring of radius
    ``R`` (1.21 ``2R`` at ``rho = 0.64 R``). ``rho`` is capped at
    ``max_radius_fraction`` of the distance from ``q_i`` to the start and to
    the goal.

    Parameters
    ----------
    starts, goals : (N, 2) arrays, m
    via : (N, 2) array, m
        Via points of :func:`via_points` (NaN rows: no path).
    radius_scale : float
    max_radius_fraction : float in (0, 1)

    Returns
    -------
    RoundaboutPaths
    """
    s = np.asarray(starts, dtype=float)
    g = np.asarray(goals, dtype=float)
    v = np.asarray(via, dtype=float)
    n = len(s)
    rel = g - s
    length = np.hypot(rel[:, 0], rel[:, 1])
    active = np.isfinite(v[:, 0]) & (length > 0)
    u = rel / np.where(length > 0, length, 1.0)[:, None]
    right = np.column_stack([u[:, 1], -u[:, 0]])
    w = np.where(active[:, None], v - s, 0.0)
    along = np.einsum("ij,ij->i", w, u)
    b = np.maximum(np.einsum("ij,ij->i", w, right), 0.0)
    m = s + along[:, None] * u
    ds = np.hypot(*(s - m).T)
    dg = np.hypot(*(g - m).T)
    rho = np.where(active, np.minimum(radius_scale * b, max_radius_fraction * np.minimum(ds, dg)), 0.0)
    # m lies on the segment s -> g: s is at angle theta, g at theta + pi seen from m.
    theta = np.arctan2(-u[:, 1], -u[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        a_s = np.where(rho > 0, np.arccos(np.clip(rho / np.where(ds > 0, ds, 1.0), -1.0, 1.0)), np.pi / 2)
        a_g = np.where(rho > 0, np.arccos(np.clip(rho / np.where(dg > 0, dg, 1.0), -1.0, 1.0)), np.pi / 2)
    phi = theta + a_s  # counter-clockwise tangent point seen from the start
    sweep = np.maximum(np.pi - a_s - a_g, 0.0)
    t1 = m + rho[:, None] * np.column_stack([np.cos(phi), np.sin(phi)])
    t2 = m + rho[:, None] * np.column_stack([np.cos(phi + sweep), np.sin(phi + sweep)])
    l1 = np.where(active, np.sqrt(np.maximum(ds * ds - rho * rho, 0.0)), 0.0)
    l2 = np.where(active, np.sqrt(np.maximum(dg * dg - rho * rho, 0.0)), 0.0)
    arc = np.where(active, rho * sweep, 0.0)
    if n == 0:
        active = np.zeros(0, dtype=bool)
    return RoundaboutPaths(
        active=active, start=s, goal=g, centre=m, radius=rho, t1=t1, t2=t2, phi=phi, sweep=sweep, l1=l1, arc=arc, l2=l2
    )


@njit(cache=True)
def _carrot_kernel(p, nominal, rows, reach, out):
    for i in range(p.shape[0]):
        if rows[i]:
            rx, ry = nominal[i, 0] - p[i, 0], nominal[i, 1] - p[i, 1]
            d = np.hypot(rx, ry)
            scale = reach / (d if d > 0 else 1.0) if d > reach else 1.0
            out[i, 0] = p[i, 0] + rx * scale
            out[i, 1] = p[i, 1] + ry * scale
        else:
            out[i, 0], out[i, 1] = nominal[i, 0], nominal[i, 1]


def carrot_targets(positions: np.ndarray, nominal: np.ndarray, rows: np.ndarray, reach: float) -> np.ndarray:
    """Targets of robots ``rows`` pulled to at most ``reach`` from them along ``nominal - p``; others ``nominal``.

    Parameters
    ----------
    positions, nominal : (N, 2) arrays, m
    rows : (N,) bool array
    reach : float, m

    Returns
    -------
    (N, 2) new array, m
    """
    p = np.ascontiguousarray(positions, dtype=float)
    out = np.empty_like(p)
    _carrot_kernel(p, np.ascontiguousarray(nominal, dtype=float), np.ascontiguousarray(rows), float(reach), out)
    return out


@njit(cache=True)
def _passed_kernel(p, via, goal, active, reach):
    done = np.zeros(p.shape[0], dtype=np.bool_)
    for i in range(p.shape[0]):
        if active[i]:
            mx, my = via[i, 0], via[i, 1]
            dx, dy = p[i, 0] - mx, p[i, 1] - my
            past = dx * (goal[i, 0] - mx) + dy * (goal[i, 1] - my) >= 0  # beyond the line through m normal to m -> g
            done[i] = past or np.sqrt(dx * dx + dy * dy) <= reach
    return done


def passed_via_points(positions: np.ndarray, via: np.ndarray, goals: np.ndarray, active: np.ndarray, reach: float):
    """(N,) bool: ``active`` robots within ``reach`` of their via point or past it (towards their goal).

    Parameters
    ----------
    positions, via, goals : (N, 2) arrays, m
    active : (N,) bool array
    reach : float, m
    """
    return _passed_kernel(
        np.ascontiguousarray(positions, dtype=float),
        np.ascontiguousarray(via, dtype=float),
        np.ascontiguousarray(goals, dtype=float),
        np.ascontiguousarray(active),
        float(reach),
    )
