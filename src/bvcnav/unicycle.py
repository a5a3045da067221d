"""Unicycle (differential-drive) kinematics: exact arcs over a step, limits, arc-in-cell tests.

Notation (all robots at once, arrays of length N)::

    state   (x, y, theta)         m, m, rad (theta from the x axis, CCW)
    input   (v, omega)            m/s, rad/s, constant over a step of dt s
    x' = v cos theta,  y' = v sin theta,  theta' = omega

With constant inputs the robot traces a circular arc of radius ``v / omega``
(a segment when ``omega = 0``). Integrated exactly over ``s`` seconds, with
``phi = omega s`` the heading change, the displacement is the chord

    dp(s) = v s sinc(phi / 2) (cos(theta + phi/2), sin(theta + phi/2)),
    sinc(u) = sin(u) / u,

which is exact for every ``omega`` and has no ``1 / omega`` cancellation
(Euler integration, ``dp = v s (cos theta, sin theta)``, leaves the arc).

**Arc against a half-plane.** For a unit normal ``n`` the function
``f(s) = n . dp(s)`` on ``[0, T]`` has ``f'(s) = v n . (cos psi, sin psi)``,
``psi = theta + omega s``: its interior extrema are where the tangent is
perpendicular to ``n``. Writing ``n = (cos a, sin a)``, ``f'`` falls through
zero (a maximum) at ``psi* = a + sgn(v) sgn(omega) pi / 2`` (mod 2 pi),
reached first at ``s* = (sgn(omega) (psi* - theta) mod 2 pi) / |omega|``. So

    max_{s in [0, T]} n . dp(s) = max(0, f(T), f(s*) if s* <= T),

three chord evaluations per half-plane: an exact test of the whole swept
arc against a convex cell ``{p : n_k . (p - v_k) <= 0}`` (Zhou et al. 2017,
Lemma 1 then holds at every instant of the step, not only at its end).
The arc through ``(s v, s omega)`` for ``s`` in [0, 1] is a prefix of the
arc through ``(v, omega)``, so "inside" is monotone in that scale and a
bisection on it finds the longest safe prefix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .validation import as_points

__all__ = [
    "UnicycleLimits",
    "arc_cell_violation",
    "arc_points",
    "clip_commands",
    "integrate",
    "wrap_angle",
]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class UnicycleLimits:
    """Input limits of a differential-drive robot.

    Attributes
    ----------
    max_speed : float or (N,) array, m/s
        ``|v| <= max_speed``.
    max_turn_rate : float, rad/s
        ``|omega| <= max_turn_rate``.
    max_accel : float or None, m/s^2
        ``|v - v_prev| <= max_accel * dt`` (None: unlimited).
    max_turn_accel : float or None, rad/s^2
        ``|omega - omega_prev| <= max_turn_accel * dt`` (None: unlimited).
    reverse : bool
        Whether ``v < 0`` is allowed.
    """

    max_speed: float | np.ndarray
    max_turn_rate: float
    max_accel: float | None = None
    max_turn_accel: float | None = None
    reverse: bool = False

    def speed_cap(self, dt: float) -> np.ndarray | float:
        """Largest ``|v|`` from which a stop is one step away: ``min(max_speed, max_accel dt)``.

        With a deceleration limit, a robot whose cell shrinks to its own
        position must still be able to stop (turning in place never moves the
        centre). One-step cells promise nothing about the next cell, so a
        braking manoeuvre longer than one step cannot be kept inside them;
        capping the speed at ``max_accel dt`` makes ``v = 0`` always
        reachable, so every shortening of an arc (down to a stop) stays
        within the acceleration limit.
        """
        if self.max_accel is None:
            return self.max_speed
        return np.minimum(self.max_speed, self.max_accel * dt)


def wrap_angle(a):
    """Angles wrapped to ``[-pi, pi)`` rad (array_like in, float64 array out)."""
    a = np.asarray(a, dtype=float)
    return (a + math.pi) % _TWO_PI - math.pi


def _as_vector(value, name: str, n: int) -> np.ndarray:
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {a.dtype}")
    a = np.array(np.broadcast_to(a, (n,)) if a.ndim == 0 else a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},) (one per robot), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: must be finite (got NaN or inf)")
    return a


def clip_commands(v, omega, limits: UnicycleLimits, dt: float, v_prev=None, omega_prev=None):
    """Commands clipped to the speed, turn-rate and (optional) acceleration limits.

    The speed limit is :meth:`UnicycleLimits.speed_cap` (``max_speed``, or
    ``max_accel dt`` if smaller: a stop is always one step away).

    Parameters
    ----------
    v, omega : (N,) array_like, m/s and rad/s
    limits : UnicycleLimits
    dt : float, s
    v_prev, omega_prev : (N,) array_like, optional
        Last step's commands (needed for the acceleration limits).

    Returns
    -------
    v, omega : (N,) float64 arrays
    """
    v = np.array(v, dtype=float)
    w = np.array(omega, dtype=float)
    vmax = np.broadcast_to(np.asarray(limits.speed_cap(dt), dtype=float), v.shape)
    lo = -vmax if limits.reverse else np.zeros_like(vmax)
    if limits.max_accel is not None and v_prev is not None:
        vp = np.asarray(v_prev, dtype=float)
        v = np.clip(v, vp - limits.max_accel * dt, vp + limits.max_accel * dt)
    if limits.max_turn_accel is not None and omega_prev is not None:
        wp = np.asarray(omega_prev, dtype=float)
        w = np.clip(w, wp - limits.max_turn_accel * dt, wp + limits.max_turn_accel * dt)
    return np.clip(v, lo, vmax), np.clip(w, -limits.max_turn_rate, limits.max_turn_rate)


@njit(cache=True, inline="always")
def _sinc(u):
    if abs(u) < 1e-4:
        return 1.0 - u * u / 6.0
    return math.sin(u) / u


@njit(cache=True, inline="always")
def _chord(theta, v, w, s):
    """Displacement (dx, dy) after s seconds of (v, w) from heading theta: exact."""
    half = 0.5 * w * s
    length = v * s * _sinc(half)
    return length * math.cos(theta + half), length * math.sin(theta + half)


@njit(cache=True)
def _integrate_kernel(p, theta, v, w, dt, out_p, out_theta):
    for i in range(p.shape[0]):
        dx, dy = _chord(theta[i], v[i], w[i], dt)
        out_p[i, 0] = p[i, 0] + dx
        out_p[i, 1] = p[i, 1] + dy
        out_theta[i] = theta[i] + w[i] * dt


def integrate(positions, headings, v, omega, dt: float):
    """Exact unicycle step with constant ``(v, omega)`` over ``dt``.

    Parameters
    ----------
    positions : (N, 2) array_like, m
    headings : (N,) array_like, rad
    v, omega : (N,) array_like (or scalars), m/s and rad/s
    dt : float, s

    Returns
    -------
    positions : (N, 2) float64 array, m
    headings : (N,) float64 array, rad, wrapped to ``[-pi, pi)``

    Examples
    --------
    A quarter circle of radius 1 m from the origin, heading +x, turning left:

    >>> import numpy as np
    >>> p, th = integrate([[0.0, 0.0]], [0.0], [np.pi / 2], [np.pi / 2], 1.0)
    >>> np.round(p, 12).tolist(), float(np.round(th[0], 12))
    ([[1.0, 1.0]], 1.570796326795)
    """
    p = as_points(positions, "positions")
    n = len(p)
    th = _as_vector(headings, "headings", n)
    vv = _as_vector(v, "v", n)
    ww = _as_vector(omega, "omega", n)
    out_p = np.empty_like(p)
    out_th = np.empty(n)
    _integrate_kernel(p, th, vv, ww, float(dt), out_p, out_th)
    return out_p, wrap_angle(out_th)


def arc_points(positions, headings, v, omega, dt: float, samples: int = 33) -> np.ndarray:
    """Points along each robot's arc at ``samples`` equally spaced times in ``[0, dt]``.

    Returns
    -------
    (N, samples, 2) float64 array, m
    """
    p = as_points(positions, "positions")
    n = len(p)
    th = _as_vector(headings, "headings", n)[:, None]
    vv = _as_vector(v, "v", n)[:, None]
    ww = _as_vector(omega, "omega", n)[:, None]
    s = np.linspace(0.0, float(dt), int(samples))[None, :]
    half = 0.5 * ww * s
    small = np.abs(half) < 1e-4
    sinc = np.where(small, 1.0 - half * half / 6.0, np.sin(half) / np.where(small, 1.0, half))
    length = vv * s * sinc
    return p[:, None, :] + np.stack([length * np.cos(th + half), length * np.sin(th + half)], axis=-1)


@njit(cache=True)
def _arc_max_along(nx, ny, theta, v, w, dt):
    """max over s in [0, dt] of n . dp(s) for one unit normal (module docstring)."""
    dx, dy = _chord(theta, v, w, dt)
    best = max(0.0, nx * dx + ny * dy)
    if w != 0.0 and v != 0.0:
        sv = 1.0 if v > 0.0 else -1.0
        sw = 1.0 if w > 0.0 else -1.0
        psi = math.atan2(ny, nx) + sv * sw * 0.5 * math.pi
        s_star = ((sw * (psi - theta)) % _TWO_PI) / abs(w)
        if s_star < dt:
            dx, dy = _chord(theta, v, w, s_star)
            best = max(best, nx * dx + ny * dy)
    return best


@njit(cache=True)
def arc_violation_one(vertices, a, k, px, py, theta, v, w, dt):
    """Largest signed distance (m) outside cell ``vertices[a:a+k]`` (CCW) along one arc.

    Edges shorter than 1e-12 m are skipped (no meaningful normal; their
    neighbours bound the cell there). Returns ``-inf`` for no usable edge.
    """
    worst = -np.inf
    for e in range(k):
        x0 = vertices[a + e, 0]
        y0 = vertices[a + e, 1]
        x1 = vertices[a + (e + 1) % k, 0]
        y1 = vertices[a + (e + 1) % k, 1]
        ex = x1 - x0
        ey = y1 - y0
        length = math.sqrt(ex * ex + ey * ey)
        if length < 1e-12:
            continue
        nx = ey / length  # outward normal of a CCW edge
        ny = -ex / length
        base = nx * (px - x0) + ny * (py - y0)  # local frame: no cancellation far from the origin
        worst = max(worst, base + _arc_max_along(nx, ny, theta, v, w, dt))
    return worst


@njit(cache=True)
def _arc_violation_kernel(vertices, offsets, p, theta, v, w, dt, out):
    for i in range(p.shape[0]):
        a = offsets[i]
        k = offsets[i + 1] - a
        out[i] = arc_violation_one(vertices, a, k, p[i, 0], p[i, 1], theta[i], v[i], w[i], dt) if k >= 3 else np.inf


def arc_cell_violation(cells, positions, headings, v, omega, dt: float) -> np.ndarray:
    """Exact largest distance each robot's swept arc goes outside its cell.

    Parameters
    ----------
    cells : Cells
        One convex cell per robot (CCW vertices).
    positions : (N, 2) array_like, m
    headings : (N,) array_like, rad
    v, omega : (N,) array_like, m/s and rad/s
    dt : float, s

    Returns
    -------
    (N,) float64 array, m
        ``<= 0``: the whole arc is in the cell; ``inf`` for an empty cell.

    Examples
    --------
    A left turn of radius 1 m: after half a circle it is 2 m above its start,
    1 m beyond the top edge (y = 0.5) of a unit square it started on:

    >>> import numpy as np
    >>> from bvcnav.cells import Cells
    >>> sq = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    >>> cells = Cells(sq, np.array([0, 4]), np.zeros(2, np.int64), np.zeros(0, np.int64))
    >>> float(arc_cell_violation(cells, [[0.0, -0.4]], [0.0], [0.25], [1.0], 1.0)[0]) < 0
    True
    >>> float(np.round(arc_cell_violation(cells, [[0.0, -0.5]], [0.0], [np.pi], [np.pi], 1.0)[0], 9))
    1.0
    """
    from .cells import checked_cells

    p = as_points(positions, "positions")
    n = len(p)
    vertices, offsets = checked_cells(cells, "cells", n)
    out = np.empty(n)
    _arc_violation_kernel(
        vertices,
        offsets,
        p,
        _as_vector(headings, "headings", n),
        _as_vector(v, "v", n),
        _as_vector(omega, "omega", n),
        float(dt),
        out,
    )
    return out
