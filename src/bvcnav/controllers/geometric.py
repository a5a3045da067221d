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

import numpy as np
from numba import njit, prange

from ..cells import checked_cells
from ..geometry.clipping import closest_point
from ..threads import n_chunks
from ..validation import as_points, check_nonnegative
from .base import Controller, StepInput, StepOutput
from .reachable import reachable_kernel, reachable_kernel_threaded

__all__ = ["GeometricController", "geometric_step", "max_steps", "STEP_RULES"]

#: The geometric controller's step rules (``step=`` option).
STEP_RULES = ("zhou", "reachable", "direct")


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
    cx, cy, _ = closest_point(vertices, a, k, targets[i, 0], targets[i, 1])
    dx = cx - px
    dy = cy - py
    dist = np.sqrt(dx * dx + dy * dy)
    if dist > max_step[i]:
        s = max_step[i] / dist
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

    def step(self, inp: StepInput) -> StepOutput:
        step = self._max_step
        if len(step) != len(inp.positions):  # the fleet changed since the reset (robots added or removed)
            sc = self.scenario
            step = sc.robot_speeds * sc.dt
        nxt, proj = geometric_step(inp.cells, inp.positions, inp.targets, step, self.step_rule)
        return StepOutput(nxt, projections=proj)
