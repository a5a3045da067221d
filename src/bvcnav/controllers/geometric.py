"""The geometric ("greedy") BVC controller (Zhou et al. 2017, Algorithm 1).

Each step robot i moves from ``p_i`` toward ``g*_i``, the point of its
buffered Voronoi cell closest to its current target, by at most
``max_speed * dt`` (``step="zhou"``, the default). ``step="reachable"``
moves instead to the point of the cell within ``max_speed * dt`` that is
closest to the target (:mod:`bvcnav.controllers.reachable`); ``step="direct"``
takes the full step straight at the target where it is in the cell and
Zhou's step everywhere else. The cell is convex and contains ``p_i``, so the whole
segment lies in the cell: the step is safe (Theorem 1 of Zhou). If rounding
left ``p_i`` a hair outside its cell, the capped step is projected back into
the cell. A robot with an empty cell stays where it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from ..cells import _clip_cell, _prepared, _scratch_size, checked_cells
from ..geometry.clipping import closest_point
from ..threads import n_chunks
from ..tolerances import NUMERICAL_MARGIN
from ..validation import as_points, check_nonnegative
from .base import Controller, StepInput, StepOutput
from .reachable import reachable_kernel, reachable_kernel_threaded

__all__ = ["GeometricController", "geometric_step", "geometric_cells_step", "FusedStep", "max_steps", "STEP_RULES"]

#: The geometric controller's step rules (``step=`` option).
STEP_RULES = ("zhou", "reachable", "direct")


@njit(cache=True, inline="always")
def _geometric_point(vertices, a, k, px, py, tx, ty, max_step):
    """Zhou's capped step from ``p`` toward the closest point to ``t`` of the CCW polygon
    ``vertices[a:a + k]`` (k >= 1): ``(qx, qy, projected)``, projected = 1 if ``p`` was
    outside the polygon and the step could not be pulled back in."""
    cx, cy, _ = closest_point(vertices, a, k, tx, ty)
    dx = cx - px
    dy = cy - py
    dist = np.sqrt(dx * dx + dy * dy)
    if dist > max_step:
        s = max_step / dist
        dx *= s
        dy *= s
    qx = px + dx
    qy = py + dy
    projected = 0
    # p_i outside its own cell (rounding): pull the step back in.
    _, _, p_inside = closest_point(vertices, a, k, px, py)
    if not p_inside:
        qx, qy, q_inside = closest_point(vertices, a, k, qx, qy)
        if not q_inside:
            projected = 1
    return qx, qy, projected


@njit(cache=True, inline="always")  # inlined: a call would pay reference counting per robot
def _geometric_one(i, vertices, offsets, positions, targets, max_step, out):
    """Robot i's capped step toward its cell's closest point; returns 1 if it was projected."""
    a = offsets[i]
    k = offsets[i + 1] - a
    px = positions[i, 0]
    py = positions[i, 1]
    if k == 0:  # empty cell: the only safe move is none
        out[i, 0] = px
        out[i, 1] = py
        return 0
    qx, qy, projected = _geometric_point(vertices, a, k, px, py, targets[i, 0], targets[i, 1], max_step[i])
    out[i, 0] = qx
    out[i, 1] = qy
    return projected


@njit(cache=True)
def _geometric_kernel(vertices, offsets, positions, targets, max_step, out):
    projected = 0
    for i in range(positions.shape[0]):
        projected += _geometric_one(i, vertices, offsets, positions, targets, max_step, out)
    return projected


@njit(cache=True, parallel=True)
def _geometric_kernel_threaded(vertices, offsets, positions, targets, max_step, out, chunks):
    n = positions.shape[0]
    projected = 0
    for c in prange(chunks):
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            projected += _geometric_one(i, vertices, offsets, positions, targets, max_step, out)
    return projected


@njit(cache=True)
def _fused_range(
    lo,
    hi,
    points,
    nb_ptr,
    nb_idx,
    base,
    base_start,
    base_count,
    radii,
    margin,
    tilt,
    positions,
    targets,
    max_step,
    centre,
    counts,
    out,
):
    """Robots ``lo..hi-1``: each cell clipped into a scratch polygon (global coordinates), then its
    capped step (:func:`_geometric_point`); returns ``(projected, shortest)``: the robots
    projected and the smallest squared length of their neighbour edges (m^2, global
    coordinates: the arithmetic of :func:`bvcnav.metrics.separation`'s edge pass).

    The cell's vertices get ``centre`` added exactly as :func:`bvcnav.compute_cells` adds it,
    so the closest point sees the same polygon bit for bit. (One loop body here, not an
    inlined per-robot function: early returns from one cost about 20 % of the pass.)
    """
    size = _scratch_size(nb_ptr, base_count)
    buf = np.empty((2, 3, size))
    planes = np.empty((4, size))
    cell = np.empty((size, 2))
    shifted = centre.shape[0] != 0
    projected = 0
    shortest = np.inf
    for i in range(lo, hi):
        px = positions[i, 0]
        py = positions[i, 1]
        for e in range(nb_ptr[i], nb_ptr[i + 1]):  # the separation check, while the rows are in cache
            j = nb_idx[e]
            dx = positions[j, 0] - px
            dy = positions[j, 1] - py
            d = dx * dx + dy * dy
            if d < shortest:
                shortest = d
        q = _clip_cell(
            i, points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, 0, cell, buf, planes
        )
        counts[i] = q
        if q == 0:  # empty cell: the only safe move is none
            out[i, 0] = px
            out[i, 1] = py
            continue
        if shifted:
            for k in range(q):
                cell[k, 0] += centre[0]
                cell[k, 1] += centre[1]
        qx, qy, pr = _geometric_point(cell, 0, q, px, py, targets[i, 0], targets[i, 1], max_step[i])
        projected += pr
        out[i, 0] = qx
        out[i, 1] = qy
    return projected, shortest


@njit(cache=True, parallel=True)
def _fused_kernel_threaded(
    points,
    nb_ptr,
    nb_idx,
    base,
    base_start,
    base_count,
    radii,
    margin,
    tilt,
    positions,
    targets,
    max_step,
    centre,
    counts,
    out,
    chunks,
):
    """:func:`_fused_range` over ``chunks`` contiguous blocks of robots, one per thread (the same result)."""
    n = positions.shape[0]
    projected = np.zeros(chunks, dtype=np.int64)
    shortest = np.empty(chunks)
    for c in prange(chunks):
        projected[c], shortest[c] = _fused_range(
            c * n // chunks,
            (c + 1) * n // chunks,
            points,
            nb_ptr,
            nb_idx,
            base,
            base_start,
            base_count,
            radii,
            margin,
            tilt,
            positions,
            targets,
            max_step,
            centre,
            counts,
            out,
        )
    return projected.sum(), shortest.min()


@dataclass(frozen=True, eq=False)
class FusedStep:
    """One geometric step computed together with the cells (:func:`geometric_cells_step`).

    Attributes
    ----------
    positions : (N, 2) float64 array, m
        The next positions, bit for bit those of :func:`geometric_step` on
        :func:`bvcnav.compute_cells` of the same arguments.
    projections : int
        Robots that started outside their cell and were projected into it.
    counts : (N,) int64 array
        Vertices of each robot's cell (0: empty; the robot stayed put).
    neighbour_ptr, neighbour_idx : int64 arrays
        The candidate-neighbour CSR the cells were clipped by (a superset of
        the Delaunay graph).
    min_distance : float, m
        The shortest edge of that graph: the configuration's minimum pairwise
        distance (the nearest robot is a Delaunay neighbour), bit for bit the
        first value of :func:`bvcnav.metrics.separation`; inf for one robot.
    """

    positions: np.ndarray
    projections: int
    counts: np.ndarray
    neighbour_ptr: np.ndarray
    neighbour_idx: np.ndarray
    min_distance: float


def geometric_cells_step(
    positions,
    safety_radius,
    targets,
    max_step,
    workspace=None,
    *,
    bounds=None,
    numerical_margin: float = NUMERICAL_MARGIN,
    neighbours: str = "auto",
    base_polygons=None,
    neighbour_graph=None,
) -> FusedStep | None:
    """Zhou's geometric step (``step="zhou"``) of all robots, each cell clipped and used in one pass.

    The same result as ``geometric_step(compute_cells(positions, safety_radius,
    workspace, ...), positions, targets, max_step)``, bit for bit, without
    writing the cells' vertices: each robot's cell is clipped into a scratch
    polygon and its closest point to the target taken while the polygon is in
    cache (one pass over the robots instead of two).

    Parameters
    ----------
    positions, targets : (N, 2) array_like, m
    safety_radius : float or (N,) array_like, m
        Equal radii only (see Returns).
    max_step : float or (N,) array_like, m
    workspace, bounds, numerical_margin, neighbours, base_polygons, neighbour_graph
        As :func:`bvcnav.compute_cells`.

    Returns
    -------
    FusedStep, or None for unequal radii (a mixed fleet): then a robot that is
    no Voronoi neighbour may cut a cell, the candidates are completed from the
    cells first (:func:`bvcnav.compute_cells`), and the caller takes the
    two-pass path.
    """
    prep = _prepared(
        positions, safety_radius, workspace, bounds, numerical_margin, neighbours, base_polygons, neighbour_graph, None
    )
    if prep.pair_dependent and len(prep.points) > 1:
        return None
    p = as_points(positions, "positions")
    n = len(p)
    t = as_points(targets, "targets", n)
    step = max_steps(max_step, n)
    args = (prep.points, prep.nb_ptr, prep.nb_idx, prep.base, prep.base_start, prep.base_count, prep.radii)
    centre = np.zeros(0) if prep.centre is None else prep.centre
    counts = np.empty(n, dtype=np.int64)
    out = np.empty((n, 2))
    chunks = n_chunks(n)
    if chunks == 1:
        projected, shortest = _fused_range(0, n, *args, prep.margin, prep.tilt, p, t, step, centre, counts, out)
    else:
        kernel = _fused_kernel_threaded
        projected, shortest = kernel(*args, prep.margin, prep.tilt, p, t, step, centre, counts, out, chunks)
    return FusedStep(out, int(projected), counts, prep.nb_ptr, prep.nb_idx, float(np.sqrt(shortest)))


def geometric_step(cells, positions, targets, max_step: float | np.ndarray, rule: str = "zhou"):
    """One geometric-controller step for all robots.

    Parameters
    ----------
    cells : Cells
        Cells of ``positions`` (:func:`bvcnav.compute_cells`).
    positions, targets : (N, 2) array_like, m
        Any real dtype and memory layout; never modified.
    max_step : float or (N,) array_like, m
        ``max_speed * dt``, >= 0 (``inf``: no speed limit); one per robot
        for a fleet with per-robot speeds.
    rule : {"zhou", "reachable", "direct"}
        ``"zhou"``: toward the cell's closest point to the target, capped
        (Zhou et al. 2017, Algorithm 1); ``"reachable"``: to the closest
        point to the target of the cell within ``max_step``; ``"direct"``:
        the full step straight at the target if it is in the cell, else Zhou's.

    Returns
    -------
    next_positions : (N, 2) float64 array, m
    projections : int
        Robots that started outside their cell and were projected into it.

    Raises
    ------
    ValueError
        A malformed argument; the message names it.
    """
    p = as_points(positions, "positions")
    vertices, offsets = checked_cells(cells, "cells", len(p))
    t = as_points(targets, "targets", len(p))
    step = max_steps(max_step, len(p))
    if rule not in STEP_RULES:
        raise ValueError(f"step: expected one of {', '.join(map(repr, STEP_RULES))}, got {rule!r}")
    out = np.empty_like(p)
    args = (vertices, offsets, p, t, step, out)
    chunks = n_chunks(len(out))
    if rule == "zhou":
        projected = _geometric_kernel(*args) if chunks == 1 else _geometric_kernel_threaded(*args, chunks)
    else:  # the closest reachable point; "direct": Zhou's step where the straight one leaves the cell
        slide = rule == "direct"
        projected = reachable_kernel(*args, slide) if chunks == 1 else reachable_kernel_threaded(*args, slide, chunks)
    return out, int(projected)


def max_steps(max_step, n: int) -> np.ndarray:
    """Per-robot step bounds ``(n,)`` float64 (m, >= 0, inf allowed) from a scalar or an ``(n,)`` array_like."""
    if np.ndim(max_step) == 0:
        return np.full(n, check_nonnegative(max_step, "max_step", finite=False))
    a = np.asarray(max_step)
    if a.dtype.kind not in "iuf" or a.shape != (n,):
        raise ValueError(f"max_step: expected a number or shape ({n},) real numbers (one per robot), got {a.shape}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    bad = ~(a >= 0)  # NaN or negative
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"max_step[{k}]: expected a number >= 0, got {a[k]}")
    return a


class GeometricController(Controller):
    """Move toward the closest point of the cell to the target, speed-capped.

    Parameters
    ----------
    step : {"zhou", "reachable", "direct"}
        ``"zhou"`` (default): toward the cell's closest point to the target
        by at most ``max_speed * dt`` (Zhou et al. 2017, Algorithm 1).
        ``"reachable"``: to the point of the cell within ``max_speed * dt``
        closest to the target (no sliding along a far edge when a straighter
        step is also in the cell; see :mod:`bvcnav.controllers.reachable`).
        ``"direct"``: the full step straight at the target where it is in
        the cell, Zhou's step where it is not (measured against both in
        docs/controllers.md, "Closest reachable point vs Zhou's step").
    """

    name = "geometric"
    uses_cells = True

    def __init__(self, *, step: str = "zhou"):
        if not isinstance(step, str) or step not in STEP_RULES:
            raise ValueError(f"step: expected one of {', '.join(map(repr, STEP_RULES))}, got {step!r}")
        self.step_rule = step

    def reset(self, scenario) -> None:
        super().reset(scenario)
        self._max_step = np.asarray(scenario.robot_speeds, dtype=float) * scenario.dt  # (N,) m, per fleet

    def max_step_of(self, n: int) -> np.ndarray:
        """(n,) ``max_speed * dt`` of each robot, m."""
        step = self._max_step
        if len(step) != n:  # the fleet changed since the reset (robots added or removed)
            sc = self.scenario
            step = sc.robot_speeds * sc.dt
        return step

    @property
    def fuses_cells(self) -> bool:
        """Whether a simulator may clip the cells and take this step in one pass
        (:meth:`bvcnav.World.geometric_step`): Zhou's rule, and :meth:`step` not overridden."""
        return self.step_rule == "zhou" and type(self).step is GeometricController.step

    def step(self, inp: StepInput) -> StepOutput:
        step = self.max_step_of(len(inp.positions))
        nxt, proj = geometric_step(inp.cells, inp.positions, inp.targets, step, self.step_rule)
        return StepOutput(nxt, projections=proj)
