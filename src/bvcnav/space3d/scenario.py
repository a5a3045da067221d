"""3D scenarios: an immutable description of a navigation task in space.

A scenario is 3D when its robots' ``start`` / ``goal`` have three numbers
(most of them: a document mixing lengths gets an error naming the odd one).
TOML format (the 2D keys, plus ``downwash``; the workspace is a box or a
convex polyhedron, the center region a ball)::

    name = "layers"
    dt = 0.2                   # s
    safety_radius = 0.2        # m: horizontal radius r of each robot
    downwash = 2.0             # vertical radius c * r (default 1: spheres)
    max_speed = 1.0            # m/s
    goal_tolerance = 0.05      # m
    max_steps = 2000
    [workspace]                # optional; robot centres stay inside
    box = [[-5.0, -5.0, 0.0], [5.0, 5.0, 4.0]]
    # or halfspaces = [[a_x, a_y, a_z, b], ...]  meaning a . x <= b
    [center]                   # optional; two-phase navigation through a ball
    position = [0.0, 0.0, 2.0]
    radius = 1.0
    [[robots]]
    start = [-4.0, 0.0, 1.0]
    goal = [4.0, 0.0, 1.0]

Robots are axis-aligned ellipsoids; starts (and goals) must be pairwise
``>= 2 r`` apart in the metric ``||(dx, dy, dz / c)||``
(:mod:`bvcnav.space3d.cells`). This module imports only NumPy, so scenario
errors answer fast.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..scenarios.model import (
    MAX_COORDINATE,
    MAX_DT,
    MAX_TRAJECTORY_BYTES,
    ScenarioError,
    _check_name,
    _number,
    show_value,
)
from ..tolerances import INSIDE_TOL

__all__ = ["Scenario3D", "CenterBall", "is_3d_document", "scenario3d_from_dict"]

_TOP_KEYS = {
    "name",
    "dt",
    "safety_radius",
    "max_speed",
    "goal_tolerance",
    "max_steps",
    "downwash",
    "workspace",
    "center",
    "robots",
}


def vector3(value, field: str) -> np.ndarray:
    """Three finite numbers as a read-only float array, or a ScenarioError naming ``field``."""
    seq = value.tolist() if isinstance(value, np.ndarray) and value.ndim == 1 else value
    if not isinstance(seq, (list, tuple)):
        raise ScenarioError(f"{field}: expected 3 numbers, got {type(value).__name__} {show_value(value)}")
    if len(seq) != 3:
        raise ScenarioError(f"{field}: expected 3 numbers, got {len(seq)}")
    out = np.array([_number(x, field) for x in seq])
    if np.abs(out).max() > MAX_COORDINATE:
        raise ScenarioError(f"{field}: coordinate beyond the supported range |x| <= {MAX_COORDINATE:g} m")
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class CenterBall:
    """The ball ``{p : ||p - position|| <= radius}`` robots pass through first (two-phase navigation).

    Attributes
    ----------
    position : (3,) float array, m
    radius : float, m
    """

    position: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "position", vector3(self.position, "center.position"))
        r = _number(self.radius, "center.radius", positive=True)
        if r > MAX_COORDINATE:
            raise ScenarioError(f"center.radius: expected at most {MAX_COORDINATE:g} m, got {r:.3g}")
        object.__setattr__(self, "radius", r)


def _points3(value, kind: str, n: int | None = None) -> np.ndarray:
    rows = value.tolist() if isinstance(value, np.ndarray) else list(value)
    if n is not None and len(rows) != n:
        raise ScenarioError(f"{kind}s: expected {n} rows (one per robot), got {len(rows)}")
    arr = np.array([vector3(r, f"robots[{i}].{kind}") for i, r in enumerate(rows)]).reshape(-1, 3)
    arr.setflags(write=False)
    return arr


def _separation_problem(points: np.ndarray, safety_radius: float, downwash: float, tol: float):
    """First pair closer than ``2 r_s`` in the scaled metric, or None."""
    from scipy.spatial import cKDTree  # only for validating many robots

    if len(points) < 2:
        return None
    q = points / np.array([1.0, 1.0, downwash])
    need = 2 * safety_radius - tol
    tree = cKDTree(q)
    d, j = tree.query(q, k=2)
    bad = np.flatnonzero(d[:, 1] < need) if safety_radius > 0 else np.flatnonzero(d[:, 1] == 0)
    if not len(bad):
        return None
    i = int(bad[0])
    return i, int(j[i, 1]), float(d[i, 1])


@dataclass(frozen=True)
class Scenario3D:
    """A multi-robot navigation task in 3D, validated once at construction.

    Attributes
    ----------
    name : str
    starts, goals : (N, 3) float arrays, m (read-only)
    dt : float, s
    safety_radius : float, m
        Horizontal radius ``r`` of each robot.
    max_speed : float, m/s
        Bound on the Euclidean speed.
    goal_tolerance : float, m
    max_steps : int
    downwash : float
        ``c``: robots are ellipsoids of vertical radius ``c r`` (1: spheres).
    box : (2, 3) float array or None
        ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``; robot centres stay inside.
    halfspaces : (W, 4) float array or None
        A convex polyhedron ``a . x <= b`` as rows ``[a_x, a_y, a_z, b]``
        (exclusive with ``box``).
    center : CenterBall or None

    Raises
    ------
    ScenarioError
        On any invalid field, naming it (``robots[3].start: ...``).
    """

    name: str
    starts: np.ndarray
    goals: np.ndarray
    dt: float = 0.2
    safety_radius: float = 0.2
    max_speed: float = 1.0
    goal_tolerance: float = 0.05
    max_steps: int = 2000
    downwash: float = 1.0
    box: np.ndarray | None = None
    halfspaces: np.ndarray | None = None
    center: CenterBall | None = None

    def __post_init__(self):
        with np.errstate(all="ignore"):
            self._validate()

    def _validate(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        _check_name(self.name)
        set_("dt", _number(self.dt, "dt", positive=True))
        if self.dt > MAX_DT:
            raise ScenarioError(f"dt: expected at most {MAX_DT:g} s, got {self.dt:.6g}")
        for key in ("safety_radius", "goal_tolerance", "max_speed", "downwash"):
            v = _number(getattr(self, key), key, positive=key != "safety_radius", nonneg=key == "safety_radius")
            if key != "max_speed" and v > MAX_COORDINATE:
                raise ScenarioError(f"{key}: expected at most {MAX_COORDINATE:g}, got {v:.3g}")
            set_(key, v)
        steps = self.max_steps
        if isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ScenarioError(f"max_steps: expected an integer >= 1, got {show_value(steps)}")
        set_("max_steps", int(steps))
        starts = _points3(self.starts, "start")
        if len(starts) == 0:
            raise ScenarioError("robots: expected at least one robot")
        goals = _points3(self.goals, "goal", len(starts))
        set_("starts", starts)
        set_("goals", goals)
        if (self.max_steps + 1) * len(starts) * 24 > MAX_TRAJECTORY_BYTES:
            most = MAX_TRAJECTORY_BYTES // (24 * len(starts)) - 1
            raise ScenarioError(f"max_steps: trajectory (max_steps + 1) * N * 24 bytes too large; use <= {most}")
        if self.box is not None and self.halfspaces is not None:
            raise ScenarioError("workspace: give either box or halfspaces, not both")
        if self.box is not None:
            rows = self.box.tolist() if isinstance(self.box, np.ndarray) else self.box
            if not isinstance(rows, (list, tuple)) or len(rows) != 2:
                raise ScenarioError(
                    f"workspace.box: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {show_value(rows)}"
                )
            box = np.array([vector3(r, f"workspace.box[{k}]") for k, r in enumerate(rows)])
            if not (box[0] < box[1]).all():
                raise ScenarioError(f"workspace.box: expected min < max on every axis, got {box.tolist()}")
            box.setflags(write=False)
            set_("box", box)
        if self.halfspaces is not None:
            hs = self._checked_halfspaces(self.halfspaces)
            set_("halfspaces", hs)
        if self.center is not None and not isinstance(self.center, CenterBall):
            raise ScenarioError(f"center: expected a CenterBall, got {type(self.center).__name__}")
        scale = max(float(np.abs(starts).max()), float(np.abs(goals).max()), 1.0)
        tol = max(INSIDE_TOL, 64 * float(np.spacing(scale)))
        step = self.max_speed * self.dt
        size = max(float(np.ptp(np.vstack([starts, goals]), axis=0).max()), 1.0)
        if not math.isfinite(step) or step > size:
            raise ScenarioError(
                f"max_speed: one step max_speed * dt = {step:.3g} m is larger than the scene ({size:.3g} m across)"
            )
        ws = self.workspace_halfspaces
        if ws is not None:
            a, b = ws
            for kind, pts in (("start", starts), ("goal", goals)):
                out = np.flatnonzero((pts @ a.T - b).max(axis=1) > tol)
                if len(out):
                    i = int(out[0])
                    raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside the workspace")
            if self.center is not None and (a @ self.center.position - b).max() > tol:
                raise ScenarioError(f"center.position: {self.center.position.tolist()} is outside the workspace")
        for kind, pts in (("start", starts), ("goal", goals)):
            bad = _separation_problem(pts, self.safety_radius, self.downwash, tol)
            if bad is not None:
                i, j, d = sorted(bad[:2]) + [bad[2]]
                raise ScenarioError(
                    f"robots[{j}].{kind}: {d:.6g} m from robots[{i}].{kind} (scaled by downwash {self.downwash:g}); "
                    f"robots need >= 2 * safety_radius = {2 * self.safety_radius:g} m"
                )

    @staticmethod
    def _checked_halfspaces(value) -> np.ndarray:
        rows = value.tolist() if isinstance(value, np.ndarray) else value
        if not isinstance(rows, (list, tuple)) or len(rows) < 4:
            raise ScenarioError(
                f"workspace.halfspaces: expected at least 4 rows [a_x, a_y, a_z, b], got {show_value(rows)}"
            )
        out = []
        for k, r in enumerate(rows):
            field = f"workspace.halfspaces[{k}]"
            if not isinstance(r, (list, tuple)) or len(r) != 4:
                raise ScenarioError(f"{field}: expected 4 numbers [a_x, a_y, a_z, b], got {show_value(r)}")
            row = np.array([_number(x, field) for x in r])
            norm = float(np.linalg.norm(row[:3]))
            if not norm > 0:
                raise ScenarioError(f"{field}: the normal (a_x, a_y, a_z) must be nonzero")
            out.append(row / norm)
        hs = np.array(out)
        hs.setflags(write=False)
        return hs

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.starts)

    @property
    def workspace_halfspaces(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(A (W, 3), b (W,))`` with unit rows, ``A x <= b``; None for open space."""
        if self.box is not None:
            eye = np.eye(3)
            return np.vstack([eye, -eye]), np.concatenate([self.box[1], -self.box[0]])
        if self.halfspaces is not None:
            return np.array(self.halfspaces[:, :3]), np.array(self.halfspaces[:, 3])
        return None

    def replace(self, **changes) -> Scenario3D:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _length(value) -> int | None:
    return len(value) if isinstance(value, (list, tuple)) else None


def _first_3d_position(data) -> str | None:
    """The first ``robots[i].start`` / ``.goal`` with 3 numbers, or None."""
    robots = data.get("robots") if isinstance(data, dict) else None
    if not isinstance(robots, list):
        return None
    for i, robot in enumerate(robots):
        if isinstance(robot, dict):
            for key in ("start", "goal"):
                if _length(robot.get(key)) == 3:
                    return f"robots[{i}].{key}"
    return None


def is_3d_document(data) -> bool:
    """Whether a parsed TOML document describes a 3D scenario.

    Robot positions (``start``, ``goal``) with 3 numbers must outnumber those
    with 2 (a tie is 2D): a document mixing lengths is then reported by the
    loader of its majority, naming the first odd position.
    """
    robots = data.get("robots") if isinstance(data, dict) else None
    if not isinstance(robots, list):
        return False
    lengths = [_length(r.get(k)) for r in robots if isinstance(r, dict) for k in ("start", "goal")]
    return lengths.count(3) > lengths.count(2)


def _table(value, field: str) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{field}: expected a table, got {type(value).__name__} {show_value(value)}")
    return value


def _unknown(table: dict, allowed: set[str], prefix: str) -> None:
    extra = sorted(str(k) for k in table if k not in allowed)
    if extra:
        where = f"{prefix}." if prefix else ""
        key = extra[0] if extra[0].isprintable() and len(extra[0]) <= 60 else show_value(extra[0], 60)
        raise ScenarioError(f"{where}{key}: unknown key (allowed: {', '.join(sorted(allowed))})")


def scenario3d_from_dict(data: dict) -> Scenario3D:
    """Build a :class:`Scenario3D` from a parsed TOML document (see the module docstring).

    Raises
    ------
    ScenarioError
        Naming the field; mixing 2- and 3-number positions names the first
        mismatching one (``robots[2].goal: expected 3 numbers like
        robots[0].start (a scenario is all 2D or all 3D), got 2``), where
        the first 3-number position makes the document 3D.
    """
    _unknown(data, _TOP_KEYS, "")
    for key in ("name", "robots"):
        if key not in data:
            raise ScenarioError(f"{key}: missing required key")
    robots = data["robots"]
    if not isinstance(robots, list) or not robots:
        raise ScenarioError("robots: expected at least one [[robots]] table")
    ref = _first_3d_position(data) or "a 3D scenario"
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    for i, robot in enumerate(robots):
        robot = _table(robot, f"robots[{i}]")
        _unknown(robot, {"start", "goal"}, f"robots[{i}]")
        for key, dest in (("start", starts), ("goal", goals)):
            if key not in robot:
                raise ScenarioError(f"robots[{i}].{key}: missing required key")
            length = _length(robot[key])
            if length is not None and length != 3:
                raise ScenarioError(
                    f"robots[{i}].{key}: expected 3 numbers like {ref} (a scenario is all 2D or all 3D), got {length}"
                )
            dest.append(vector3(robot[key], f"robots[{i}].{key}"))
    kwargs = {
        k: data[k] for k in ("dt", "safety_radius", "max_speed", "goal_tolerance", "max_steps", "downwash") if k in data
    }
    if "workspace" in data:
        ws = _table(data["workspace"], "workspace")
        _unknown(ws, {"box", "halfspaces"}, "workspace")
        if "box" not in ws and "halfspaces" not in ws:
            raise ScenarioError("workspace.box: missing required key (or give workspace.halfspaces)")
        if "box" in ws:
            kwargs["box"] = ws["box"]
        if "halfspaces" in ws:
            kwargs["halfspaces"] = ws["halfspaces"]
    if "center" in data:
        c = _table(data["center"], "center")
        _unknown(c, {"position", "radius"}, "center")
        for key in ("position", "radius"):
            if key not in c:
                raise ScenarioError(f"center.{key}: missing required key")
        kwargs["center"] = CenterBall(c["position"], c["radius"])
    return Scenario3D(name=data["name"], starts=np.array(starts), goals=np.array(goals), **kwargs)
