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

from ..cells import Cells, checked_cells, closest_points, compute_cells, open_plane_bounds
from ..validation import as_points, check_positive
from ..world import World
from .base import Controller, StepInput, StepOutput

__all__ = ["safe_velocities", "shielded_positions", "shielded"]


#: In :func:`safe_velocities`, displacements ``v dt`` longer than this many times
#: ``max(scene extent, 1 m)`` are shortened to it (same direction) first.
DISPLACEMENT_CAP = 1e3


def shielded_positions(cells: Cells, positions, desired) -> tuple[np.ndarray, int]:
    """Project desired next positions into the cells.

    Parameters
    ----------
    cells : Cells
        Buffered Voronoi cells of ``positions``.
    positions, desired : (N, 2) array_like, m
        Any real dtype and memory layout; never modified.

    Returns
    -------
    next_positions : (N, 2) float64 array, m
        Closest point of each cell to ``desired``; ``positions[i]`` for an empty cell.
    projected : int
        Robots whose desired position was outside their cell.
    """
    p = as_points(positions, "positions")
    checked_cells(cells, "cells", len(p))
    q, inside = closest_points(cells, as_points(desired, "desired", len(p)))
    empty = cells.counts == 0
    q[empty] = p[empty]
    return q, int((~inside & ~empty).sum())


def _displacements(p: np.ndarray, v: np.ndarray, dt: float, workspace) -> np.ndarray:
    """``v dt`` per robot, rows longer than the cap shortened to it without overflow.

    The cap is :data:`DISPLACEMENT_CAP` times the larger side of the bounding
    box of the robots (and the workspace), at least 1 m: a longer step leaves
    the closest point of a bounded cell essentially unchanged, and it keeps the
    clipping box (and so the rounding floor of the margin) at the scene's scale.
    """
    pts = p if workspace is None else np.vstack([p, as_points(workspace, "workspace")])
    cap = DISPLACEMENT_CAP * max(float((pts.max(axis=0) - pts.min(axis=0)).max()), 1.0)
    with np.errstate(over="ignore"):
        d = v * dt  # finite, or +-inf on overflow
        length = np.hypot(d[:, 0], d[:, 1])
    long = ~(length <= cap)
    if long.any():
        w = v[long]
        s = np.abs(w).max(axis=1)  # > 0: these rows are long, so not zero
        e = w / s[:, None]  # direction with components in [-1, 1]: no overflow
        d[long] = e * (cap / np.hypot(e[:, 0], e[:, 1]))[:, None]
    return d


def safe_velocities(
    positions, velocities, safety_radius: float | np.ndarray, dt: float, workspace=None, *, weights=None
) -> np.ndarray:
    """Velocities whose next positions lie in the buffered Voronoi cells.

    Parameters
    ----------
    positions : (N, 2) array_like, m
        A collision-free configuration (pairs ``>= 2 safety_radius`` apart,
        or ``>= r_i + r_j`` for per-robot radii).
        Any real dtype and memory layout; never modified.
    velocities : (N, 2) array_like, m/s
        Desired velocities, any finite magnitude (NaN and inf are refused).
        A displacement ``v_i dt`` longer than ``DISPLACEMENT_CAP`` (1000) times
        ``max(scene extent, 1 m)`` is first shortened to that length.
    safety_radius : float or (N,) array_like, m
        One radius, or one per robot (a mixed fleet).
    dt : float, s
        > 0.
    workspace : (M, 2) convex polygon, m, optional
    weights : (N,) array_like, optional
        Per-robot weights of the weighted cells (:func:`bvcnav.compute_cells`).

    Returns
    -------
    (N, 2) float64 array, m/s
        ``(q*_i - p_i) / dt`` with ``q*_i`` the point of cell ``i`` closest to
        ``p_i + v_i dt`` (0 for an empty cell). Velocities already safe are kept.

    Raises
    ------
    ValueError
        A malformed argument (the message names it), or coordinates too large
        for float64 to keep the buffer (:func:`bvcnav.cells.max_safe_coordinate`).

    Examples
    --------
    >>> import numpy as np
    >>> p = np.array([[-1.0, 0.0], [1.0, 0.0]])
    >>> v = np.array([[2.0, 0.0], [-2.0, 0.0]])      # head-on, would swap places
    >>> safe_velocities(p, v, 0.2, 1.0).round(6)      # stop 2 r_s apart
    array([[ 0.8,  0. ],
           [-0.8,  0. ]])
    """
    p = as_points(positions, "positions", min_rows=1)
    v = as_points(velocities, "velocities", len(p))
    dt = check_positive(dt, "dt")
    desired = p + _displacements(p, v, dt, workspace)
    # The box holds every disc D(q_i, ||q_i - p_i||), so it never cuts the closest point.
    bounds = open_plane_bounds(p, desired) if workspace is None else None
    cells = compute_cells(p, safety_radius, workspace, bounds=bounds, weights=weights)
    q, _ = shielded_positions(cells, p, desired)
    return (q - p) / dt


#: What a shielded base controller steers to (:class:`ShieldedController`).
AIMS = ("target", "cell", "wall")


class ShieldedController(Controller):
    """Run ``base`` without cells, then project its next positions into the cells.

    Parameters
    ----------
    base : Controller
        A controller that does not use the cells (``uses_cells = False``).
    aim : {"target", "cell", "wall"}
        What ``base`` steers to:

        ``"target"`` (default)
            the navigation layer's target.
        ``"cell"``
            the point of the robot's buffered Voronoi cell closest to the
            target, the goal point of the geometric BVC step (Zhou et al.
            2017, Algorithm 1).
        ``"wall"``
            the point of the robot's free-space polygon (the base polygon of
            its cell: region and obstacle half-planes, :meth:`bvcnav.World.base`)
            closest to the target; the target itself where the polygon holds it.

        The navigation layer's targets assume the BVC step: a robot whose
        waypoint is hidden behind a wall slides along the wall at full speed
        and round the corner. A velocity-space planner given the far target
        keeps only the component of its preferred velocity along the wall
        (RVO2's linear program, van den Berg et al. 2011, Sec. 5): against a
        wall nearly square to the target it creeps, stalls and never turns the
        corner of a door. ``"wall"`` slides along walls only and leaves the
        neighbours to the base controller; ``"cell"`` also slides along the
        neighbours' bisectors. Both help in one-way tunnels and closed
        corridors and cost robots on grid maps and in dead ends (docs/shield.md),
        so the default stays ``"target"``.
    """

    uses_cells = True

    def __init__(self, base: Controller, aim: str = "target"):
        if aim not in AIMS:
            raise ValueError(f"shield: option aim: expected one of {', '.join(AIMS)}, got {aim!r}")
        self.base = base
        self.aim = aim
        self.name = f"{base.name}+shield"

    def reset(self, scenario) -> None:
        super().reset(scenario)
        self.base.reset(scenario)

    def step(self, inp: StepInput) -> StepOutput:
        aim = self._aim(inp)
        out = self.base.step(StepInput(inp.positions, aim, None, inp.step, inp.world, inp.region))
        desired = np.array(out.positions, dtype=float)
        broken = ~np.isfinite(desired).all(axis=1)  # a base controller's NaN: stay put
        desired[broken] = inp.positions[broken]
        # each robot's own speed limit (mixed fleets), whatever the base controller assumed
        sc = self.scenario
        speeds = np.asarray(sc.robot_speeds if len(desired) == sc.n_robots else sc.max_speed, dtype=float)
        step = desired - inp.positions
        length = np.hypot(step[:, 0], step[:, 1])
        cap = np.broadcast_to(speeds * sc.dt, length.shape)
        over = length > cap
        desired[over] = inp.positions[over] + step[over] * (cap[over] / length[over])[:, None]
        cells = inp.cells
        world = inp.world if inp.world is not None else World(self.scenario)
        if cells is None or not world.holds(inp.positions, inp.targets, desired):
            # open plane: the box built for the targets would cut the closest point to ``desired``
            cells = world.cells(inp.positions, desired, region=inp.region)
        q, projected = shielded_positions(cells, inp.positions, desired)
        return StepOutput(q, solver_failures=out.solver_failures, projections=projected)

    def _aim(self, inp: StepInput) -> np.ndarray:
        """(N, 2) points the base controller steers to (see ``aim``), m."""
        t = np.asarray(inp.targets, dtype=float)
        if self.aim == "target" or inp.cells is None:
            return t
        if self.aim == "cell":
            cells = inp.cells
        else:
            world = inp.world if inp.world is not None else World(self.scenario)
            base = world.base(inp.positions, t, inp.region)
            if "base_polygons" not in base:  # one convex polygon (or the open plane): no wall hides a target
                return t
            verts, offsets = base["base_polygons"]
            n = len(offsets) - 1
            cells = Cells(verts, offsets, np.zeros(n + 1, dtype=np.int64), np.zeros(0, dtype=np.int64))
        q, _ = closest_points(cells, t)
        empty = ~np.isfinite(q).all(axis=1)
        q[empty] = t[empty]
        return q


def shielded(factory):
    """A controller factory ``NAME+shield`` with the same options as ``factory``.

    Parameters
    ----------
    factory : callable(**options) -> Controller

    Returns
    -------
    callable(**options) -> ShieldedController
    """

    def make(aim: str = "target", **options):
        return ShieldedController(factory(**options), aim=aim)

    sig = inspect.signature(factory)
    aim = inspect.Parameter("aim", inspect.Parameter.KEYWORD_ONLY, default="target", annotation=str)
    params = [
        q.replace(kind=q.KEYWORD_ONLY) if q.kind in (q.POSITIONAL_ONLY, q.POSITIONAL_OR_KEYWORD) else q
        for q in sig.parameters.values()
    ]
    var = [q for q in params if q.kind is q.VAR_KEYWORD]
    make.__signature__ = sig.replace(parameters=[*(q for q in params if q not in var), aim, *var])
    make.__doc__ = f"{factory.__name__} wrapped by the BVC shield."
    return make
