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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

__all__ = [
    "RoundaboutPaths",
    "first_conflict_times",
    "right_offset_angles",
    "right_offset_angles_until",
    "roundabout_paths",
    "via_points",
]


def first_conflict_times(d: np.ndarray, r: np.ndarray, clearance: float, horizon: float) -> np.ndarray:
    """First time ``t in [0, horizon]`` with ``|d + t r| < clearance`` (``inf`` if none).

    Parameters
    ----------
    d : (..., 2) array, m
        Relative positions ``p_j - p_i``.
    r : (..., 2) array, m per step
        Relative velocities ``w_j - w_i``.
    clearance : float, m
    horizon : float, steps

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


@njit(cache=True)
def _offset_kernel(p, steps, vel, idx, nb, valid, cos_a, sin_a, c2, horizon, choice):
    """Per active robot: index of the smallest conflict-free angle, else of the latest conflict.

    The loops of :func:`first_conflict_times` over angles and neighbours, with
    the same arithmetic; compiled because they run every step for every robot.
    """
    n_active, k_max = nb.shape
    for m in range(n_active):
        i = idx[m]
        sx, sy = steps[i, 0], steps[i, 1]
        best, best_t, chosen = 0, -1.0, -1
        for a in range(len(cos_a)):
            cx = cos_a[a] * sx + sin_a[a] * sy  # R(-a) s_i
            cy = -sin_a[a] * sx + cos_a[a] * sy
            t_min = np.inf
            for k in range(k_max):
                if not valid[m, k]:
                    continue
                j = nb[m, k]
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
            if t_min > horizon:
                chosen = a
                break
            if t_min > best_t:  # ties: the smallest angle
                best, best_t = a, t_min
        choice[m] = chosen if chosen >= 0 else best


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

    Returns
    -------
    (N,) array, rad (>= 0, clockwise)
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    out = np.zeros(n)
    idx = np.flatnonzero(active)
    if len(idx) == 0 or n < 2:
        return out
    k = min(k_neighbours, n - 1)
    speed = float(np.linalg.norm(steps[idx], axis=1).max(initial=0.0))
    vmax = float(np.linalg.norm(velocities, axis=1).max(initial=0.0))
    reach = clearance + horizon * (speed + vmax)
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    dist, nb = tree.query(p[idx], k=k + 1, distance_upper_bound=reach)
    dist, nb = dist[:, 1:], nb[:, 1:]  # column 0 is the robot itself
    valid = np.isfinite(dist)
    nb = np.where(valid, nb, 0)
    angles = np.linspace(0.0, max_angle, n_angles + 1)  # (C,)
    choice = np.empty(len(idx), dtype=np.int64)
    _offset_kernel(
        p,
        np.ascontiguousarray(steps, dtype=float),
        np.ascontiguousarray(velocities, dtype=float),
        idx.astype(np.int64),
        np.ascontiguousarray(nb, dtype=np.int64),
        np.ascontiguousarray(valid),
        np.cos(angles),
        np.sin(angles),
        float(clearance) ** 2,
        float(horizon),
        choice,
    )
    out[idx] = angles[choice]
    return out


@njit(cache=True)
def _offset_kernel_until(p, steps, vel, idx, nb, valid, cos_a, sin_a, c2, horizons, choice):
    """:func:`_offset_kernel` with a horizon per active robot (``horizons[m]``, steps)."""
    n_active, k_max = nb.shape
    for m in range(n_active):
        i = idx[m]
        horizon = horizons[m]
        sx, sy = steps[i, 0], steps[i, 1]
        best, best_t, chosen = 0, -1.0, -1
        for a in range(len(cos_a)):
            cx = cos_a[a] * sx + sin_a[a] * sy  # R(-a) s_i
            cy = -sin_a[a] * sx + cos_a[a] * sy
            t_min = np.inf
            for k in range(k_max):
                if not valid[m, k]:
                    continue
                j = nb[m, k]
                dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
                rx, ry = vel[j, 0] - cx, vel[j, 1] - cy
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
                t_min = min(t_min, t)
            if t_min > horizon:
                chosen = a
                break
            if t_min > best_t:
                best, best_t = a, t_min
        choice[m] = chosen if chosen >= 0 else best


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
    clearance, max_angle, n_angles, k_neighbours
        As for :func:`right_offset_angles`.

    Returns
    -------
    (N,) array, rad (>= 0, clockwise)
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    out = np.zeros(n)
    idx = np.flatnonzero(active)
    if len(idx) == 0 or n < 2:
        return out
    h = np.asarray(horizons, dtype=float)[idx]
    k = min(k_neighbours, n - 1)
    speed = float(np.linalg.norm(np.asarray(steps)[idx], axis=1).max(initial=0.0))
    vmax = float(np.linalg.norm(velocities, axis=1).max(initial=0.0))
    reach = clearance + float(h.max(initial=0.0)) * (speed + vmax)
    dist, nb = cKDTree(p).query(p[idx], k=k + 1, distance_upper_bound=reach)
    dist, nb = dist[:, 1:], nb[:, 1:]  # column 0 is the robot itself
    valid = np.isfinite(dist)
    nb = np.where(valid, nb, 0)
    angles = np.linspace(0.0, max_angle, n_angles + 1)
    choice = np.empty(len(idx), dtype=np.int64)
    _offset_kernel_until(
        p,
        np.ascontiguousarray(steps, dtype=float),
        np.ascontiguousarray(velocities, dtype=float),
        idx.astype(np.int64),
        np.ascontiguousarray(nb, dtype=np.int64),
        np.ascontiguousarray(valid),
        np.cos(angles),
        np.sin(angles),
        float(clearance) ** 2,
        np.ascontiguousarray(h),
        choice,
    )
    out[idx] = angles[choice]
    return out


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
    for t in times:
        q = s + np.minimum(speed * t, length)[:, None] * u
        moving = speed * t < length  # robots already home are not part of a crossing crowd
        count = cKDTree(q[moving]).query_ball_point(q, clearance, return_length=True)
        better = moving & (count > best)
        best = np.where(better, count, best)
        when = np.where(better, t, when)
    has = best >= min_crowd
    b = np.minimum(best * clearance / (2 * np.pi), max_offset_fraction * length)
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
        sg = np.clip(sigma, 0.0, self.length[rows])
        l1, arc = self.l1[rows], self.arc[rows]
        s, t1, t2, g = self.start[rows], self.t1[rows], self.t2[rows], self.goal[rows]
        f1 = np.where(l1 > 0, sg / np.where(l1 > 0, l1, 1.0), 1.0)[:, None]
        on1 = s + np.minimum(f1, 1.0) * (t1 - s)
        rho = self.radius[rows]
        ang = self.phi[rows] + np.where(rho > 0, (sg - l1) / np.where(rho > 0, rho, 1.0), 0.0)
        on_arc = self.centre[rows] + rho[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        l2 = self.l2[rows]
        f2 = np.where(l2 > 0, (sg - l1 - arc) / np.where(l2 > 0, l2, 1.0), 1.0)[:, None]
        on2 = t2 + np.clip(f2, 0.0, 1.0) * (g - t2)
        out = np.where((sg <= l1)[:, None], on1, np.where((sg <= l1 + arc)[:, None], on_arc, on2))
        return out

    def project(self, p: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """(K,) arc length of the point of each path ``rows`` closest to ``p`` (K, 2), m."""

        def on_segment(a, b, offset):
            e = b - a
            ee = np.einsum("ij,ij->i", e, e)
            f = np.clip(np.einsum("ij,ij->i", p - a, e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
            q = a + f[:, None] * e
            return offset + f * np.sqrt(ee), np.hypot(*(p - q).T)

        s1, d1 = on_segment(self.start[rows], self.t1[rows], 0.0)
        l1, arc = self.l1[rows], self.arc[rows]
        s3, d3 = on_segment(self.t2[rows], self.goal[rows], l1 + arc)
        rel = p - self.centre[rows]
        da = np.mod(np.arctan2(rel[:, 1], rel[:, 0]) - self.phi[rows], 2 * np.pi)
        sweep = self.sweep[rows]
        # angles beyond the sweep: the nearer end of the arc
        da = np.where(da <= sweep, da, np.where(da - sweep < 2 * np.pi - da, sweep, 0.0))
        rho = self.radius[rows]
        q = self.centre[rows] + rho[:, None] * np.column_stack(
            [np.cos(self.phi[rows] + da), np.sin(self.phi[rows] + da)]
        )
        s2, d2 = l1 + rho * da, np.hypot(*(p - q).T)
        best = np.argmin(np.column_stack([d1, d2, d3]), axis=1)
        return np.choose(best, [s1, s2, s3])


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
