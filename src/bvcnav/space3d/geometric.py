"""The geometric controller in 3D (Zhou et al. 2017, Algorithm 1).

Each robot moves towards the closest point ``c_i`` of its buffered cell to
its target, by at most ``max_speed * dt`` (Euclidean, real coordinates)::

    p_i' = p_i + min(1, v dt / ||c_i - p_i||) (c_i - p_i)

The cell is convex and holds ``p_i`` (collision-free configurations), so the
whole segment, and ``p_i'``, lies in the cell. The closest point is the exact
QP of :mod:`bvcnav.space3d.closest`. A robot whose own position is outside
its cell by more than ``INSIDE_TOL`` (touching robots, whose cells the
numerical margin moves a hair away from them, or a configuration that is not
collision-free) moves to the closest point of its cell to itself when that is
within one step (the cell's points are safe, Lemma 1), else stays put; so does
a robot whose cell is empty.
"""

from __future__ import annotations

import numpy as np

from ..tolerances import INSIDE_TOL
from .cells import Cells3D, as_points_3d

__all__ = ["geometric_step_3d"]


def geometric_step_3d(cells: Cells3D, targets, max_step: float) -> tuple[np.ndarray, int]:
    """Next positions of all robots.

    Parameters
    ----------
    cells : Cells3D
        Cells of the current positions.
    targets : (N, 3) array_like, m
    max_step : float, m
        ``max_speed * dt``.

    Returns
    -------
    positions : (N, 3) float array, m
    held : int
        Robots kept in place (empty cell, or more than a step outside their cell).
    """
    p = cells.positions
    g = as_points_3d(targets, "targets", cells.n_robots)
    c, ok = cells.closest_points(g)
    d = c - p
    length = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(length > max_step, max_step / length, 1.0)
    nxt = p + t[:, None] * d
    outside = ok & (cells.violation(p) > INSIDE_TOL) if cells.ptr[-1] else np.zeros(len(p), dtype=bool)
    if outside.any():
        back, _ = cells.closest_points(p)
        near = outside & (np.linalg.norm(back - p, axis=1) <= max_step)
        nxt[near] = back[near]
        outside &= ~near
    hold = ~ok | outside
    nxt[hold] = p[hold]
    return nxt, int(hold.sum())
