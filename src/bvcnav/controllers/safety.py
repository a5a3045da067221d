"""The safety tail every optimising BVC controller ends its step with.

An optimiser (MPC, iLQR) proposes next positions ``p1``. Whatever it returned,
the executed step must lie in the robot's current buffered Voronoi cell (Zhou
et al. 2017, Lemma 1: then pairs stay ``>= 2 r_s`` apart). :func:`finish_step`
enforces that, in this order, for all robots at once:

1. robots whose solve failed (or whose plan is not finite) take the geometric step (Zhou Alg. 1: toward the
   closest point of the cell to the target, at most ``max_speed * dt``);
2. robots with an empty cell (only in an already colliding configuration)
   stay put;
3. steps longer than ``max_speed * dt`` (solver tolerance) are shortened
   along their direction (the segment from ``p`` stays in the convex cell);
4. a point more than :data:`INSIDE_TOL` outside its cell is replaced by the
   closest point of the cell (counted as a projection).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cells import Cells, closest_points
from ..geometry.halfplanes import HalfPlanes, cell_halfplanes, max_violation
from ..tolerances import INSIDE_TOL
from .geometric import geometric_step

__all__ = ["INSIDE_TOL", "SafeStep", "finish_step"]


@dataclass(frozen=True, eq=False)
class SafeStep:
    """Executed next positions and what the tail changed.

    Attributes
    ----------
    positions : (N, 2) float array, m
        Inside each robot's cell (or its current position for an empty cell).
    failed : int
        Robots that took the geometric fallback.
    projected : int
        Robots projected back into their cell.
    """

    positions: np.ndarray
    failed: int
    projected: int


def finish_step(
    cells: Cells,
    positions: np.ndarray,
    planned: np.ndarray,
    *,
    max_step,
    failed: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    halfplanes: HalfPlanes | None = None,
) -> SafeStep:
    """Make planned next positions safe (module docstring).

    Parameters
    ----------
    cells : Cells
        Buffered Voronoi cells of ``positions``.
    positions, planned : (N, 2) arrays, m
        Current and planned next positions (``planned`` is not modified).
    max_step : float or (N,) array, m
        ``max_speed * dt`` (per robot in a mixed fleet).
    failed : (N,) bool array, optional
        Robots whose optimiser failed; they take the geometric step to
        ``targets``. Robots with a non-finite plan count as failed.
    targets : (N, 2) array, m, optional
        Targets of the geometric fallback; without them failed robots stay put.
    halfplanes : HalfPlanes, optional
        ``cell_halfplanes(cells)`` if the caller has it already.

    Returns
    -------
    SafeStep
    """
    p = np.asarray(positions, dtype=float)
    p1 = np.array(planned, dtype=float)
    hp = cell_halfplanes(cells) if halfplanes is None else halfplanes
    broken = ~np.isfinite(p1).all(axis=1)  # a NaN plan would pass every inside test
    if broken.any():
        p1[broken] = p[broken]
    failed = broken if failed is None else (np.asarray(failed, dtype=bool) | broken)
    failed &= ~hp.empty
    n_failed = int(failed.sum())
    if n_failed and targets is not None:
        fallback, _ = geometric_step(cells, p, targets, max_step)
        p1[failed] = fallback[failed]
    if hp.empty.any():
        p1[hp.empty] = p[hp.empty]
    d = p1 - p
    dist = np.linalg.norm(d, axis=1)
    over = dist > max_step
    if over.any():  # solver tolerance: rare (boolean indexing of nothing still costs ~10 us at N = 100)
        p1[over] = p[over] + d[over] * (np.broadcast_to(max_step, dist.shape)[over] / dist[over])[:, None]
    outside = (max_violation(hp, p1) > INSIDE_TOL) & ~hp.empty
    if outside.any():
        cp, _ = closest_points(cells, p1)
        p1[outside] = cp[outside]
    return SafeStep(p1, n_failed, int(outside.sum()))
