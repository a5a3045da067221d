"""The scenario: an immutable description of one multi-robot navigation task.

Fields mirror the TOML file format (see :mod:`bvcnav.scenarios.loader`).
Validation happens once, here, at construction; every message names the field
the way the TOML file does, e.g. ``robots[3].start: ...`` (robots from 0).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.polygon import as_convex_polygon, points_in_polygon

__all__ = ["Scenario", "CenterRegion", "ScenarioError"]

#: Tolerance (m) for "inside the workspace" and "at least 2 r_s apart" checks.
GEOMETRY_TOL = 1e-9


class ScenarioError(ValueError):
    """An invalid scenario; the message names the offending field."""


@dataclass(frozen=True)
class CenterRegion:
    """The disc ``C = {p : ||p - position|| <= radius}`` of spec eq. (3).

    Attributes
    ----------
    position : (2,) float array, m
    radius : float, m
    """

    position: np.ndarray
    radius: float

    def __post_init__(self):
        pos = _vector(self.position, "center.position")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "radius", _number(self.radius, "center.radius", positive=True))


def _number(value, field: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ScenarioError(f"{field}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(f"{field}: expected a finite number, got {v}")
    if positive and v <= 0:
        raise ScenarioError(f"{field}: expected a number > 0, got {v}")
    if nonneg and v < 0:
        raise ScenarioError(f"{field}: expected a number >= 0, got {v}")
    return v


def _vector(value, field: str) -> np.ndarray:
    if isinstance(value, np.ndarray):
        seq = value.tolist()
    else:
        seq = value
    if not isinstance(seq, (list, tuple)):
        raise ScenarioError(f"{field}: expected 2 numbers, got {type(value).__name__}")
    if len(seq) != 2:
        raise ScenarioError(f"{field}: expected 2 numbers, got {len(seq)}")
    out = np.array([_number(x, field) for x in seq])
    out.setflags(write=False)
    return out


def _points(value, field: str, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if not isinstance(value, np.ndarray) else value.astype(float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ScenarioError(f"{field}: expected an (N, 2) array, got shape {arr.shape}")
    if n is not None and len(arr) != n:
        raise ScenarioError(f"{field}: expected {n} rows (one per robot), got {len(arr)}")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ScenarioError(f"robots[{i}].{field[:-1]}: expected finite numbers, got {arr[i].tolist()}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def _check_separation(points: np.ndarray, safety_radius: float, kind: str) -> None:
    if len(points) < 2 or safety_radius == 0:
        if len(points) >= 2:
            d, j = cKDTree(points).query(points, k=2)
            zero = np.flatnonzero(d[:, 1] == 0)
            if len(zero):
                i = int(zero[0])
                raise ScenarioError(f"robots[{i}].{kind}: coincides with robots[{int(j[i, 1])}].{kind}")
        return
    limit = 2 * safety_radius - GEOMETRY_TOL
    d, j = cKDTree(points).query(points, k=2)
    close = np.flatnonzero(d[:, 1] < limit)
    if len(close):
        i = int(close[-1])
        k = int(j[i, 1])
        a, b = sorted((i, k))
        raise ScenarioError(
            f"robots[{b}].{kind}: {d[i, 1]:.6g} m from robots[{a}].{kind}, closer than "
            f"2*safety_radius = {2 * safety_radius:.6g} m"
        )


def _polygons(value, field: str) -> tuple:
    if isinstance(value, np.ndarray) and value.ndim == 2:
        raise ScenarioError(f"{field}: expected a list of polygons, got one (M, 2) array")
    if not isinstance(value, (list, tuple)) or not value:
        raise ScenarioError(f"{field}: expected a non-empty list of polygons, got {type(value).__name__}")
    out = []
    for k, poly in enumerate(value):
        try:
            out.append(as_convex_polygon(poly, field.format(k)))
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    return tuple(out)


def _check_workspace_model(sc: Scenario, set_) -> None:
    """Validate regions / obstacles / erode (see :mod:`bvcnav.workspace`)."""
    from ..workspace import Workspace, intersect_convex

    if sc.regions is not None:
        if sc.workspace is not None:
            raise ScenarioError("workspace.regions: give either workspace.polygon or workspace.regions, not both")
        set_("regions", _polygons(sc.regions, "workspace.regions[{}]"))
    if sc.obstacles is not None:
        set_("obstacles", _polygons(sc.obstacles, "obstacles[{}].polygon"))
        if sc.workspace is None and sc.regions is None:
            raise ScenarioError("obstacles: need a bounded workspace (workspace.polygon or workspace.regions)")
    if sc.erode is None:
        set_("erode", sc.regions is not None or sc.obstacles is not None)
    elif not isinstance(sc.erode, (bool, np.bool_)):
        raise ScenarioError(f"workspace.erode: expected true or false, got {sc.erode!r}")
    set_("erode", bool(sc.erode))
    if sc.erode and sc.workspace is None and sc.regions is None:
        raise ScenarioError("workspace.erode: needs workspace.polygon or workspace.regions")
    if sc.regions is None and sc.obstacles is None and not sc.erode:
        return
    if sc.center is not None and (sc.regions is not None or sc.obstacles is not None):
        raise ScenarioError(
            "center: not supported with workspace.regions or obstacles "
            "(routing through the regions replaces the two-phase strategy)"
        )
    regions = sc.regions if sc.regions is not None else (sc.workspace,)
    field = "workspace.regions" if sc.regions is not None else "workspace.polygon"
    margin = sc.safety_radius if sc.erode else 0.0
    ws = Workspace.build(regions, sc.obstacles or (), margin)
    for k, free in enumerate(ws.free_regions):
        if len(free) == 0:
            where = f"{field}[{k}]" if sc.regions is not None else field
            raise ScenarioError(f"{where}: too thin to hold a robot of safety_radius {sc.safety_radius:g} m")
    # The eroded regions must form one connected overlap graph.
    n = ws.n_regions
    seen = {0}
    frontier = [0]
    while frontier:
        a = frontier.pop()
        for b in range(n):
            if b not in seen and len(intersect_convex(ws.free_regions[a], ws.free_regions[b])):
                seen.add(b)
                frontier.append(b)
    if len(seen) < n:
        k = min(set(range(n)) - seen)
        eroded = " after erosion by safety_radius" if margin > 0 else ""
        raise ScenarioError(
            f"workspace.regions[{k}]: does not overlap the rest of the workspace{eroded} (the union must be connected)"
        )
    fit = " (eroded by safety_radius: the whole robot disc must fit)" if margin > 0 else ""
    where = "every region of workspace.regions" if sc.regions is not None else "workspace.polygon"
    for kind, pts in (("start", sc.starts), ("goal", sc.goals)):
        out = np.flatnonzero(~ws.in_regions(pts, GEOMETRY_TOL).any(axis=1))
        if len(out):
            i = int(out[0])
            raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside {where}{fit}")
        if ws.obstacles:
            dist, _ = ws.obstacle_distances(pts)
            bad = dist < margin - GEOMETRY_TOL
            if bad.any():
                i, j = (int(x) for x in np.argwhere(bad)[0])
                how = "inside" if dist[i, j] < 0 else f"within safety_radius ({dist[i, j]:.3g} m) of"
                raise ScenarioError(f"robots[{i}].{kind}: {how} obstacles[{j}]")


@dataclass(frozen=True, eq=False)
class Scenario:
    """A multi-robot navigation task (immutable; validated on construction).

    Attributes
    ----------
    name : str
    dt : float, s
        Time step of the single-integrator dynamics ``p[t+1] = p[t] + u[t] dt``.
    safety_radius : float, m
        ``r_s``; robots must stay at least ``2 r_s`` apart.
    max_speed : float, m/s
    goal_tolerance : float, m
        A robot has reached its goal when ``||p - goal|| <= goal_tolerance``.
    max_steps : int
        The run stops after this many steps.
    starts, goals : (N, 2) float arrays, m (read-only)
    workspace : (M, 2) float array or None
        Convex polygon (stored CCW); None is the open plane.
    center : CenterRegion or None
        Two-phase navigation: robots first enter this disc, then head to goals.
    regions : tuple of (M_k, 2) float arrays or None
        A non-convex workspace as a union of convex polygons (stored CCW);
        exclusive with ``workspace``. The union (after erosion) must be
        connected through overlaps. See :mod:`bvcnav.workspace`.
    obstacles : tuple of (E_j, 2) float arrays or None
        Static convex obstacles (stored CCW); need ``workspace`` or ``regions``.
    erode : bool or None
        Keep the whole robot disc inside (regions eroded and obstacles grown
        by ``r_s``). None means True with ``regions`` or ``obstacles`` and
        False otherwise (the spec's centres-only eq. 2); stored as a bool.

    Raises
    ------
    ScenarioError
        On any invalid field; the message names it (``robots[3].start: ...``).
    """

    name: str
    starts: np.ndarray
    goals: np.ndarray
    dt: float = 0.2
    safety_radius: float = 0.2
    max_speed: float = 1.0
    goal_tolerance: float = 0.05
    max_steps: int = 2000
    workspace: np.ndarray | None = None
    center: CenterRegion | None = None
    regions: tuple | None = None
    obstacles: tuple | None = None
    erode: bool | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError(f"name: expected a non-empty string, got {self.name!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("dt", _number(self.dt, "dt", positive=True))
        set_("safety_radius", _number(self.safety_radius, "safety_radius", nonneg=True))
        set_("max_speed", _number(self.max_speed, "max_speed", positive=True))
        set_("goal_tolerance", _number(self.goal_tolerance, "goal_tolerance", positive=True))
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, (int, np.integer)) or self.max_steps < 1:
            raise ScenarioError(f"max_steps: expected an integer >= 1, got {self.max_steps!r}")
        set_("max_steps", int(self.max_steps))
        starts = _points(self.starts, "starts")
        if len(starts) == 0:
            raise ScenarioError("robots: expected at least one robot")
        goals = _points(self.goals, "goals", len(starts))
        set_("starts", starts)
        set_("goals", goals)
        if self.workspace is not None:
            try:
                ws = as_convex_polygon(self.workspace, "workspace.polygon")
            except ValueError as exc:
                raise ScenarioError(str(exc)) from None
            set_("workspace", ws)
            for kind, pts in (("start", starts), ("goal", goals)):
                out = np.flatnonzero(~points_in_polygon(pts, ws, GEOMETRY_TOL))
                if len(out):
                    i = int(out[0])
                    raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside the workspace polygon")
        if self.center is not None:
            if not isinstance(self.center, CenterRegion):
                raise ScenarioError("center: expected a CenterRegion")
            if (
                self.workspace is not None
                and not points_in_polygon(self.center.position[None], self.workspace, GEOMETRY_TOL)[0]
            ):
                raise ScenarioError(
                    f"center.position: {self.center.position.tolist()} is outside the workspace polygon"
                )
        _check_workspace_model(self, set_)
        _check_separation(starts, self.safety_radius, "start")
        _check_separation(goals, self.safety_radius, "goal")

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.starts)

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
