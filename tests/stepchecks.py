"""Shared safety checks for the property tests of navigation rules (targets only, never the cells)."""

from __future__ import annotations

import numpy as np


def inside(poly: np.ndarray, q: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether point ``q`` lies in the CCW convex polygon ``poly`` (edge-length-scaled tolerance, m)."""
    if len(poly) < 3:
        return False
    e = np.roll(poly, -1, axis=0) - poly
    w = q - poly
    return bool((e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0] >= -tol * (1 + np.hypot(e[:, 0], e[:, 1]))).all())


def min_pair(p: np.ndarray) -> float:
    """Smallest distance between two of the (N, 2) points ``p``, m (inf below 2 points)."""
    p = np.asarray(p, dtype=float)
    if len(p) < 2:
        return float("inf")
    return float(np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)].min())


def assert_steps_stay_in_cells(sim, steps: int, safety_radius: float, *, tol: float = 1e-9, label=None) -> None:
    """Step ``sim`` ``steps`` times; every robot must end each step in the cell it started it in
    (robots with an empty cell stay put) and every pair must stay ``>= 2 r_s`` apart (Zhou et al.
    2017, Theorem 1)."""
    for _ in range(steps):
        before = sim.cells
        nxt = np.array(sim.step())
        for i in range(len(nxt)):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, nxt[i], tol), (label, i)
        assert min_pair(nxt) >= 2 * safety_radius - 1e-9, label


def crowd_points(n: int, lattice: bool, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) points: the first n of a unit lattice (exact distance ties) or uniform in a box of the same size."""
    side = int(np.ceil(np.sqrt(n)))
    if lattice:
        return np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n].astype(float)
    return rng.uniform(0.0, 1.2 * side, (n, 2))
