"""Scenario fields for goals that are not one fixed labelled point per robot.

``assignment``
    ``"labelled"`` (default: robot i goes to goal i) or ``"unlabelled"``:
    goals are a set, assigned by CAPT (minimum sum of squared distances,
    :func:`bvcnav.goals.assign_goals`) when the run starts, within each group,
    and stuck neighbours of a group may swap goals during the run.
``group``
    (N,) int: the ``[[groups]]`` table each robot came from (-1 for robots of
    ``[[robots]]``); unlabelled assignment never crosses groups.
``waypoints``, ``loop``
    Per robot, points to visit after its goal (in order; ``loop`` starts again
    from the goal); see :class:`bvcnav.missions.WaypointMission`.
``lifelong``
    :class:`Lifelong`: new tasks on arrival for ``duration_s`` seconds.

TOML::

    assignment = "unlabelled"        # optional, default "labelled"
    [[groups]]                       # optional, repeatable: n robots laid out in regions
    n = 25
    start_region = { center = [-40.0, -40.0], radius = 6.0 }   # or { polygon = [[x, y], ...] }
    goal_region = { center = [40.0, 40.0] }                    # a shared point: slots around it
    assignment = "unlabelled"        # optional, default: the scenario's
    [[robots]]
    start = [0.0, 0.0]
    goal = [5.0, 0.0]
    waypoints = [[5.0, 5.0], [0.0, 5.0]]   # optional, visited after goal, in order
    loop = true                             # optional
    [lifelong]                       # optional
    duration_s = 120.0
    seed = 0
    stations = [[x, y], ...]         # optional; default: uniform in the workspace box
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model import ScenarioError, as_vector_field, show_value

__all__ = ["Lifelong", "ASSIGNMENTS", "expand_groups", "check_mission_fields"]

ASSIGNMENTS = ("labelled", "unlabelled")


@dataclass(frozen=True)
class Lifelong:
    """Lifelong operation: a new task (goal) for every robot that arrives.

    Attributes
    ----------
    duration_s : float, s
        The run ends after this simulated time.
    seed : int
        Seeds the task stream.
    stations : (K, 2) float array or None, m
        Goals are drawn from these points; None: uniform in the workspace's
        bounding box (or the starts' and goals' box in the open plane).
    """

    duration_s: float
    seed: int = 0
    stations: np.ndarray | None = None

    def __post_init__(self) -> None:
        d = self.duration_s
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
            raise ScenarioError(f"lifelong.duration_s: expected a number > 0, got {show_value(d)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ScenarioError(f"lifelong.seed: expected an integer >= 0, got {show_value(self.seed)}")
        if self.stations is not None:
            st = np.array(
                [as_vector_field(s, f"lifelong.stations[{k}]") for k, s in enumerate(self.stations)], dtype=float
            ).reshape(-1, 2)
            if len(st) < 2:
                raise ScenarioError(f"lifelong.stations: expected at least 2 stations, got {len(st)}")
            st.setflags(write=False)
            object.__setattr__(self, "stations", st)


def _region(table, field: str) -> dict:
    if not isinstance(table, dict):
        raise ScenarioError(f"{field}: expected a table with polygon = [...] or center = [x, y] (and radius)")
    extra = sorted(set(table) - {"polygon", "center", "radius"})
    if extra:
        raise ScenarioError(f"{field}.{extra[0]}: unknown key (allowed: center, polygon, radius)")
    if ("polygon" in table) == ("center" in table):
        raise ScenarioError(f"{field}: give exactly one of polygon or center")
    if "polygon" in table:
        poly = table["polygon"]
        if not isinstance(poly, list) or len(poly) < 3:
            raise ScenarioError(f"{field}.polygon: expected at least 3 [x, y] points")
        return {"polygon": np.array([as_vector_field(v, f"{field}.polygon[{k}]") for k, v in enumerate(poly)])}
    out: dict = {"center": as_vector_field(table["center"], f"{field}.center")}
    if "radius" in table:
        r = table["radius"]
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r) or r <= 0:
            raise ScenarioError(f"{field}.radius: expected a number > 0, got {show_value(r)}")
        out["radius"] = float(r)
    return out


def expand_groups(data: dict, safety_radius: float) -> tuple[list, list, list]:
    """Robots of the ``[[groups]]`` tables: per group, starts, goals and assignment.

    Slots are hexagonal packings at spacing ``2 r_s + max(0.1 r_s, 1e-3 m)``
    kept ``r_s`` inside each region (:func:`bvcnav.goals.hexagonal_slots`).
    """
    from ..goals import hexagonal_slots

    groups = data.get("groups", [])
    if not isinstance(groups, list) or (("groups" in data) and not groups):
        raise ScenarioError("groups: expected one or more [[groups]] tables")
    spacing = 2 * safety_radius + max(0.1 * safety_radius, 1e-3)
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    assignments: list[str] = []
    for k, grp in enumerate(groups):
        where = f"groups[{k}]"
        if not isinstance(grp, dict):
            raise ScenarioError(f"{where}: expected a table")
        extra = sorted(set(grp) - {"n", "start_region", "goal_region", "assignment"})
        if extra:
            raise ScenarioError(f"{where}.{extra[0]}: unknown key (allowed: assignment, goal_region, n, start_region)")
        for key in ("n", "start_region", "goal_region"):
            if key not in grp:
                raise ScenarioError(f"{where}.{key}: missing required key")
        n = grp["n"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100_000:
            raise ScenarioError(f"{where}.n: expected an integer in 1..100000, got {show_value(n)}")
        assignment = grp.get("assignment", data.get("assignment", "labelled"))
        if assignment not in ASSIGNMENTS:
            raise ScenarioError(
                f"{where}.assignment: expected one of {', '.join(ASSIGNMENTS)}, got {show_value(assignment)}"
            )
        for key, dest in (("start_region", starts), ("goal_region", goals)):
            region = _region(grp[key], f"{where}.{key}")
            try:
                dest.append(hexagonal_slots(n, spacing, margin=safety_radius, field=f"{where}.{key}", **region))
            except ValueError as exc:
                raise ScenarioError(str(exc)) from None
        assignments.append(assignment)
    return starts, goals, assignments


def check_mission_fields(sc, set_) -> None:
    """Validate and normalise ``assignment``, ``group``, ``waypoints``, ``loop``, ``lifelong`` of a Scenario."""
    n = len(sc.starts)
    if sc.assignment not in ASSIGNMENTS:
        raise ScenarioError(f"assignment: expected one of {', '.join(ASSIGNMENTS)}, got {show_value(sc.assignment)}")
    if sc.group is not None:
        g = np.asarray(sc.group)
        if g.shape != (n,) or g.dtype.kind not in "iu":
            raise ScenarioError(f"groups: expected one integer group id per robot ({n}), got shape {g.shape}")
        g = g.astype(np.int64)
        g.setflags(write=False)
        set_("group", g)
    if sc.waypoints is not None:
        if len(sc.waypoints) != n:
            raise ScenarioError(f"robots[].waypoints: expected one list per robot ({n}), got {len(sc.waypoints)}")
        wps = []
        for i, w in enumerate(sc.waypoints):
            arr = np.array([as_vector_field(v, f"robots[{i}].waypoints[{k}]") for k, v in enumerate(w)], dtype=float)
            arr = arr.reshape(-1, 2)
            arr.setflags(write=False)
            wps.append(arr)
        set_("waypoints", tuple(wps))
    loop = np.zeros(n, dtype=bool) if sc.loop is None else np.asarray(sc.loop)
    if loop.shape != (n,) or loop.dtype != bool:
        raise ScenarioError(f"robots[].loop: expected true or false per robot ({n}), got {show_value(sc.loop)}")
    loop = loop.copy()
    loop.setflags(write=False)
    set_("loop", loop)
    if sc.lifelong is not None and not isinstance(sc.lifelong, Lifelong):
        raise ScenarioError(f"lifelong: expected a Lifelong, got {type(sc.lifelong).__name__}")
    if sc.lifelong is not None and sc.waypoints is not None and any(len(w) for w in sc.waypoints):
        raise ScenarioError("lifelong: not combinable with robots[].waypoints (tasks replace the waypoints)")
