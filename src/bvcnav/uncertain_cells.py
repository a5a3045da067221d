"""Buffered cells from each robot's own noisy, delayed, range-limited estimates.

Notation (robot ``i``, seen neighbour ``j``; see :mod:`bvcnav.sensing`)::

    d = p_j - p_i, D = |d|, n = d / D          true relative position
    d_hat = q_ij - p_hat_i = d + eps           what robot i believes; eps = e_ij - e_ii - (p_j(t) - p_j(t-k))
    D_hat = |d_hat|, n_hat = d_hat / D_hat
    s_i = max_speed_i * dt                     robot i moves at most s_i per step (every controller caps it)
    w_ij = k * s_j                             how far j can move during the delay of k steps

Robot i's half-plane for j, in its own displacement ``x_i`` (it moves by
``x_i`` from wherever it truly is)::

    n_hat . x_i <= D_hat / 2 - (r_i + r_j) / 2 - beta_ij - margin

Cells are clipped from the base polygon around the robot's own estimate and
then handed to the controller around its *true* position (the robot executes
displacements), so controllers run unchanged and true positions are what is
recorded and checked.

Why ``beta`` keeps the pair apart (derivation in ``docs/sensing.md``). With
``|x_i| <= s_i`` and ``|n - n_hat| <= chi``::

    n . x_i <= n_hat . x_i + s_i |n - n_hat| <= D/2 + |eps|/2 - (r_i + r_j)/2 - beta_ij + s_i chi

If ``beta_ij >= |eps|/2 + s_i chi`` the right side is ``D/2 - (r_i + r_j)/2``;
adding robot j's mirror inequality gives ``n . (x_i - x_j) <= D - r_i - r_j``,
so ``|d + x_j - x_i| >= n . (d + x_j - x_i) >= r_i + r_j``. A true ``d`` in the
disc of radius ``rho`` around ``d_hat`` is at most ``theta = asin(rho / D_hat)``
off in direction, so ``|n - n_hat| <= chi(rho / D_hat) = 2 sin(theta / 2) =
sqrt(2 - 2 sqrt(1 - q^2))`` with ``q = rho / D_hat``.

``bounded`` (``|e| <= b``): ``|eps| <= rho = 2 b + w_ij``, ``beta = rho/2 + s_i chi(rho / D_hat)``:
    safe for every error in the bound.
``gaussian`` (``e ~ N(0, sigma^2 I)``): the B-UAVC chance-constrained buffer
    (Zhu & Alonso-Mora 2022, eq. for a half-plane ``P(a.x > b) <= delta``: grow
    by ``Phi^-1(1 - delta) sqrt(a' S a)``, ``S = 2 sigma^2 I`` the covariance
    of the relative position) plus the delay and direction terms::

        beta = sqrt(2) sigma Phi^-1(1 - delta) + w/2 + chi((r_g + w) / D_hat) (r_g / 2 + s_i)
        r_g  = 2 sigma sqrt(ln(4 / delta))      P(|g| > r_g) = delta / 4 for g ~ N(0, 2 sigma^2 I)

    A pair collides only if a direction bound fails (``<= delta/4`` each) or
    ``(n.g_i - n.g_j)/2 ~ N(0, sigma^2)`` exceeds ``2 sqrt(2) sigma Phi^-1(1 - delta)``
    (``<= delta/2``): per pair-step probability ``<= delta``.

When ``rho >= D_hat`` (the neighbour may be anywhere around the robot) the
direction is unknown: the cell is empty and the robot stays put, which is safe
(its share ``n . x_i = 0 <= D/2 - (r_i + r_j)/2``).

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


def pair_buffers(model: SensingModel, distance_hat, step_i, step_j) -> np.ndarray:
    """The extra buffer ``beta_ij`` of every seen pair (module docstring), m.

    Parameters
    ----------
    model : SensingModel
    distance_hat : (E,) array_like, m
        ``D_hat``, the estimated distance of each pair.
    step_i, step_j : (E,) array_like, m
        ``max_speed * dt`` of the observer and of the neighbour.

    Returns
    -------
    (E,) float array, m; inf where the direction to the neighbour is unknown
    (the observer's cell is then empty).
    """
    dh = np.asarray(distance_hat, dtype=float)
    if not model.compensate:
        return np.zeros(dh.shape)
    si = np.broadcast_to(np.asarray(step_i, dtype=float), dh.shape)
    w = model.delay_steps * np.broadcast_to(np.asarray(step_j, dtype=float), dh.shape)
    with np.errstate(divide="ignore"):
        if model.kind == "gaussian":
            sigma, delta = model.noise_std, model.collision_probability
            r_g = 2.0 * sigma * math.sqrt(math.log(4.0 / delta))
            chi = direction_error((r_g + w) / dh)
            beta = math.sqrt(2.0) * sigma * _quantile(delta) + 0.5 * w + chi * (0.5 * r_g + si)
        else:
            rho = 2.0 * model.noise_bound + w
            chi = direction_error(rho / dh)
            beta = 0.5 * rho + np.where(chi == 0.0, 0.0, chi * si)
    return np.where(np.isfinite(beta), beta, np.inf)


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
def _estimate_cells_kernel(own, true_p, ptr, normals, offset, base, base_start, base_count, reach, out, offsets):
    """Clip each robot's base polygon (around its own estimate) by its half-planes; write it around ``true_p``.

    A robot outside its own cell (its buffers grew past it) gets the cell cut
    by the regular ``REACH_SIDES``-gon inscribed in the disc of radius
    ``reach[i]``, so that any point of the cell, including a projection, is
    within one step of it: the displacement bound the safety argument needs.
    """
    n = own.shape[0]
    maxdeg = 0
    for i in range(n):
        maxdeg = max(maxdeg, ptr[i + 1] - ptr[i] + base_count[i] + REACH_SIDES)
    buf = np.empty((2, 3, 2 * maxdeg + 2))
    apothem = np.cos(np.pi / REACH_SIDES)
    o = 0
    for i in range(n):
        b0 = base_start[i]
        m = base_count[i]
        for k in range(m):
            buf[0, 0, k] = base[b0 + k, 0] - own[i, 0]
            buf[0, 1, k] = base[b0 + k, 1] - own[i, 1]
        src = 0
        room = m + ptr[i + 1] - ptr[i] + REACH_SIDES
        outside = False
        for e in range(ptr[i], ptr[i + 1]):
            c = offset[e]
            if not np.isfinite(c):  # direction to this neighbour unknown: stay put
                m = 0
                break
            outside = outside or c < 0.0
            q = clip_buffer(buf, src, m, normals[e, 0], normals[e, 1], c)
            if q < 0:
                continue
            m = q
            src = 1 - src
            if m == 0 or m > room:
                m = 0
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
    dh = np.linalg.norm(rel, axis=1)
    verts, start, count = _base_csr(base, n)
    margin = effective_margin(max(max_abs(p), max_abs(verts) if len(verts) else 0.0), numerical_margin)
    beta = pair_buffers(model, dh, s[rows], s[idx])
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = rel / dh[:, None]
        offset = 0.5 * dh - 0.5 * (r[rows] + r[idx]) - beta - margin
    offset = np.where((dh > 0) & np.isfinite(offset), offset, -np.inf)
    normals = np.where(np.isfinite(normals), normals, 0.0)
    out = np.empty((int((count + np.diff(ptr) + REACH_SIDES).sum()), 2))
    offsets = np.zeros(n + 1, dtype=np.int64)
    own = np.ascontiguousarray(estimates.own, dtype=float)
    reach = np.ascontiguousarray(s, dtype=float)
    _estimate_cells_kernel(own, p, ptr, np.ascontiguousarray(normals), offset, verts, start, count, reach, out, offsets)
    gptr, gidx = (ptr, idx) if graph is None else graph
    return Cells(out[: offsets[-1]].copy(), offsets, gptr, gidx)


def safe_range(radius: float, max_step: float) -> float:
    """``2 (r_max + s_max)``, m: the range below which a pair that can collide in one step may be unseen."""
    return 2.0 * (float(radius) + float(max_step))


def _error_radius(model: SensingModel, max_step: float) -> float:
    """``rho``: how far a true relative position can be from its estimate (Gaussian: the ``r_g`` quantile), m."""
    w = model.delay_steps * max_step
    if model.kind == "gaussian":
        return 2.0 * model.noise_std * math.sqrt(math.log(4.0 / model.collision_probability)) + w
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

    def metrics(self, positions: np.ndarray, scenario) -> dict:
        """:func:`bvcnav.metrics.collision_rate` of a run's true ``(T+1, N, 2)`` positions under this model."""
        from .metrics import collision_rate

        r = float(scenario.robot_radii.max())
        s = float(scenario.robot_speeds.max()) * scenario.dt
        return collision_rate(positions, scenario.safety_radius, self.model.range, near=safe_range(r, s))
