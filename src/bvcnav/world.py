"""The world model: a scenario's free space, and the one place that decides cells.

Every buffered Voronoi cell is clipped from a *base polygon* (Zhou et al. 2017,
eq. 4: ``BVC_i = P ∩ {half-planes of the neighbours}``). Which polygon ``P``
a robot starts from depends on the scenario:

``open``
    No workspace: the box :func:`bvcnav.cells.open_plane_bounds` of the
    positions that also holds every disc ``D(t_i, ||t_i - p_i||)`` around the
    targets ``t_i``. The closest point of cell ``i`` to ``t_i`` lies in that
    disc, so no controller result depends on the box.
``convex``
    ``[workspace] polygon`` (not eroded): the same polygon for every robot.
``regions``
    Regions and / or obstacles, or an eroded convex workspace
    (:class:`bvcnav.workspace.Workspace`): the eroded region holding each
    robot (the navigation layer's choice where regions overlap), cut by one
    separating half-plane per obstacle.

:class:`World` is built once per run; the simulator, the navigation layer's
vertex rule, the safety shield and the pictures all compute cells through
:meth:`World.cells`, so a picture shows exactly the cells a run used.
"""

from __future__ import annotations

import copy
from typing import Literal

import numpy as np

from .cells import Cells, compute_cells, open_plane_bounds
from .geometry.polygon import as_convex_polygon, count_outside_halfplanes, polygon_halfplanes
from .metrics import COLLISION_TOL
from .workspace import Workspace, workspace_of

__all__ = ["World"]

WorldKind = Literal["open", "convex", "regions"]


class World:
    """Free space of one scenario, and the cells of any configuration in it.

    Parameters
    ----------
    scenario : Scenario

    Attributes
    ----------
    kind : {"open", "convex", "regions"}
        Which base polygons cells start from (module docstring).
    safety_radius : float, m
    radii : float or (N,) array, m
        The robots' radii (``safety_radius`` for a uniform fleet).
    weights : (N,) array or None
        The robots' weights (weighted cells), None for the unweighted rule.
    polygon : (M, 2) array or None
        The convex workspace (``kind == "convex"``).
    model : Workspace or None
        Regions, obstacles and erosion (``kind == "regions"``).
    """

    def __init__(self, scenario) -> None:
        self.safety_radius = float(scenario.safety_radius)
        self.radii: float | np.ndarray = float(scenario.safety_radius)
        self.weights: np.ndarray | None = None
        self._set_fleet(scenario)
        self.model: Workspace | None = workspace_of(scenario)
        self.polygon = None if self.model is not None else scenario.workspace
        self.kind: WorldKind = "regions" if self.model is not None else "open" if self.polygon is None else "convex"
        self._halfplanes: tuple[np.ndarray, np.ndarray] | None = None  # A p <= b of the convex polygon
        self._ccw: np.ndarray | None = None  # the convex polygon, validated, CCW

    def _set_fleet(self, scenario) -> None:
        self.radii = scenario.robot_radii if scenario.radii is not None else float(scenario.safety_radius)
        self.weights = scenario.weights

    def for_fleet(self, scenario) -> World:
        """This world (same free space) for the robots of ``scenario`` (after robots joined or left)."""
        other = copy.copy(self)
        other._set_fleet(scenario)
        return other

    def base(self, positions: np.ndarray, targets: np.ndarray | None = None, region=None) -> dict:
        """Keyword arguments of :func:`bvcnav.compute_cells` that fix the base polygons.

        Parameters
        ----------
        positions : (N, 2) array, m
        targets : (N, 2) array, m, optional
            Where the robots aim this step (open plane: the box holds the
            disc around each target; default: the positions).
        region : (N,) int array, optional
            Region of each robot (``regions`` worlds; default: the first
            eroded region holding it).

        Returns
        -------
        dict with one of ``bounds``, ``workspace`` or ``base_polygons``.
        """
        if self.model is not None:
            return {"base_polygons": self.model.base_polygons(positions, region)}
        if self.polygon is not None:
            return {"workspace": self.polygon}
        return {"bounds": open_plane_bounds(positions, targets)}

    @staticmethod
    def extent(base: dict) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the box holding every base polygon of :meth:`base`, m."""
        verts = next(iter(base.values()))
        if isinstance(verts, tuple):  # base_polygons: (vertices, offsets)
            verts = verts[0]
        verts = np.asarray(verts, dtype=float)
        if len(verts) == 0:
            return np.zeros(2), np.zeros(2)
        return verts.min(axis=0), verts.max(axis=0)

    def cells(
        self,
        positions: np.ndarray,
        targets: np.ndarray | None = None,
        *,
        region=None,
        neighbours: str = "auto",
        graph=None,
    ) -> Cells:
        """Buffered Voronoi cells of ``positions`` in this world.

        Parameters
        ----------
        positions : (N, 2) array, m
        targets : (N, 2) array, m, optional
            See :meth:`base`.
        region : (N,) int array, optional
            See :meth:`base`.
        neighbours : str
            Neighbour backend for :func:`bvcnav.compute_cells`.
        graph : callable(positions, lo, hi) -> (ptr, idx) or None, optional
            Supplies the candidate-neighbour graph for the clipping box (the
            simulator's kinetic Delaunay repair); None triangulates afresh.

        Returns
        -------
        Cells
        """
        return compute_cells(
            positions,
            self.radii,
            weights=self.weights,
            **self._cell_args(positions, targets, region, neighbours, graph),
        )

    def geometric_step(
        self,
        positions: np.ndarray,
        targets: np.ndarray,
        max_step,
        *,
        region=None,
        neighbours: str = "auto",
        graph=None,
    ):
        """Zhou's geometric step in the cells of :meth:`cells`, clipped and used in one pass.

        Bit for bit ``geometric_step(self.cells(positions, targets, ...), positions,
        targets, max_step)`` (:func:`bvcnav.controllers.geometric.geometric_cells_step`)
        without materialising the cells' vertices.

        Parameters
        ----------
        positions, targets : (N, 2) array, m
        max_step : float or (N,) array, m
        region, neighbours, graph
            As :meth:`cells`.

        Returns
        -------
        FusedStep, or None when the cells need the two passes (per-robot radii
        or weights): the caller then uses :meth:`cells`.
        """
        from .controllers.geometric import geometric_cells_step

        if self.weights is not None or np.ndim(self.radii) != 0:
            return None
        kw = self._cell_args(positions, targets, region, neighbours, graph)
        return geometric_cells_step(positions, self.radii, targets, max_step, **kw)

    def _cell_args(self, positions, targets, region, neighbours, graph) -> dict:
        """Keyword arguments of :func:`bvcnav.compute_cells` for this world (base polygons, neighbours)."""
        base = self.base(positions, targets, region)
        if graph is None:
            nb = None
        elif self.kind == "open":  # the box of open_plane_bounds: corners 0 and 2 are its lo and hi
            box = base["bounds"]
            nb = graph(positions, box[0].copy(), box[2].copy())
        else:
            nb = graph(positions, *self.extent(base))
        if self.kind == "convex":
            # validated (CCW, collinear vertices dropped) once per world: compute_cells clips from this
            # very polygon given as ``bounds`` (a cheap convexity check) instead of re-validating the
            # workspace every step
            if self._ccw is None:
                self._ccw = np.ascontiguousarray(as_convex_polygon(self.polygon, "workspace"), dtype=float)
            base = {"bounds": self._ccw}
        return {"neighbours": "auto" if neighbours == "kinetic" else neighbours, "neighbour_graph": nb, **base}

    def holds(self, positions: np.ndarray, built_for: np.ndarray, targets: np.ndarray) -> bool:
        """Whether cells built for targets ``built_for`` serve ``targets`` too.

        Always true in bounded worlds. In the open plane the box of
        :meth:`base` for ``built_for`` must hold every disc
        ``D(t_i, ||t_i - p_i||)`` of the new targets, where the closest point
        of cell ``i`` to ``t_i`` lies.
        """
        if self.kind != "open":
            return True
        box = open_plane_bounds(positions, built_for)
        r = np.linalg.norm(targets - positions, axis=1)[:, None]
        return bool(np.all(targets - r >= box[0]) and np.all(targets + r <= box[2]))

    def outside(self, points: np.ndarray) -> np.ndarray:
        """(K,) bool: points where a robot (its disc, in eroded worlds) would not fit."""
        from .geometry.polygon import points_in_polygon
        from .tolerances import INSIDE_TOL

        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.model is not None:
            return self.model.violations(pts)
        if self.polygon is not None:
            return ~points_in_polygon(pts, self.polygon, INSIDE_TOL)
        return np.zeros(len(pts), dtype=bool)

    def violations(self, positions: np.ndarray) -> int:
        """Robots whose disc (eroded worlds) or centre lies outside the free space."""
        if self.model is not None:
            return self.model.count_violations(positions)
        if self.polygon is None:
            return 0
        if self._halfplanes is None:
            self._halfplanes = polygon_halfplanes(self.polygon)
        return count_outside_halfplanes(positions, *self._halfplanes, COLLISION_TOL)
