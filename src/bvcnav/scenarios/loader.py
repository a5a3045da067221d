"""Scenario files (TOML).

Schema (``name`` and ``[[robots]]`` are required; the other top-level keys
default to the values shown; any key not listed here is an error)::

    name = "head_on"          # string
    dt = 0.2                  # s
    safety_radius = 0.2       # m; robots must stay >= 2*safety_radius apart
    max_speed = 1.0           # m/s
    goal_tolerance = 0.05     # m
    max_steps = 2000
    kinematics = "single_integrator"   # or "diff_drive" (unicycles with a heading)
    # max_turn_rate = 5.0     # rad/s, diff_drive only (default max_speed / safety_radius)
    # max_acceleration = 2.0  # m/s^2, diff_drive only (default unlimited)
    # max_turn_acceleration = 20.0  # rad/s^2, diff_drive only (default unlimited)
    [workspace]               # optional; simple polygon, CCW or CW; a non-convex one is
    polygon = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]]
    #                         # its hull minus convex pockets (obstacles)
    # or, instead of polygon, a non-convex workspace as a union of convex regions:
    # regions = [[[x, y], ...], [[x, y], ...]]
    # erode = true            # whole robot disc inside (default: true with regions
    #                         # or obstacles, false for a plain polygon: Guo & Zuo eq. 2)
    [[obstacles]]             # optional, repeatable; a simple static obstacle (cut into convex pieces)
    polygon = [[1.0, 1.0], [2.0, 1.0], [1.5, 2.0]]
    [center]                  # optional; two-phase navigation
    position = [0.0, 0.0]
    radius = 1.0
    [[robots]]                # one table per robot; start and goal required
    start = [-5.0, 0.0]
    goal = [5.0, 0.0]
    # radius = 0.3            # optional, m: this robot's radius (default safety_radius)
    # max_speed = 0.5         # optional, m/s (default the top-level max_speed)
    # weight = 2.0            # optional, > 0: share of each pair's free gap (default 1)
    # heading = 1.57          # optional, rad, diff_drive only (default: facing the first target)

A document whose first robot has a 3-number ``start`` is a 3D scenario
(:mod:`bvcnav.space3d.scenario`: ``[workspace] box``, a center ball,
``downwash``); :func:`load_scenario` returns a ``Scenario3D`` for it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .model import FLEET_FIELDS, CenterRegion, Scenario, ScenarioError, as_vector_field, show_value

if TYPE_CHECKING:
    from ..space3d.scenario import Scenario3D

__all__ = ["load_scenario", "scenario_from_dict"]

_TOP_KEYS = {
    "name",
    "dt",
    "safety_radius",
    "max_speed",
    "goal_tolerance",
    "max_steps",
    "workspace",
    "center",
    "robots",
    "obstacles",
    "assignment",
    "groups",
    "lifelong",
    "sensing",
    "kinematics",
    "max_turn_rate",
    "max_acceleration",
    "max_turn_acceleration",
}
_REQUIRED = ("name",)


def _unknown(table: dict, allowed: set[str], prefix: str) -> None:
    extra = sorted((str(k) for k in table if k not in allowed), key=str)
    if extra:
        where = f"{prefix}." if prefix else ""
        key = extra[0] if extra[0].isprintable() and len(extra[0]) <= 60 else show_value(extra[0], 60)
        raise ScenarioError(f"{where}{key}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _table(value, field: str) -> dict:
    if not isinstance(value, dict):
        raise ScenarioError(f"{field}: expected a table, got {type(value).__name__} {show_value(value)}")
    return value


def _polygon(poly, field: str) -> list:
    if not isinstance(poly, list):
        raise ScenarioError(f"{field}: expected a list of [x, y] pairs, got {type(poly).__name__} {show_value(poly)}")
    return [as_vector_field(v, f"{field}[{k}]") for k, v in enumerate(poly)]


def _fleet_defaults(data: dict) -> dict:
    """A robot's ``radius`` / ``max_speed`` / ``weight`` when its table does not give them."""
    return {
        "radius": data.get("safety_radius", Scenario.__dataclass_fields__["safety_radius"].default),
        "max_speed": data.get("max_speed", Scenario.__dataclass_fields__["max_speed"].default),
        "weight": 1.0,
    }


def _fleet(robots: list, data: dict) -> dict:
    """Per-robot ``radius`` / ``max_speed`` / ``weight`` as Scenario arrays (absent keys take the defaults)."""
    defaults = _fleet_defaults(data)
    out = {}
    for attr, key, _ in FLEET_FIELDS:
        if any(key in robot for robot in robots):
            out[attr] = [robot.get(key, defaults[key]) for robot in robots]
    return out


def scenario_from_dict(data: dict) -> Scenario:
    """Build a :class:`Scenario` from a parsed TOML document.

    Raises
    ------
    ScenarioError
        Naming the field, e.g. ``robots[3].start: expected 2 numbers, got 3``.
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario: expected a table of keys (name, robots, ...), got {type(data).__name__}")
    _unknown(data, _TOP_KEYS, "")
    for key in _REQUIRED:
        if key not in data:
            raise ScenarioError(f"{key}: missing required key")
    robots = data.get("robots", [])
    if not isinstance(robots, list) or (not robots and "groups" not in data):
        raise ScenarioError("robots: expected at least one [[robots]] table (or [[groups]])")
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    waypoints: list[list] = []
    loop: list[bool] = []
    for i, robot in enumerate(robots):
        robot = _table(robot, f"robots[{i}]")
        allowed = {"start", "goal", "waypoints", "loop", "heading", *(key for _, key, _ in FLEET_FIELDS)}
        _unknown(robot, allowed, f"robots[{i}]")
        for key, dest in (("start", starts), ("goal", goals)):
            if key not in robot:
                raise ScenarioError(f"robots[{i}].{key}: missing required key")
            dest.append(as_vector_field(robot[key], f"robots[{i}].{key}"))
        wp = robot.get("waypoints", [])
        if not isinstance(wp, list):
            raise ScenarioError(f"robots[{i}].waypoints: expected a list of [x, y] points, got {show_value(wp)}")
        waypoints.append(wp)
        if not isinstance(robot.get("loop", False), bool):
            raise ScenarioError(f"robots[{i}].loop: expected true or false, got {show_value(robot['loop'])}")
        loop.append(robot.get("loop", False))
    kwargs = {k: data[k] for k in ("dt", "safety_radius", "max_speed", "goal_tolerance", "max_steps") if k in data}
    kwargs.update(_fleet(robots, data))
    kwargs.update(_mission_kwargs(data, starts, goals, waypoints, loop))
    kwargs.update(_sensing_kwargs(data))
    kwargs.update(_kinematics_kwargs(data, robots, len(starts)))
    for attr, key, _ in FLEET_FIELDS:  # robots of [[groups]] take the scenario's values
        if attr in kwargs and len(kwargs[attr]) < len(starts):
            kwargs[attr] = kwargs[attr] + [_fleet_defaults(data)[key]] * (len(starts) - len(kwargs[attr]))
    if "workspace" in data:
        ws = _table(data["workspace"], "workspace")
        _unknown(ws, {"polygon", "regions", "erode"}, "workspace")
        if "polygon" not in ws and "regions" not in ws:
            raise ScenarioError("workspace.polygon: missing required key (or give workspace.regions)")
        if "polygon" in ws:
            kwargs["workspace"] = _polygon(ws["polygon"], "workspace.polygon")
        if "regions" in ws:
            regions = ws["regions"]
            if not isinstance(regions, list) or not regions:
                raise ScenarioError("workspace.regions: expected a list of polygons (lists of [x, y] pairs)")
            kwargs["regions"] = [_polygon(r, f"workspace.regions[{k}]") for k, r in enumerate(regions)]
        if "erode" in ws:
            if not isinstance(ws["erode"], bool):
                raise ScenarioError(f"workspace.erode: expected true or false, got {show_value(ws['erode'])}")
            kwargs["erode"] = ws["erode"]
    if "obstacles" in data:
        obstacles = data["obstacles"]
        if not isinstance(obstacles, list) or not obstacles:
            raise ScenarioError("obstacles: expected one or more [[obstacles]] tables")
        polys = []
        for k, ob in enumerate(obstacles):
            ob = _table(ob, f"obstacles[{k}]")
            _unknown(ob, {"polygon"}, f"obstacles[{k}]")
            if "polygon" not in ob:
                raise ScenarioError(f"obstacles[{k}].polygon: missing required key")
            polys.append(_polygon(ob["polygon"], f"obstacles[{k}].polygon"))
        kwargs["obstacles"] = polys
    if "center" in data:
        c = _table(data["center"], "center")
        _unknown(c, {"position", "radius"}, "center")
        for key in ("position", "radius"):
            if key not in c:
                raise ScenarioError(f"center.{key}: missing required key")
        kwargs["center"] = CenterRegion(as_vector_field(c["position"], "center.position"), c["radius"])
    return Scenario(name=data["name"], starts=np.array(starts), goals=np.array(goals), **kwargs)


def _sensing_kwargs(data: dict) -> dict:
    """``[sensing]``: noisy, range-limited, delayed sensing (:class:`bvcnav.sensing.SensingModel`)."""
    if "sensing" not in data:
        return {}
    from ..sensing import SensingModel

    try:
        return {"sensing": SensingModel.from_dict(_table(data["sensing"], "sensing"))}
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
        raise ScenarioError(str(exc)) from None


def _kinematics_kwargs(data: dict, robots: list, n: int) -> dict:
    """``kinematics``, ``max_turn_rate`` and ``[[robots]] heading`` for all ``n`` robots.

    Robots without a heading (also those of ``[[groups]]``) get NaN: facing their first target.
    """
    out = {k: data[k] for k in ("kinematics", "max_turn_rate") if k in data}
    out.update({k: data[k] for k in ("max_acceleration", "max_turn_acceleration") if k in data})
    if any("heading" in robot for robot in robots):
        given = [robot.get("heading", float("nan")) for robot in robots]
        out["headings"] = given + [float("nan")] * (n - len(given))
    return out


def _mission_kwargs(data: dict, starts: list, goals: list, waypoints: list, loop: list) -> dict:
    """``[[groups]]`` robots (appended to ``starts`` / ``goals``), ``assignment``, waypoints, ``[lifelong]``."""
    from .missions import ASSIGNMENTS, Lifelong, expand_groups

    out: dict = {}
    assignment = data.get("assignment", "labelled")
    if assignment not in ASSIGNMENTS:
        raise ScenarioError(f"assignment: expected one of {', '.join(ASSIGNMENTS)}, got {show_value(assignment)}")
    n_plain = len(starts)
    group = [np.full(n_plain, 0 if assignment == "unlabelled" else -1)]
    if "groups" in data:
        rs = data.get("safety_radius", 0.2)
        if isinstance(rs, bool) or not isinstance(rs, (int, float)) or not rs >= 0:
            raise ScenarioError(f"safety_radius: expected a number >= 0, got {show_value(rs)}")
        g_starts, g_goals, g_assign = expand_groups(data, float(rs))
        for k, (s, g, a) in enumerate(zip(g_starts, g_goals, g_assign)):
            starts.extend(s)
            goals.extend(g)
            waypoints.extend([[]] * len(s))
            loop.extend([False] * len(s))
            group.append(np.full(len(s), k + 1 if a == "unlabelled" else -1))
    if assignment == "unlabelled" or "groups" in data:
        gid = np.concatenate(group).astype(np.int64)
        if (gid >= 0).any():
            out["assignment"] = "unlabelled"
            out["group"] = gid
    if any(waypoints):
        out["waypoints"] = tuple(waypoints)
    if any(loop):
        out["loop"] = np.array(loop, dtype=bool)
    if "lifelong" in data:
        life = _table(data["lifelong"], "lifelong")
        _unknown(life, {"duration_s", "seed", "stations"}, "lifelong")
        if "duration_s" not in life:
            raise ScenarioError("lifelong.duration_s: missing required key")
        out["lifelong"] = Lifelong(life["duration_s"], life.get("seed", 0), life.get("stations"))
    return out


def load_scenario(path) -> Scenario | Scenario3D:
    """Load and validate a scenario TOML file (2D, or 3D when positions have 3 numbers).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Scenario or bvcnav.space3d.Scenario3D

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, bad TOML, or any invalid field.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read scenario file ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); save it as UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML ({' '.join(str(exc).split())})") from None
    from ..space3d.scenario import is_3d_document, scenario3d_from_dict  # NumPy only

    if is_3d_document(data):
        return scenario3d_from_dict(data)
    return scenario_from_dict(data)
