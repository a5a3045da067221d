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
            if self.workspace is not None and not points_in_polygon(self.center.position[None], self.workspace, GEOMETRY_TOL)[0]:
                raise ScenarioError(f"center.position: {self.center.position.tolist()} is outside the workspace polygon")
        _check_separation(starts, self.safety_radius, "start")
        _check_separation(goals, self.safety_radius, "goal")

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.starts)

    def replace(self, **changes) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)
