"""Buffered cells from each robot's own noisy, delayed, range-limited estimates.

Notation (robot ``i``, seen neighbour ``j``; see :mod:`bvcnav.sensing`)::

    d = p_j - p_i, D = |d|, n = d / D          true relative position
    d_hat = q_ij - p_hat_i = d + eps           what robot i believes; eps = e_ij - e_ii - (p_j(t) - p_j(t-k))
    D_hat = |d_hat|, n_hat = d_hat / D_hat
    s_i = max_speed_i * dt                     robot i moves at most s_i per step (every controller caps it)
    w_ij = k * s_j                             how far j can move during the delay of k steps

Robot i's constraint for j on its own displacement ``x_i`` (it moves by
``x_i`` from wherever it truly is), ``chi_ij >= |n - n_hat|``::

    n_hat . x_i + chi_ij |x_i| <= max(D_hat / 2 - (r_i + r_j) / 2 - kappa_ij, 0) - margin

Why it keeps the pair apart (derivation in ``docs/sensing.md``):
``n . x_i <= n_hat . x_i + |n - n_hat| |x_i| <= max(...)``. If the offset is
positive, ``kappa_ij >= (D_hat - D) / 2`` gives ``n . x_i <= D/2 - (r_i + r_j)/2``;
if it is clamped, ``n . x_i <= 0 <= D/2 - (r_i + r_j)/2`` since the pair is
apart now: a robot may always stay or back away, so crowds never freeze on
empty cells. Adding robot j's mirror inequality gives
``n . (x_i - x_j) <= D - r_i - r_j``, so ``|d + x_j - x_i| >= r_i + r_j``. A
true ``d`` in the disc of radius ``rho`` around ``d_hat`` is at most
``theta = asin(rho / D_hat)`` off in direction: ``chi = chi(rho / D_hat) =
2 sin(theta / 2)``, 2 when ``rho >= D_hat`` (then only ``x_i = 0`` is allowed).
Cells use the inner polygon of ``GAUGE_SIDES`` half-planes
``(n_hat + chi u_k / cos(pi / GAUGE_SIDES)) . x <= offset``.

``bounded`` (``|e| <= b``): ``rho = 2 b + w_ij``, ``kappa = rho / 2``: safe for
    every error in the bound.
``gaussian`` (estimates of robot k off by ``N(0, Sigma_k)``): ``S = Sigma_i + Sigma_j``,
    ``r_g = sqrt(2 lambda_max(S) ln(4 / delta))`` (``P(|g| > r_g) <= delta / 4``),
    ``rho = r_g + w``::

        kappa = Phi^-1(1 - delta/2) sqrt(v / 2) / 2 + w / 2 + chi r_g / 2
        v     = max n' S n over n within theta of n_hat

    the B-UAVC closed form for a half-plane (Zhu & Alonso-Mora 2022,
    ``Phi^-1(1 - delta') sqrt(n' S n)``) applied to the pair's summed error
    ``(n.g_i - n.g_j) / 2 ~ N(0, n' S n / 2)`` and split evenly; with the two
    direction bounds (``delta / 4`` each) a pair apart now collides in the next
    step with probability ``<= delta``.

Range. Only pairs closer than ``r_i + r_j + s_i + s_j`` can collide within one
step, so ``range >= 2 (r_max + s_max)`` (true distance) keeps every pair that
matters in view: :func:`safe_range`. The part of the cell a robot can reach in
one step (the disc of radius ``s_i``) is the same as with unlimited range when
no unseen neighbour's half-plane reaches that disc: :func:`equal_step_range`.
The whole cell is unchanged when ``range >= 2 (R_i + r_s)`` plus the
noise terms, ``R_i`` the largest distance from ``p_i`` to its cell's vertices
(:func:`range_keeps_cells`): a half-plane at distance ``D/2 - r_s`` from
``p_i`` cannot cut a polygon that lies within ``R_i`` of ``p_i``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

from .cells import Cells, effective_margin
from .geometry.clipping import clip_buffer
from .geometry.neighbours import _voronoi_neighbours
from .sensing import Estimates, SensingModel, Sensor
from .tolerances import NUMERICAL_MARGIN
from .validation import max_abs

__all__ = [
    "pair_buffers",
    "direction_error",
    "candidate_pairs",
    "cells_from_estimates",
    "safe_range",
    "equal_step_range",
    "range_keeps_cells",
    "SensedCells",
]


def direction_error(q) -> np.ndarray:
    """``chi(q) = sqrt(2 - 2 sqrt(1 - q^2))``: largest ``|n - n_hat|`` for a relative error ``q = rho / D_hat``.

    Parameters
    ----------
    q : (E,) array_like
        Error radius over estimated distance; ``q >= 1`` gives inf (direction unknown).

    Returns
    -------
    (E,) float array
    """
    q = np.asarray(q, dtype=float)
    with np.errstate(invalid="ignore"):
        chi = np.sqrt(2.0 - 2.0 * np.sqrt(np.clip(1.0 - q * q, 0.0, 1.0)))
    return np.where(q < 1.0, chi, np.inf)


def _quantile(delta: float) -> float:
    """``Phi^-1(1 - delta)`` (standard normal)."""
    from scipy.special import ndtri

    return float(ndtri(1.0 - delta))


#: Largest ``|n - n_hat|`` whatever the error (two unit vectors): the direction is unknown.
CHI_UNKNOWN = 2.0


def _chi(q: np.ndarray) -> np.ndarray:
    """:func:`direction_error` capped at :data:`CHI_UNKNOWN` (``q >= 1``: any direction)."""
    return np.minimum(direction_error(q), CHI_UNKNOWN)


def _largest_eigenvalue(cov: np.ndarray) -> np.ndarray:
    """(E,) largest eigenvalue of symmetric (E, 2, 2) matrices, closed form."""
    a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    return 0.5 * (a + c) + np.hypot(0.5 * (a - c), b)


def _cone_variance(cov: np.ndarray, normals: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(E,) ``max n' S n`` over unit ``n`` within ``theta = asin(q)`` of ``normals`` (``q >= 1``: all of them).

    With ``n`` at angle ``phi`` from ``n_hat`` and ``t = perp(n_hat)``,
    ``n' S n = (a + c)/2 + R cos(2 phi - psi)``, ``a = n_hat' S n_hat``,
    ``c = t' S t``, ``R = hypot((a - c)/2, t' S n_hat)``, ``psi`` its angle: the
    maximum over ``|2 phi| <= 2 theta`` is ``R`` if ``|psi| <= 2 theta``, else
    ``R cos(|psi| - 2 theta)``.
    """
    nx, ny = normals[:, 0], normals[:, 1]
    sx = cov[:, 0, 0] * nx + cov[:, 0, 1] * ny
    sy = cov[:, 1, 0] * nx + cov[:, 1, 1] * ny
    a = nx * sx + ny * sy
    b = -ny * sx + nx * sy  # t' S n_hat, t = (-ny, nx)
    c = np.trace(cov, axis1=1, axis2=2) - a
    r = np.hypot(0.5 * (a - c), b)
    psi = np.abs(np.arctan2(b, 0.5 * (a - c)))
    two_theta = 2.0 * np.arcsin(np.clip(q, 0.0, 1.0))
    top = 0.5 * (a + c) + np.where(psi <= two_theta, r, r * np.cos(psi - two_theta))
    return np.where(q >= 1.0, _largest_eigenvalue(cov), top)


@dataclass(frozen=True, eq=False)
class PairConstraints:
    """Robot i's constraint on its displacement ``x_i`` for each seen neighbour j (module docstring).

    ``n_hat . x_i + chi |x_i| <= max(offset, 0)`` (compensated cells; plain
    cells: ``n_hat . x_i <= offset``, ``chi = 0``).

    Attributes
    ----------
    normals : (E, 2) float array
        ``n_hat``, unit; zero where ``D_hat = 0``.
    offset : (E,) float array, m
        ``D_hat / 2 - (r_i + r_j) / 2 - kappa_ij`` (before the clamp at 0;
        margin not included); -inf where ``D_hat = 0``.
    chi : (E,) float array
        Bound on ``|n - n_hat|``, in ``[0, 2]``.
    kappa : (E,) float array, m
        The part of the buffer that does not depend on ``x_i``.
    """

    normals: np.ndarray
    offset: np.ndarray
    chi: np.ndarray
    kappa: np.ndarray

    def buffer(self, step_i) -> np.ndarray:
        """(E,) ``beta = kappa + chi s_i``: the half-plane buffer equivalent for steps up to ``s_i``, m."""
        return self.kappa + self.chi * np.asarray(step_i, dtype=float)


def pair_constraints(
    model: SensingModel, relative, radius_i, radius_j, step_j, cov_i=None, cov_j=None
) -> PairConstraints:
    """The constraint of every seen pair on the observer's displacement (module docstring).

    Parameters
    ----------
    model : SensingModel
    relative : (E, 2) array_like, m
        ``d_hat_ij``, the estimated relative position of each neighbour.
    radius_i, radius_j : (E,) array_like, m
    step_j : (E,) array_like, m
        ``max_speed * dt`` of the neighbour (the delay term ``w = k s_j``).
    cov_i, cov_j : (E, 2, 2) array_like, m^2, optional
        Covariance of estimates of the observer's and of the neighbour's
        position (Gaussian noise); default ``noise_std^2 I``.

    Returns
    -------
    PairConstraints
    """
    rel = np.asarray(relative, dtype=float).reshape(-1, 2)
    dh = np.linalg.norm(rel, axis=1)
    e = len(dh)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = np.where((dh > 0)[:, None], rel / np.where(dh > 0, dh, 1.0)[:, None], 0.0)
        q_scale = 1.0 / dh
    half_r = 0.5 * (np.broadcast_to(np.asarray(radius_i, dtype=float), (e,)) + np.asarray(radius_j, dtype=float))
    w = model.delay_steps * np.broadcast_to(np.asarray(step_j, dtype=float), (e,))
    if not model.compensate:
        zero = np.zeros(e)
        kappa, chi = zero, zero
    elif model.kind == "gaussian":
        # eps = g + w: Gaussian part g ~ N(0, S), S = Sigma_i + Sigma_j; |w| <= k s_j
        if cov_i is None or cov_j is None:
            s = np.broadcast_to(2.0 * model.noise_std**2 * np.eye(2), (e, 2, 2))
        else:
            s = np.asarray(cov_i, dtype=float) + np.asarray(cov_j, dtype=float)
        delta = model.collision_probability
        r_g = np.sqrt(2.0 * _largest_eigenvalue(s) * math.log(4.0 / delta))  # P(|g| > r_g) <= delta / 4
        q = (r_g + w) * q_scale
        chi = _chi(q)
        # B-UAVC's closed form for the pair: (n.g_i - n.g_j) / 2 ~ N(0, n' S n / 2), split evenly
        radial = 0.5 * _quantile(0.5 * delta) * np.sqrt(0.5 * _cone_variance(s, normals, q))
        kappa = radial + 0.5 * w + 0.5 * chi * r_g
    else:
        rho = 2.0 * model.noise_bound + w
        chi = np.where(rho > 0, _chi(rho * q_scale), 0.0)
        kappa = 0.5 * rho
    offset = np.where(dh > 0, 0.5 * dh - half_r - kappa, -np.inf)
    return PairConstraints(normals, offset, np.where(dh > 0, chi, 0.0), kappa)


def pair_buffers(model: SensingModel, distance_hat, step_i, step_j) -> np.ndarray:
    """The one-step buffer ``beta_ij = kappa_ij + chi_ij s_i`` of every seen pair (isotropic noise), m.

    A robot moving at most ``s_i`` satisfies its constraint when ``n_hat . x <=
    D_hat / 2 - (r_i + r_j) / 2 - beta``: the half-plane equivalent, used for
    the range conditions.

    Parameters
    ----------
    model : SensingModel
    distance_hat : (E,) array_like, m
        ``D_hat``, the estimated distance of each pair.
    step_i, step_j : (E,) array_like, m
        ``max_speed * dt`` of the observer and of the neighbour.

    Returns
    -------
    (E,) float array, m
    """
    dh = np.atleast_1d(np.asarray(distance_hat, dtype=float))
    rel = np.stack([dh, np.zeros_like(dh)], axis=1)
    cov = None
    if model.noise_cov is not None:  # the isotropic bound of the noisiest robot
        cov = np.broadcast_to(model.noise_scale**2 * np.eye(2), (len(dh), 2, 2))
    step = np.broadcast_to(np.asarray(step_j, dtype=float), dh.shape)
    pc = pair_constraints(model, rel, 0.0, np.zeros(len(dh)), step, cov, cov)
    return pc.buffer(np.broadcast_to(np.asarray(step_i, dtype=float), dh.shape))


def _merge_pairs(n: int, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric CSR of the unique directed pairs ``(rows, cols)`` (both directions added)."""
    r = np.concatenate([rows, cols])
    c = np.concatenate([cols, rows])
    keys = np.unique(r.astype(np.int64) * n + c)
    r, c = keys // n, keys % n
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(r, minlength=n), out=ptr[1:])
    return ptr, c.astype(np.int64)


def candidate_pairs(positions, reach: float, neighbours: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Voronoi neighbours of the true positions plus every pair closer than ``reach`` (CSR).

    The Voronoi neighbours give the cells their usual shape; the ball pairs
    (``reach >= r_i + r_j + s_i + s_j``) hold every pair that could collide in
    one step, which is what the safety argument needs.

    Parameters
    ----------
    positions : (N, 2) float array, m
    reach : float, m
    neighbours : str
        Backend of :func:`bvcnav.geometry.voronoi_neighbours`.

    Returns
    -------
    ptr : (N + 1,) int64; idx : (E,) int64 (symmetric, sorted per row)
    """
    from scipy.spatial import cKDTree

    p = np.ascontiguousarray(positions, dtype=float)
    n = len(p)
    vptr, vidx = _voronoi_neighbours(p.copy(), "auto" if neighbours == "kinetic" else neighbours)
    rows = np.repeat(np.arange(n), np.diff(vptr))
    near = cKDTree(p).query_pairs(reach, output_type="ndarray") if n > 1 else np.zeros((0, 2), dtype=np.int64)
    return _merge_pairs(n, np.concatenate([rows, near[:, 0]]), np.concatenate([vidx, near[:, 1]]))


def _within(positions: np.ndarray, ptr: np.ndarray, idx: np.ndarray, radius: float):
    """The sub-CSR of pairs whose true distance is at most ``radius``."""
    if math.isinf(radius):
        return ptr, idx
    rows = np.repeat(np.arange(len(positions)), np.diff(ptr))
    keep = np.linalg.norm(positions[idx] - positions[rows], axis=1) <= radius
    out = np.zeros_like(ptr)
    np.cumsum(np.bincount(rows[keep], minlength=len(positions)), out=out[1:])
    return out, idx[keep]


@njit(cache=True)
def _estimate_cells_kernel(
    own, true_p, ptr, normals, offset, chi, base, base_start, base_count, reach, slack, out, offsets
):
    """Clip each robot's base polygon (around its own estimate) by its constraints; write it around ``true_p``.

    Neighbour ``e`` contributes ``n . x + chi ell(x) <= offset`` with the gauge
    ``ell(x) = max_k u_k . x / cos(pi / GAUGE_SIDES) >= |x|`` (``u_k`` the
    ``GAUGE_SIDES`` unit vectors at equal angles from ``n``): the half-planes
    ``(n + chi u_k / cos(pi / GAUGE_SIDES)) . x <= offset``, an inner polygon
    of ``n . x + chi |x| <= offset`` (one half-plane when ``chi = 0``).

    A robot outside its own cell by more than ``slack`` (plain cells, or a
    base polygon that its own estimate left) gets the cell cut by the regular
    ``REACH_SIDES``-gon inscribed in the disc of radius ``reach[i]``, so that
    any point of the cell, including a projection, is within one step of it:
    the displacement bound the delay term needs.
    """
    n = own.shape[0]
    maxdeg = 0
    for i in range(n):
        maxdeg = max(maxdeg, (ptr[i + 1] - ptr[i]) * GAUGE_SIDES + base_count[i] + REACH_SIDES)
    buf = np.empty((2, 3, 2 * maxdeg + 2))
    apothem = np.cos(np.pi / REACH_SIDES)
    gauge = 1.0 / np.cos(np.pi / GAUGE_SIDES)
    o = 0
    for i in range(n):
        b0 = base_start[i]
        m = base_count[i]
        for k in range(m):
            buf[0, 0, k] = base[b0 + k, 0] - own[i, 0]
            buf[0, 1, k] = base[b0 + k, 1] - own[i, 1]
        src = 0
        room = m + (ptr[i + 1] - ptr[i]) * GAUGE_SIDES + REACH_SIDES
        outside = False
        for e in range(ptr[i], ptr[i + 1]):
            c = offset[e]
            if not np.isfinite(c):  # direction to this neighbour unknown: stay put
                m = 0
                break
            outside = outside or c < -slack
            sides = 1 if chi[e] == 0.0 else GAUGE_SIDES
            for k in range(sides):
                nx = normals[e, 0]
                ny = normals[e, 1]
                if sides > 1:
                    a = 2.0 * np.pi * k / GAUGE_SIDES
                    ca = np.cos(a)
                    sa = np.sin(a)
                    nx += chi[e] * gauge * (ca * normals[e, 0] - sa * normals[e, 1])
                    ny += chi[e] * gauge * (sa * normals[e, 0] + ca * normals[e, 1])
                q = clip_buffer(buf, src, m, nx, ny, c)
                if q < 0:
                    continue
                m = q
                src = 1 - src
                if m == 0 or m > room:
                    m = 0
                    break
            if m == 0:
                break
        for k in range(m):  # the base polygon must hold the robot too (CCW: origin left of every edge)
            k2 = k + 1 if k + 1 < m else 0
            if buf[src, 0, k] * buf[src, 1, k2] - buf[src, 0, k2] * buf[src, 1, k] < 0.0:
                outside = True
        if outside:
            for k in range(REACH_SIDES if m > 0 else 0):
                a = 2.0 * np.pi * k / REACH_SIDES
                q = clip_buffer(buf, src, m, np.cos(a), np.sin(a), reach[i] * apothem)
                if q < 0:
                    continue
                m = q
                src = 1 - src
                if m == 0 or m > room:
                    m = 0
                    break
        # drop repeated vertices, then require >= 3 vertices and positive area (as bvcnav.cells)
        scale = 0.0
        for k in range(m):
            scale = max(scale, abs(buf[src, 0, k]) + abs(buf[src, 1, k]))
        tol = 1e-12 * (1.0 + scale)
        q = 0
        for k in range(m):
            x = buf[src, 0, k]
            y = buf[src, 1, k]
            if q > 0 and abs(x - buf[src, 0, q - 1]) <= tol and abs(y - buf[src, 1, q - 1]) <= tol:
                continue
            buf[src, 0, q] = x
            buf[src, 1, q] = y
            q += 1
        if (
            q > 1
            and abs(buf[src, 0, 0] - buf[src, 0, q - 1]) <= tol
            and abs(buf[src, 1, 0] - buf[src, 1, q - 1]) <= tol
        ):
            q -= 1
        area = 0.0
        for k in range(q):
            k2 = k + 1 if k + 1 < q else 0
            area += buf[src, 0, k] * buf[src, 1, k2] - buf[src, 0, k2] * buf[src, 1, k]
        if q < 3 or area <= 1e-24 * (1.0 + scale * scale):
            q = 0
        for k in range(q):
            out[o + k, 0] = buf[src, 0, k] + true_p[i, 0]
            out[o + k, 1] = buf[src, 1, k] + true_p[i, 1]
        o += q
        offsets[i + 1] = o


#: Sides of the polygon inscribed in the one-step disc that bounds the cell of a robot outside it.
REACH_SIDES = 16
#: Directions of the polygonal gauge that bounds ``|x|`` from above in the direction term.
GAUGE_SIDES = 8


def _base_csr(base: dict, n: int):
    """(vertices, start, count) of the base polygons from :meth:`bvcnav.World.base` keyword arguments."""
    if "base_polygons" in base:
        verts, off = base["base_polygons"]
        verts = np.ascontiguousarray(verts, dtype=float).reshape(-1, 2)
        off = np.asarray(off, dtype=np.int64)
        return verts, np.ascontiguousarray(off[:-1]), np.diff(off)
    poly = np.ascontiguousarray(next(iter(base.values())), dtype=float)
    return poly, np.zeros(n, dtype=np.int64), np.full(n, len(poly), dtype=np.int64)


def cells_from_estimates(
    positions,
    estimates: Estimates,
    model: SensingModel,
    radii,
    max_step,
    base: dict,
    *,
    graph: tuple[np.ndarray, np.ndarray] | None = None,
    numerical_margin: float = NUMERICAL_MARGIN,
) -> Cells:
    """Every robot's cell from its own estimates, placed around its true position.

    Parameters
    ----------
    positions : (N, 2) array_like, m
        True positions (where each robot's displacement is applied).
    estimates : Estimates
        From :meth:`bvcnav.sensing.Sensor.observe`, or given (tests: any errors).
    model : SensingModel
        Fixes the buffer ``beta`` (:func:`pair_buffers`).
    radii : float or (N,) array_like, m
    max_step : float or (N,) array_like, m
        ``max_speed * dt`` of each robot.
    base : dict
        Base polygons, :meth:`bvcnav.World.base` (``bounds``, ``workspace``
        or ``base_polygons``), in world coordinates.
    graph : (ptr, idx), optional
        Stored as the cells' neighbour graph (a superset of the true Voronoi
        neighbours keeps the simulator's separation check exact); default the
        seen pairs.
    numerical_margin : float, m

    Returns
    -------
    Cells
        Vertices in world coordinates around the true positions.
    """
    p = np.ascontiguousarray(positions, dtype=float)
    n = len(p)
    ptr, idx, rel = estimates.ptr, estimates.idx, np.asarray(estimates.relative, dtype=float)
    rows = np.repeat(np.arange(n), np.diff(ptr))
    r = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    s = np.broadcast_to(np.asarray(max_step, dtype=float), (n,))
    verts, start, count = _base_csr(base, n)
    margin = effective_margin(max(max_abs(p), max_abs(verts) if len(verts) else 0.0), numerical_margin)
    cov = model.covariances(n)
    pc = pair_constraints(
        model, rel, r[rows], r[idx], s[idx], None if cov is None else cov[rows], None if cov is None else cov[idx]
    )
    # compensated: 0 is always allowed (D >= r_i + r_j now), see the module docstring
    offset = np.maximum(pc.offset, 0.0) if model.compensate else pc.offset
    offset = np.where(np.isfinite(pc.offset), offset - margin, -np.inf)
    out = np.empty((int((count + np.diff(ptr) * GAUGE_SIDES + REACH_SIDES).sum()), 2))
    offsets = np.zeros(n + 1, dtype=np.int64)
    own = np.ascontiguousarray(estimates.own, dtype=float)
    reach = np.ascontiguousarray(s, dtype=float)
    _estimate_cells_kernel(
        own,
        p,
        ptr,
        np.ascontiguousarray(pc.normals),
        np.ascontiguousarray(offset),
        np.ascontiguousarray(pc.chi),
        verts,
        start,
        count,
        reach,
        4.0 * margin,
        out,
        offsets,
    )
    gptr, gidx = (ptr, idx) if graph is None else graph
    return Cells(out[: offsets[-1]].copy(), offsets, gptr, gidx)


def safe_range(radius: float, max_step: float) -> float:
    """``2 (r_max + s_max)``, m: the range below which a pair that can collide in one step may be unseen."""
    return 2.0 * (float(radius) + float(max_step))


def _error_radius(model: SensingModel, max_step: float) -> float:
    """``rho``: how far a true relative position can be from its estimate (Gaussian: the ``r_g`` quantile), m."""
    w = model.delay_steps * max_step
    if model.kind == "gaussian":
        return 2.0 * model.noise_scale * math.sqrt(math.log(4.0 / model.collision_probability)) + w
    return 2.0 * model.noise_bound + w


def equal_step_range(model: SensingModel, radius: float, max_step: float) -> float:
    """Range (m) from which each robot's one-step reachable cell equals the unlimited-range one.

    An unseen neighbour has ``D > range`` and ``D_hat > range - rho``; its
    half-plane keeps the disc of radius ``s`` around the robot untouched when
    ``D_hat / 2 - r - beta >= s``. ``beta`` decreases with ``D_hat``, so with
    ``D_hat >= 2 (r + s)`` it is at most ``beta* = beta(2 (r + s))``, and
    ``range >= rho + 2 (r + s + beta*)`` suffices. Noise-free and without
    delay this is :func:`safe_range`.
    """
    rho = _error_radius(model, max_step)
    beta = float(
        pair_buffers(model, np.array([max(2.0 * (radius + max_step), rho * 1.0000001)]), max_step, max_step)[0]
    )
    return rho + 2.0 * (radius + max_step + beta)


def range_keeps_cells(cells: Cells, positions, sensing_range: float, radius: float) -> np.ndarray:
    """(N,) bool: robots whose noise-free range-limited cell is provably the full-range cell.

    True when ``sensing_range >= 2 (R_i + r_s)``, ``R_i`` the largest distance
    from ``p_i`` to a vertex of its cell: an unseen neighbour's half-plane lies
    at ``D/2 - r_s > R_i`` from ``p_i`` and cannot cut the cell.

    Parameters
    ----------
    cells : Cells
    positions : (N, 2) array_like, m
    sensing_range, radius : float, m
    """
    p = np.asarray(positions, dtype=float)
    counts = np.diff(cells.offsets)
    rows = np.repeat(np.arange(len(p)), counts)
    far = np.zeros(len(p))
    np.maximum.at(far, rows, np.linalg.norm(cells.vertices - p[rows], axis=1))
    return sensing_range >= 2.0 * (far + radius)


class SensedCells:
    """The simulator's cell source under a :class:`SensingModel` (holds the :class:`Sensor`).

    Parameters
    ----------
    model : SensingModel
    scenario : Scenario
        Radii, speeds and ``dt``; a :class:`UserWarning` is issued when
        ``model.range`` is below :func:`equal_step_range` (and says so when
        it is below :func:`safe_range`: pairs that can collide may be unseen).
    """

    def __init__(self, model: SensingModel, scenario) -> None:
        self.model = model
        model.covariances(scenario.n_robots)  # noise_cov: one per robot
        self.sensor = Sensor(model)
        self._check_range(scenario)

    def _check_range(self, scenario) -> None:
        r = float(scenario.robot_radii.max())
        s = float(scenario.robot_speeds.max()) * scenario.dt
        need, safe = equal_step_range(self.model, r, s), safe_range(r, s)
        if self.model.range < safe:
            warnings.warn(
                f"sensing.range = {self.model.range:g} m is below 2 (r_s + max_speed * dt) = {safe:g} m: "
                "robots that can collide within one step may not see each other",
                UserWarning,
                stacklevel=4,
            )
        elif self.model.range < need:
            warnings.warn(
                f"sensing.range = {self.model.range:g} m is below {need:g} m: cells may differ from "
                "full-range cells (still safe: every pair closer than 2 (r_s + max_speed * dt) is seen)",
                UserWarning,
                stacklevel=4,
            )

    def cells(self, scenario, positions: np.ndarray, base: dict, neighbours: str = "auto") -> Cells:
        """Cells of the true ``positions`` from freshly drawn estimates (one draw per call).

        Parameters
        ----------
        scenario : Scenario
            The robots present now (radii, speeds, dt).
        positions : (N, 2) array, m
        base : dict
            :meth:`bvcnav.World.base` of the positions.
        neighbours : str
            Voronoi backend.
        """
        radii = scenario.robot_radii
        steps = scenario.robot_speeds * scenario.dt
        reach = 2.0 * (float(radii.max()) + float(steps.max())) * (1 + 1e-9)
        gptr, gidx = candidate_pairs(positions, reach, neighbours)
        ptr, idx = _within(positions, gptr, gidx, self.model.range)
        est = self.sensor.observe(positions, ptr, idx)
        return cells_from_estimates(positions, est, self.model, radii, steps, base, graph=(gptr, gidx))

    def snapshot(self, positions: np.ndarray) -> np.ndarray:
        """(N, 2) the positions a controller without cells sees (:meth:`bvcnav.sensing.Sensor.snapshot`), m."""
        return self.sensor.snapshot(positions)

    def metrics(self, positions: np.ndarray, scenario) -> dict:
        """:func:`bvcnav.metrics.collision_rate` of a run's true ``(T+1, N, 2)`` positions under this model."""
        from .metrics import collision_rate

        r = float(scenario.robot_radii.max())
        s = float(scenario.robot_speeds.max()) * scenario.dt
        return collision_rate(positions, scenario.safety_radius, self.model.range, near=safe_range(r, s))
