"""The BVC safety shield: make any velocity command collision-free.

For positions ``p`` (N, 2), commanded velocities ``v`` (N, 2) and step ``dt``
the shield replaces each desired next position ``q_i = p_i + v_i dt`` by the
point of robot ``i``'s buffered Voronoi cell closest to it::

    q*_i = argmin_{x in BVC_i} ||x - q_i||,      v*_i = (q*_i - p_i) / dt

Every ``q*_i`` lies in ``BVC_i`` and the cells are ``>= 2 r_s`` apart (Zhou et
al. 2017, Lemma 1), so the shielded step is collision-free whatever ``v`` was,
as long as ``p`` is collision-free. A robot whose cell is empty (only possible
in a configuration that already collides) gets ``v* = 0``.

``"NAME+shield"`` controllers (registered for every baseline) run controller
``NAME`` and pass its next positions through the same projection.
"""

from __future__ import annotations

import inspect

import numpy as np

from .cells import Cells, closest_points, compute_cells, open_plane_bounds
from .controllers.base import Controller, StepInput, StepOutput
from .world import World

__all__ = ["safe_velocities", "shielded_positions", "shielded"]


def shielded_positions(cells: Cells, positions: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, int]:
    """Project desired next positions into the cells.

    Parameters
    ----------
    cells : Cells
        Buffered Voronoi cells of ``positions``.
    positions, desired : (N, 2) arrays, m

    Returns
    -------
    next_positions : (N, 2) array, m
        Closest point of each cell to ``desired``; ``positions[i]`` for an empty cell.
    projected : int
        Robots whose desired position was outside their cell.
    """
    q, inside = closest_points(cells, desired)
    empty = cells.counts == 0
    q[empty] = positions[empty]
    return q, int((~inside & ~empty).sum())


def safe_velocities(positions, velocities, safety_radius: float, dt: float, workspace=None) -> np.ndarray:
    """Velocities whose next positions lie in the buffered Voronoi cells.

    Parameters
    ----------
    positions : (N, 2) array, m
        A collision-free configuration (pairs ``>= 2 safety_radius`` apart).
    velocities : (N, 2) array, m/s
        Desired velocities, any magnitude.
    safety_radius : float, m
    dt : float, s
    workspace : (M, 2) convex polygon, m, optional

    Returns
    -------
    (N, 2) array, m/s
        ``(q*_i - p_i) / dt`` with ``q*_i`` the point of cell ``i`` closest to
        ``p_i + v_i dt`` (0 for an empty cell). Velocities already safe are kept.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[-1.0, 0.0], [1.0, 0.0]])
    >>> v = np.array([[2.0, 0.0], [-2.0, 0.0]])      # head-on, would swap places
    >>> safe_velocities(p, v, 0.2, 1.0).round(6)      # stop 2 r_s apart
    array([[ 0.8,  0. ],
           [-0.8,  0. ]])
    """
    p = np.asarray(positions, dtype=float)
    v = np.asarray(velocities, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions: expected an (N, 2) array, got shape {p.shape}")
    if v.shape != p.shape:
        raise ValueError(f"velocities: expected shape {p.shape} (one row per robot), got {v.shape}")
    if not dt > 0:
        raise ValueError(f"dt: expected a number > 0, got {dt}")
    desired = p + v * dt
    # The box holds every disc D(q_i, ||q_i - p_i||), so it never cuts the closest point.
    bounds = open_plane_bounds(p, desired) if workspace is None else None
    cells = compute_cells(p, safety_radius, workspace, bounds=bounds)
    q, _ = shielded_positions(cells, p, desired)
    return (q - p) / dt


class ShieldedController(Controller):
    """Run ``base`` without cells, then project its next positions into the cells."""

    uses_cells = True

    def __init__(self, base: Controller):
        self.base = base
        self.name = f"{base.name}+shield"

    def reset(self, scenario) -> None:
        super().reset(scenario)
        self.base.reset(scenario)

    def step(self, inp: StepInput) -> StepOutput:
        out = self.base.step(StepInput(inp.positions, inp.targets, None, inp.step, inp.world, inp.region))
        desired = np.asarray(out.positions, dtype=float)
        cells = inp.cells
        world = inp.world if inp.world is not None else World(self.scenario)
        if cells is None or not world.holds(inp.positions, inp.targets, desired):
            # open plane: the box built for the targets would cut the closest point to ``desired``
            cells = world.cells(inp.positions, desired, region=inp.region)
        q, projected = shielded_positions(cells, inp.positions, desired)
        return StepOutput(q, solver_failures=out.solver_failures, projections=projected)


def shielded(factory):
    """A controller factory ``NAME+shield`` with the same options as ``factory``.

    Parameters
    ----------
    factory : callable(**options) -> Controller

    Returns
    -------
    callable(**options) -> ShieldedController
    """

    def make(**options):
        return ShieldedController(factory(**options))

    make.__signature__ = inspect.signature(factory)
    make.__doc__ = f"{factory.__name__} wrapped by the BVC shield."
    return make
