"""Via points on a shell round predicted crowds (3D): a symmetric swarm crosses without stalling.

When many robots fly straight at one point (an antipodal sphere swap, RVO2-3D's
``Sphere`` example) they meet there at once, stop on the faces of their cells
and wait for the right-hand rule. The 2D navigation layer offsets such robots
to a via point beside the crowd point
(:func:`bvcnav.navigation.flow.via_points`): ``K`` robots pass a point side by
side on a circle of circumference ``K c``. In space they can pass it side by
side on a *sphere* round it, so a robot predicted to meet
``K_i >= max(min_crowd, SHELL_MIN_CROWD)`` robots (itself included) within
``c`` of its position ``q_i(t_i)`` at the time ``t_i`` of the largest such
crowd gets the via point

    ``q_i(t_i) + b_i t_i``,  ``b_i = c sqrt(K_i / (0.8 * 4 pi))``,

the sphere on which each of ``K_i`` robots has an area ``1.25 c^2`` (70 % of the
densest packing of discs of diameter ``c``), ``b_i`` at most
``max_offset_fraction`` of the robot's travel distance. ``t_i`` is a unit
vector normal to the robot's heading ``u_i``. Turning every robot to its right
about one axis (the 2D rule lifted to 3D) would send them all through one ring
round that axis (a tangent field on a sphere must vanish somewhere), so the
directions are spread over the whole circle of normals instead: the angle of
``t_i`` in a basis of the plane normal to the axis ``+-u_i`` is a fixed
scrambling of that axis. Robots on one axis flying opposite ways (a head-on
pair) get opposite ``t_i`` and pass on opposite sides. The directions depend
only on the headings, so the via points scale with the scene.

Targets only: the controllers still move every robot inside its buffered
Voronoi cell (Zhou et al. 2017, Theorem 1), whatever the via points are.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["via_points_3d", "spread_normals", "SHELL_MIN_CROWD"]

#: Share of the densest packing of the crowd's sphere (module docstring).
_SHELL_DENSITY = 0.8
#: Irrational frequencies that scramble an axis into an angle (any fixed ones do).
_SCRAMBLE = np.array([0.7548776662466927, 0.5698402909980532, 0.4142135623730950]) * 1.0e4


def spread_normals(u: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors normal to the unit headings ``u`` (N, 3), odd in ``u``.

    The axis ``v = +-u`` is folded to the upper half-space (``v_z > 0``, then
    ``v_y > 0``, then ``v_x > 0``); the normal is ``cos a e1 + sin a e2`` in a
    basis ``(e1, e2)`` of the plane normal to ``v`` with ``a`` a scrambling of
    ``v``, times the sign of the fold, so ``spread_normals(-u) = -spread_normals(u)``.
    """
    u = np.asarray(u, dtype=float)
    flip = (u[:, 2] < 0) | ((u[:, 2] == 0) & ((u[:, 1] < 0) | ((u[:, 1] == 0) & (u[:, 0] < 0))))
    sign = np.where(flip, -1.0, 1.0)
    v = u * sign[:, None]
    ref = np.where((np.abs(v[:, 2]) < 0.9)[:, None], np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    e1 = np.cross(v, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(v, e1)
    a = 2.0 * math.pi * np.mod(v @ _SCRAMBLE, 1.0)
    return sign[:, None] * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)


#: The smallest crowd whose shell radius reaches one clearance (``ceil(0.8 * 4 pi)``): smaller
#: crowds pass in contact anyway, and an offset below one clearance only disturbs their lanes.
SHELL_MIN_CROWD = math.ceil(_SHELL_DENSITY * 4.0 * math.pi)


def via_points_3d(
    starts: np.ndarray,
    goals: np.ndarray,
    speed: float,
    clearance: float,
    min_crowd: int,
    max_offset_fraction: float = 0.5,
    downwash: float = 1.0,
) -> np.ndarray:
    """Via points on a shell round the crowds that straight-line motion would form.

    Every robot is predicted to fly straight to its goal at ``speed``
    (``q_i(t) = s_i + min(speed t, |g_i - s_i|) u_i``), sampled every
    ``clearance / (2 speed)`` so that no robot passes a point between two
    samples unseen; ``K_i`` is the largest number of robots within
    ``clearance`` of ``q_i(t)`` over the samples (module docstring). Distances,
    the shell and its normals are taken with heights divided by ``downwash``,
    the metric of the cells (:func:`bvcnav.space3d.cells.scale_z`).

    Parameters
    ----------
    starts, goals : (N, 3) arrays, m
    speed : float, m/s
    clearance : float, m
    min_crowd : int
        At least :data:`SHELL_MIN_CROWD` is used.
    max_offset_fraction : float
    downwash : float

    Returns
    -------
    (N, 3) array, m; NaN rows for robots without a via point
    """
    squash = np.array([1.0, 1.0, 1.0 / float(downwash)])
    s = np.asarray(starts, dtype=float) * squash
    g = np.asarray(goals, dtype=float) * squash
    min_crowd = max(int(min_crowd), SHELL_MIN_CROWD)
    n = len(s)
    out = np.full((n, 3), np.nan)
    rel = g - s
    length = np.linalg.norm(rel, axis=1)
    if n < max(min_crowd, 2) or length.max(initial=0.0) <= 0:
        return out
    u = rel / np.where(length > 0, length, 1.0)[:, None]
    real = np.linalg.norm(rel / squash, axis=1)  # travel distances in metres, for the speed
    frac = np.divide(speed, real, out=np.zeros(n), where=real > 0)  # share of the trip per second
    dt = clearance / (2.0 * speed)
    best = np.zeros(n, dtype=np.int64)
    when = np.zeros(n)
    for t in np.arange(1, math.ceil(real.max() / speed / dt)) * dt:  # one k-d tree per sample time
        q = s + (np.minimum(frac * t, 1.0) * length)[:, None] * u
        count = cKDTree(q).query_ball_point(q, clearance, return_length=True)
        more = count > best
        best = np.where(more, count, best)
        when = np.where(more, t, when)
    has = (best >= min_crowd) & (length > 0)
    b = np.minimum(clearance * np.sqrt(best / (_SHELL_DENSITY * 4.0 * math.pi)), max_offset_fraction * length)
    at = s + (np.minimum(frac * when, 1.0) * length)[:, None] * u
    out[has] = (at[has] + b[has, None] * spread_normals(u[has])) / squash
    return out
