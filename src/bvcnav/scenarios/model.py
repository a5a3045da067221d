"""The scenario: an immutable description of one multi-robot navigation task.

Fields mirror the TOML file format (see :mod:`bvcnav.scenarios.loader`).
Validation happens once, here, at construction; every message names the field
the way the TOML file does, e.g. ``robots[3].start: ...`` (robots from 0).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..geometry.polygon import as_convex_polygon, points_in_polygon
from ..geometry.simple_polygon import as_simple_polygon, hull_and_pockets, obstacle_pieces, point_locations
from ..tolerances import INSIDE_TOL

if TYPE_CHECKING:
    from ..sensing import SensingModel
    from .missions import Lifelong

__all__ = [
    "Scenario",
    "CenterRegion",
    "FLEET_FIELDS",
    "KINEMATICS",
    "ScenarioError",
    "MAX_COORDINATE",
    "MAX_DT",
    "MAX_NAME_LENGTH",
    "MAX_TRAJECTORY_BYTES",
    "MIN_SCENE_SIZE",
    "RESOLUTION_FRACTION",
    "RESOLUTION_ULPS",
]


#: Largest accepted coordinate magnitude, m (also bounds safety_radius,
#: goal_tolerance and center.radius).
MAX_COORDINATE = 1e12

#: Float64 must resolve positions: ``RESOLUTION_ULPS * ulp(max |x|)`` must not
#: exceed ``RESOLUTION_FRACTION * ell``, ``ell = min(safety_radius, goal_tolerance)``
#: (goal_tolerance alone when safety_radius = 0). At the default radii this
#: allows |x| up to about 2e9 m.
RESOLUTION_ULPS = 64
RESOLUTION_FRACTION = 1e-3

#: Largest accepted time step, s.
MAX_DT = 3600.0

#: A recorded trajectory, ``(max_steps + 1) * N * 2`` float64, must fit in this many bytes.
MAX_TRAJECTORY_BYTES = 2**34  # 16 GiB

#: Longest accepted ``name`` (characters, and bytes in UTF-8).
MAX_NAME_LENGTH = 255

#: One step, ``max_speed * dt``, may be at most ``max(scene size, MIN_SCENE_SIZE)`` (m).
MIN_SCENE_SIZE = 1.0


class ScenarioError(ValueError):
    """An invalid scenario; the message (one line) names the offending field."""


def show_value(value, limit: int = 40) -> str:
    """A short one-line repr of a user value for error messages."""
    try:
        text = repr(value)
    except Exception:  # a hostile __repr__ must not mask the real error
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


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
        pos = as_vector_field(self.position, "center.position")
        _check_coordinates(pos[None], "center.position", single=True)
        object.__setattr__(self, "position", pos)
        radius = _number(self.radius, "center.radius", positive=True)
        if radius > MAX_COORDINATE:
            raise ScenarioError(f"center.radius: expected at most {MAX_COORDINATE:g} m, got {radius:.3g}")
        object.__setattr__(self, "radius", radius)


def _number(value, field: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ScenarioError(f"{field}: expected a number, got {type(value).__name__} {show_value(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ScenarioError(f"{field}: expected a finite number, got an integer of {len(str(value))} digits") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{field}: expected a finite number, got {v}")
    if positive and v <= 0:
        raise ScenarioError(f"{field}: expected a number > 0, got {v}")
    if nonneg and v < 0:
        raise ScenarioError(f"{field}: expected a number >= 0, got {v}")
    return v


def as_vector_field(value, field: str) -> np.ndarray:
    if isinstance(value, np.ndarray):
        seq = value.tolist() if value.ndim == 1 else value
    else:
        seq = value
    if not isinstance(seq, (list, tuple)):
        shape = f" of shape {value.shape}" if isinstance(value, np.ndarray) else ""
        raise ScenarioError(f"{field}: expected 2 numbers, got {type(value).__name__}{shape} {show_value(value)}")
    if len(seq) != 2:
        raise ScenarioError(f"{field}: expected 2 numbers, got {len(seq)}")
    out = np.array([_number(x, field) for x in seq])
    out.setflags(write=False)
    return out


def _array2(value, field: str) -> np.ndarray:
    """``value`` as a float array of shape (M, 2), or a ScenarioError naming ``field``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(f"{field}: expected a list of [x, y] pairs, got {show_value(value)}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ScenarioError(f"{field}: expected a list of [x, y] pairs (shape (M, 2)), got shape {arr.shape}")
    return arr


def _points(value, field: str, n: int | None = None) -> np.ndarray:
    kind = field[:-1]  # starts -> start
    if isinstance(value, (list, tuple)):
        for i, row in enumerate(value):  # name the robot, not the array
            if not (isinstance(row, np.ndarray) and row.shape == (2,) and row.dtype.kind == "f"):
                as_vector_field(row, f"robots[{i}].{kind}")
    arr = _array2(value, field)
    if n is not None and len(arr) != n:
        raise ScenarioError(f"{field}: expected {n} rows (one per robot), got {len(arr)}")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ScenarioError(f"robots[{i}].{kind}: expected finite numbers, got {arr[i].tolist()}")
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def builtin_count(value, field: str, *, minimum: int = 1) -> int:
    """An integer parameter of a built-in generator (``n``, ``per_side``, ...), checked."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ScenarioError(f"{field}: expected an integer, got {type(value).__name__} {show_value(value)}")
    if value < minimum:
        raise ScenarioError(f"{field}: expected an integer >= {minimum}, got {value}")
    return int(value)


def builtin_length(value, field: str, *, nonneg: bool = False) -> float:
    """A length parameter (m) of a built-in generator: finite, > 0 (or >= 0), at most MAX_COORDINATE."""
    v = _number(value, field, positive=not nonneg, nonneg=nonneg)
    if v > MAX_COORDINATE:
        raise ScenarioError(f"{field}: expected at most {MAX_COORDINATE:g} m, got {v:.3g}")
    return v


def check_run_size(n: int, max_steps) -> None:
    """Refuse runs whose trajectory ``(max_steps + 1, n, 2)`` float64 exceeds MAX_TRAJECTORY_BYTES.

    Built-in generators call it before they allocate ``n`` robots.
    """
    if isinstance(max_steps, (bool, np.bool_)) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ScenarioError(f"max_steps: expected an integer >= 1, got {show_value(max_steps)}")
    if (int(max_steps) + 1) * n * 16 > MAX_TRAJECTORY_BYTES:
        most = MAX_TRAJECTORY_BYTES // (16 * n) - 1
        if most < 1:
            raise ScenarioError(
                f"robots: {n} robots are too many: one step of the trajectory needs {2 * n * 16 / 2**30:.3g} GiB "
                f"and the limit is {MAX_TRAJECTORY_BYTES / 2**30:g} GiB; "
                f"use at most {MAX_TRAJECTORY_BYTES // 32} robots"
            )
        raise ScenarioError(
            f"max_steps: a trajectory of {show_value(max_steps, 24)} steps x {n} robots needs more than "
            f"{MAX_TRAJECTORY_BYTES / 2**30:g} GiB ((max_steps + 1) * N * 16 bytes); use max_steps <= {most}"
        )


def _check_coordinates(arr: np.ndarray, field: str, *, single: bool = False) -> None:
    """Refuse coordinates beyond ``MAX_COORDINATE`` (``field`` formats with the row index)."""
    if not arr.size:
        return
    big = np.abs(arr).max(axis=1) > MAX_COORDINATE
    if big.any():
        k = int(np.flatnonzero(big)[0])
        where = field if single else field.format(k)
        raise ScenarioError(
            f"{where}: coordinate {float(np.abs(arr[k]).max()):.3g} m is beyond the supported range "
            f"|x| <= {MAX_COORDINATE:g} m (hint: express positions relative to a local origin)"
        )


def _check_resolution(fields: list[tuple[str, np.ndarray]], safety_radius: float, goal_tolerance: float) -> float:
    """Refuse coordinates where float64 cannot resolve positions; returns max |x| (m)."""
    big, where = 0.0, ""
    for field, arr in fields:
        if arr.size and float(np.abs(arr).max()) > big:
            big, where = float(np.abs(arr).max()), field
    ell, which = goal_tolerance, "goal_tolerance"
    if 0 < safety_radius < goal_tolerance:
        ell, which = safety_radius, "safety_radius"
    ulp = float(np.spacing(big))
    if RESOLUTION_ULPS * ulp > RESOLUTION_FRACTION * ell:
        raise ScenarioError(
            f"{where}: float64 resolves coordinates near {big:.3g} m only to {ulp:.3g} m; need "
            f"{RESOLUTION_ULPS} ulp <= {RESOLUTION_FRACTION:g} * {which} = {RESOLUTION_FRACTION * ell:.3g} m "
            "(hint: express positions relative to a local origin)"
        )
    return big


def _name_rows(fields, starts: np.ndarray, goals: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Fields for :func:`_check_resolution`, with the largest robot row named (``robots[3].start``)."""
    out = []
    for field, arr in fields:
        if field.startswith("robots[]"):
            kind = field.split(".")[1]
            i = int(np.argmax(np.abs(arr).max(axis=1)))
            out.append((f"robots[{i}].{kind}", arr[i : i + 1]))
        else:
            out.append((field, arr))
    return out


def _check_name(name) -> None:
    """``name``: a non-empty line of printable text, at most ``MAX_NAME_LENGTH`` characters.

    Any such name is fine: the CLI maps it to one safe directory name
    (``out/<safe name>/``), so ``/`` or ``..`` in a name never escape ``out/``.
    """
    if not isinstance(name, str):
        raise ScenarioError(f"name: expected a string, got {type(name).__name__} {show_value(name)}")
    if not name.strip():
        raise ScenarioError(f"name: expected a non-empty string, got {show_value(name)}")
    if len(name) > MAX_NAME_LENGTH or len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_LENGTH:
        raise ScenarioError(f"name: expected at most {MAX_NAME_LENGTH} characters (UTF-8 bytes), got {len(name)}")
    bad = next((c for c in name if not c.isprintable() or "\ud800" <= c <= "\udfff"), None)
    if bad is not None:
        raise ScenarioError(
            f"name: {show_value(name)} contains {bad!r} at index {name.index(bad)} (use printable characters)"
        )


def _check_separation(points: np.ndarray, safety_radius: float, kind: str, tol: float) -> None:
    """Pairs of starts (goals) must be >= 2 r_s apart (distinct when r_s = 0)."""
    if len(points) < 2:
        return
    from scipy.spatial import cKDTree  # SciPy only when there are two robots to compare

    d, j = cKDTree(points).query(points, k=2)
    # With duplicates the query may list the point itself second: take the other one.
    other = np.where(j[:, 1] == np.arange(len(points)), j[:, 0], j[:, 1])
    need = 2 * safety_radius
    close = np.flatnonzero(d[:, 1] <= 0.0) if need == 0 else np.flatnonzero(d[:, 1] < need - tol)
    if len(close):
        i = int(close[0])
        a, b = sorted((i, int(other[i])))
        if need == 0:
            raise ScenarioError(
                f"robots[{a}].{kind} and robots[{b}].{kind} coincide at {points[a].tolist()}, need distinct "
                "points (safety_radius = 0)"
            )
        raise ScenarioError(
            f"robots[{a}].{kind} and robots[{b}].{kind} are {d[i, 1]:.6g} m apart, need >= {need:.6g} (2*safety_radius)"
        )


def _polygons(value, field: str, item: str, check=None) -> tuple:
    """A tuple of validated polygons (``check``: :func:`_convex` by default); ``item`` formats with the index."""
    check = _convex if check is None else check
    if isinstance(value, np.ndarray):
        if value.ndim == 2:
            raise ScenarioError(
                f"{field}: expected a list of polygons, got one {value.shape} array (hint: wrap it in a list)"
            )
        if value.ndim != 3:
            raise ScenarioError(f"{field}: expected a list of (M, 2) polygons, got an array of shape {value.shape}")
        value = list(value)
    if not isinstance(value, (list, tuple)) or not value:
        raise ScenarioError(f"{field}: expected a non-empty list of polygons, got {type(value).__name__}")
    return tuple(check(poly, item.format(k)) for k, poly in enumerate(value))


def _convex(value, field: str) -> np.ndarray:
    """One validated convex polygon (CCW); coordinates checked before any arithmetic."""
    return _checked_polygon(value, field, as_convex_polygon)


def _simple(value, field: str) -> np.ndarray:
    """One validated simple polygon, convex or not (CCW); coordinates checked before any arithmetic."""
    return _checked_polygon(value, field, as_simple_polygon)


def _checked_polygon(value, field: str, make) -> np.ndarray:
    arr = _array2(value, field)
    bad = ~np.all(np.isfinite(arr), axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ScenarioError(f"{field}[{k}]: expected finite numbers, got {arr[k].tolist()}")
    _check_coordinates(arr, field + "[{}]")
    try:
        return make(arr, field)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def _set_obstacles(sc: Scenario, set_, pockets: list[np.ndarray], fields: list) -> list[tuple[str, np.ndarray]]:
    """Obstacles as convex pieces: the user's (a non-convex one cut into pieces), then the workspace's pockets.

    ``sc._obstacle_labels[j]`` names the field obstacle ``j`` came from, for messages.
    A plain non-convex ``workspace.polygon`` keeps Guo & Zuo's centres-only default
    (``erode = false``) like a convex one. Returns the user's non-convex obstacles
    (label, polygon), whose seams between pieces :func:`_check_nonconvex_points` covers.
    """
    pieces: list[np.ndarray] = []
    labels: list[str] = []
    nonconvex: list[tuple[str, np.ndarray]] = []
    if sc.obstacles is not None:
        user = _polygons(sc.obstacles, "obstacles", "obstacles[{}].polygon", check=_simple)
        for k, poly in enumerate(user):
            parts = obstacle_pieces(poly, f"obstacles[{k}].polygon")
            pieces += parts
            labels += [f"obstacles[{k}]"] * len(parts)
            if len(parts) != 1 or len(parts[0]) != len(poly):
                nonconvex.append((f"obstacles[{k}]", poly))
        fields += [(f"obstacles[{k}].polygon", o) for k, o in enumerate(user)]
    elif sc.erode is None:
        set_("erode", False)
    pieces += pockets
    labels += ["the wall of workspace.polygon"] * len(pockets)
    set_("obstacles", tuple(pieces))
    set_("_obstacle_labels", tuple(labels))
    return nonconvex


def _check_nonconvex_points(sc: Scenario, polygon, obstacles: list[tuple[str, np.ndarray]], tol: float) -> None:
    """Starts and goals against the user's own non-convex polygons (their pieces' seams included).

    A point on the seam of two pockets is in no piece's interior, yet outside the
    user's room; one on the seam of an obstacle's pieces is inside the obstacle.
    """
    for kind, pts in (("start", sc.starts), ("goal", sc.goals)):
        if polygon is not None:
            inside, near = point_locations(pts, polygon, tol)
            out = np.flatnonzero(~(inside | near))
            if len(out):
                i = int(out[0])
                raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside the workspace polygon")
        for label, poly in obstacles:
            inside, _ = point_locations(pts, poly, tol)
            if inside.any():
                i = int(np.flatnonzero(inside)[0])
                raise ScenarioError(f"robots[{i}].{kind}: inside {label}")


def _obstacle_label(sc: Scenario, j: int) -> str:
    labels = getattr(sc, "_obstacle_labels", None)
    return labels[j] if labels is not None and j < len(labels) else f"obstacles[{j}]"


def _eroded_by(margin: float) -> str:
    return f" eroded by safety_radius {margin:g} m" if margin > 0 else ""


def _check_workspace_model(sc: Scenario, set_, tol: float) -> None:
    """Validate erode and the regions / obstacles model (see :mod:`bvcnav.workspace`).

    The polygons themselves are already validated (convex, coordinates in range).
    """
    from ..geometry.convex import intersect_convex
    from ..workspace import workspace_of

    if sc.regions is not None and sc.workspace is not None:
        raise ScenarioError("workspace.regions: give either workspace.polygon or workspace.regions, not both")
    if sc.erode is None:
        set_("erode", sc.regions is not None or sc.obstacles is not None)
    elif not isinstance(sc.erode, (bool, np.bool_)):
        raise ScenarioError(f"workspace.erode: expected true or false, got {sc.erode!r}")
    set_("erode", bool(sc.erode))
    if sc.erode and sc.workspace is None and sc.regions is None and sc.obstacles is None:
        raise ScenarioError("workspace.erode: needs workspace.polygon, workspace.regions or obstacles")
    if sc.regions is None and sc.obstacles is None and not sc.erode:
        return
    if sc.center is not None and (sc.regions is not None or sc.obstacles is not None):
        raise ScenarioError(
            "center: not supported with workspace.regions, obstacles or a non-convex workspace.polygon "
            "(routing through the regions replaces the two-phase strategy)"
        )
    field = "workspace.regions" if sc.regions is not None else "workspace.polygon"
    if sc.workspace is None and sc.regions is None:
        field = "the open plane"
    margin = sc.safety_radius if sc.erode else 0.0
    ws = workspace_of(sc)  # built once per scenario and shared with the run
    assert ws is not None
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
    where = "every region of workspace.regions" if sc.regions is not None else field
    for kind, pts in (("start", sc.starts), ("goal", sc.goals)):
        out = np.flatnonzero(~ws.in_regions(pts, tol).any(axis=1))
        if len(out):
            i = int(out[0])
            raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside {where}{fit}")
        if ws.obstacles:
            dist, _ = ws.obstacle_distances(pts)
            bad = dist < margin - tol
            if bad.any():
                i, j = (int(x) for x in np.argwhere(bad)[0])
                how = "inside" if dist[i, j] < 0 else f"within safety_radius ({dist[i, j]:.3g} m) of"
                raise ScenarioError(f"robots[{i}].{kind}: {how} {_obstacle_label(sc, j)}")
    if sc.regions is not None or sc.obstacles is not None:
        # An accepted scenario is routable: the router simulate uses must find every route.
        from ..navigation.routing import NoRouteError, Router

        try:
            Router(sc, workspace=ws)
        except NoRouteError as exc:
            i = exc.robot
            raise ScenarioError(
                f"robots[{i}].goal: {sc.goals[i].tolist()} is not reachable from robots[{i}].start "
                f"{sc.starts[i].tolist()} through the free space (regions{_eroded_by(margin)} minus obstacles grown "
                "by the margin): a passage is too narrow or closed"
            ) from None


def _per_robot(values, default: float, n: int) -> np.ndarray:
    if values is None:
        out = np.full(n, float(default))
        out.setflags(write=False)
        return out
    return values


#: Per-robot fields: (Scenario attribute, TOML key in [[robots]], requirement).
FLEET_FIELDS = (("radii", "radius", "nonneg"), ("speeds", "max_speed", "positive"), ("weights", "weight", "positive"))


def _check_fleet_fields(sc: Scenario, set_, n: int) -> None:
    """Validate ``radii``, ``speeds``, ``weights``: None or (n,) finite numbers; stored read-only.

    Values equal for every robot are kept (a fleet may state its one radius per robot).
    """
    for attr, key, need in FLEET_FIELDS:
        value = getattr(sc, attr)
        if value is None:
            continue
        seq = value.tolist() if isinstance(value, np.ndarray) else value
        if not isinstance(seq, (list, tuple)) or len(seq) != n:
            got = f"{len(seq)} values" if isinstance(seq, (list, tuple)) else type(value).__name__
            raise ScenarioError(f"{attr}: expected one number per robot ({n}), got {got}")
        pos, nonneg = need == "positive", need == "nonneg"
        arr = np.array([_number(x, f"robots[{i}].{key}", positive=pos, nonneg=nonneg) for i, x in enumerate(seq)])
        if attr == "radii" and arr.size and arr.max() > MAX_COORDINATE:
            i = int(np.argmax(arr))
            raise ScenarioError(f"robots[{i}].radius: expected at most {MAX_COORDINATE:g} m, got {arr[i]:.3g}")
        arr.setflags(write=False)
        set_(attr, arr)


def _smallest_radius(sc: Scenario) -> float:
    """The radius the coordinate resolution must serve: the smallest positive one."""
    if sc.radii is None:
        return sc.safety_radius
    pos = sc.radii[sc.radii > 0]
    return float(pos.min()) if len(pos) else 0.0


def _check_fleet_erosion(sc: Scenario) -> None:
    """Eroded workspaces are eroded by ``safety_radius``: every robot disc must fit in that."""
    eroding = sc.erode is True or (sc.erode is None and (sc.regions is not None or sc.obstacles is not None))
    if sc.radii is None or not eroding:
        return
    big = np.flatnonzero(sc.radii > sc.safety_radius)
    if len(big):
        i = int(big[0])
        raise ScenarioError(
            f"robots[{i}].radius: {sc.radii[i]:g} m exceeds safety_radius {sc.safety_radius:g} m, the erosion of "
            f"the workspace (erode = true); set safety_radius >= the largest radius ({float(sc.radii.max()):g} m)"
        )


def _check_mixed_separation(points: np.ndarray, radii: np.ndarray, kind: str, tol: float) -> None:
    """Pairs of starts (goals) must be ``>= r_i + r_j`` apart (distinct points when both radii are 0)."""
    if len(points) < 2:
        return
    from scipy.spatial import cKDTree

    found = cKDTree(points).query_ball_point(points, radii + float(radii.max()) + tol, return_sorted=False)
    lens = np.fromiter((len(f) for f in found), dtype=np.int64, count=len(found))
    j = np.fromiter((k for f in found for k in f), dtype=np.int64, count=int(lens.sum()))
    i = np.repeat(np.arange(len(points)), lens)
    i, j = i[i < j], j[i < j]
    d = np.hypot(*(points[j] - points[i]).T)
    need = radii[i] + radii[j]
    bad = np.flatnonzero(np.where(need == 0, d <= 0.0, d < need - tol))
    if len(bad):
        k = bad[np.lexsort((j[bad], i[bad]))[0]]  # the first pair in robot order
        a, b = int(i[k]), int(j[k])
        raise ScenarioError(
            f"robots[{a}].{kind} and robots[{b}].{kind} are {d[k]:.6g} m apart, need >= {need[k]:.6g} "
            f"(robots[{a}].radius + robots[{b}].radius)"
        )


def _check_sensing(sensing) -> None:
    """``sensing`` must be a :class:`bvcnav.sensing.SensingModel` or None."""
    from ..sensing import SensingModel

    if sensing is not None and not isinstance(sensing, SensingModel):
        raise ScenarioError(f"sensing: expected a SensingModel or None, got {type(sensing).__name__}")


#: Robot models: holonomic discs ``p' = u``, or unicycles (differential drive).
KINEMATICS = ("single_integrator", "diff_drive")


def _check_kinematics(sc: Scenario, set_, n: int) -> None:
    """Validate ``kinematics``, ``max_turn_rate`` and ``headings`` (NaN: facing the first target)."""
    if sc.kinematics not in KINEMATICS:
        raise ScenarioError(f"kinematics: expected one of {', '.join(KINEMATICS)}, got {show_value(sc.kinematics)}")
    diff = sc.kinematics == "diff_drive"
    if sc.max_turn_rate is not None:
        if not diff:
            raise ScenarioError('max_turn_rate: only for kinematics = "diff_drive"')
        set_("max_turn_rate", _number(sc.max_turn_rate, "max_turn_rate", positive=True))
    for key in ("max_acceleration", "max_turn_acceleration"):
        if getattr(sc, key) is not None:
            if not diff:
                raise ScenarioError(f'{key}: only for kinematics = "diff_drive"')
            set_(key, _number(getattr(sc, key), key, positive=True))
    if sc.headings is None:
        return
    if not diff:
        raise ScenarioError('robots[0].heading: headings are only for kinematics = "diff_drive"')
    seq = sc.headings.tolist() if isinstance(sc.headings, np.ndarray) else sc.headings
    if not isinstance(seq, (list, tuple)) or len(seq) != n:
        got = f"{len(seq)} values" if isinstance(seq, (list, tuple)) else type(sc.headings).__name__
        raise ScenarioError(f"headings: expected one number per robot ({n}), got {got}")
    out = np.empty(n)
    for i, x in enumerate(seq):
        is_nan = isinstance(x, (float, np.floating)) and math.isnan(x)
        out[i] = np.nan if is_nan else _number(x, f"robots[{i}].heading")
        if abs(out[i]) > 1e6:
            raise ScenarioError(f"robots[{i}].heading: expected an angle in rad (|heading| <= 1e6), got {out[i]:.3g}")
    out.setflags(write=False)
    set_("headings", out)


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
        Static convex obstacles (stored CCW); without ``workspace`` or ``regions`` they
        stand in the open plane (a generous box, :func:`bvcnav.workspace.open_plane_region`).
    erode : bool or None
        Keep the whole robot disc inside (regions eroded and obstacles grown
        by ``r_s``). None means True with ``regions`` or ``obstacles`` and
        False otherwise (Guo & Zuo's centres-only eq. 2); stored as a bool.
    radii, speeds, weights : (N,) float arrays or None (read-only)
        A mixed fleet: robot i's radius ``r_i`` (m, >= 0; pairs must stay
        ``>= r_i + r_j`` apart), top speed (m/s, > 0) and weight (> 0, its
        share of each pair's free gap, Pierson et al. 2020). None: every robot
        has ``safety_radius``, ``max_speed`` and weight 1. In an eroded
        workspace the erosion stays ``safety_radius``, so radii must not
        exceed it. See :attr:`robot_radii`, :attr:`robot_speeds`, :attr:`robot_weights`.
    assignment : {"labelled", "unlabelled"}
        Unlabelled: goals are a set, assigned by CAPT within each group when a
        run starts (:mod:`bvcnav.scenarios.missions`).
    group : (N,) int array or None
        Group of each robot (-1: none); unlabelled assignment stays within groups.
    waypoints : tuple of (K_i, 2) arrays or None, m
        Points each robot visits after its goal, in order.
    loop : (N,) bool array
        Robots that start their waypoints again after the last.
    lifelong : Lifelong or None
        New tasks on arrival for a time budget.
    sensing : SensingModel or None
        Noisy, range-limited, delayed sensing (:mod:`bvcnav.sensing`); None:
        every robot knows every position exactly.
    kinematics : {"single_integrator", "diff_drive"}
        Holonomic robots, or differential-drive robots (unicycles with a
        heading; :mod:`bvcnav.controllers.diffdrive`).
    max_turn_rate : float or None, rad/s
        Differential drive: ``|omega|`` limit; None means
        ``max_speed / safety_radius`` (wheels at the rim of the robot disc).
    headings : (N,) float array or None, rad (read-only)
        Differential drive: start headings; NaN (or None for all) means
        facing the robot's first navigation target.
    max_acceleration, max_turn_acceleration : float or None, m/s^2 and rad/s^2
        Differential drive: ``|v_t - v_{t-1}| <= max_acceleration dt`` and
        ``|omega_t - omega_{t-1}| <= max_turn_acceleration dt``; None: unlimited
        (see ``docs/diffdrive.md`` for how a stop stays feasible).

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
    radii: np.ndarray | None = None
    speeds: np.ndarray | None = None
    weights: np.ndarray | None = None
    assignment: str = "labelled"
    group: np.ndarray | None = None
    waypoints: tuple | None = None
    loop: np.ndarray | None = None
    lifelong: Lifelong | None = None
    sensing: SensingModel | None = None
    kinematics: str = "single_integrator"
    max_turn_rate: float | None = None
    headings: np.ndarray | None = None
    max_acceleration: float | None = None
    max_turn_acceleration: float | None = None

    def __post_init__(self):
        with np.errstate(all="ignore"):  # nothing below may warn: errors are raised, one line each
            self._validate()

    def _validate(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        _check_name(self.name)
        set_("dt", _number(self.dt, "dt", positive=True))
        if self.dt > MAX_DT:
            raise ScenarioError(f"dt: expected at most {MAX_DT:g} s, got {self.dt:.6g}")
        set_("safety_radius", _number(self.safety_radius, "safety_radius", nonneg=True))
        set_("max_speed", _number(self.max_speed, "max_speed", positive=True))
        set_("goal_tolerance", _number(self.goal_tolerance, "goal_tolerance", positive=True))
        for key in ("safety_radius", "goal_tolerance"):
            if getattr(self, key) > MAX_COORDINATE:
                raise ScenarioError(f"{key}: expected at most {MAX_COORDINATE:g} m, got {getattr(self, key):.3g}")
        check_run_size(1, self.max_steps)
        set_("max_steps", int(self.max_steps))
        starts = _points(self.starts, "starts")
        if len(starts) == 0:
            raise ScenarioError("robots: expected at least one robot")
        goals = _points(self.goals, "goals", len(starts))
        _check_coordinates(starts, "robots[{}].start")
        _check_coordinates(goals, "robots[{}].goal")
        set_("starts", starts)
        set_("goals", goals)
        _check_fleet_fields(self, set_, len(starts))
        _check_kinematics(self, set_, len(starts))
        check_run_size(len(starts), self.max_steps)  # trajectories are (max_steps + 1, N, 2) float64
        fields: list[tuple[str, np.ndarray]] = [("robots[].start", starts), ("robots[].goal", goals)]
        pockets: list[np.ndarray] = []
        user_geometry = {"workspace": self.workspace, "obstacles": self.obstacles}
        nonconvex_room = None
        if self.workspace is not None:
            # A non-convex polygon is its hull minus convex "pockets", which become obstacles.
            polygon = _simple(self.workspace, "workspace.polygon")
            hull, pockets = hull_and_pockets(polygon, "workspace.polygon")
            nonconvex_room = polygon if pockets else None
            set_("workspace", hull)
            fields.append(("workspace.polygon", self.workspace))
        if self.regions is not None:
            set_("regions", _polygons(self.regions, "workspace.regions", "workspace.regions[{}]"))
            fields += [(f"workspace.regions[{k}]", r) for k, r in enumerate(self.regions)]
        nonconvex_obstacles: list[tuple[str, np.ndarray]] = []
        if self.obstacles is not None or pockets:
            nonconvex_obstacles = _set_obstacles(self, set_, pockets, fields)
        if nonconvex_room is not None or nonconvex_obstacles:
            # replace() starts again from what the user gave, not from the hull and pieces
            set_("_user_geometry", user_geometry)
        if self.center is not None:
            if not isinstance(self.center, CenterRegion):
                raise ScenarioError(f"center: expected a CenterRegion, got {type(self.center).__name__}")
            c = self.center
            fields.append(("center.position", c.position + c.radius * np.array([[1.0, 1.0], [-1.0, -1.0]])))
        big = _check_resolution(_name_rows(fields, starts, goals), _smallest_radius(self), self.goal_tolerance)
        tol = max(INSIDE_TOL, RESOLUTION_ULPS * float(np.spacing(big)))
        self._check_step(np.concatenate([a for _, a in fields]), big)
        ws = self.workspace
        if ws is not None:
            for kind, pts in (("start", starts), ("goal", goals)):
                out = np.flatnonzero(~points_in_polygon(pts, ws, tol))
                if len(out):
                    i = int(out[0])
                    raise ScenarioError(f"robots[{i}].{kind}: {pts[i].tolist()} is outside the workspace polygon")
            if self.center is not None and not points_in_polygon(self.center.position[None], ws, tol)[0]:
                raise ScenarioError(
                    f"center.position: {self.center.position.tolist()} is outside the workspace polygon"
                )
        if nonconvex_room is not None or nonconvex_obstacles:
            _check_nonconvex_points(self, nonconvex_room, nonconvex_obstacles, tol)
        if self.erode is not None and not isinstance(self.erode, (bool, np.bool_)):
            raise ScenarioError(f"workspace.erode: expected true or false, got {show_value(self.erode)}")
        _check_fleet_erosion(self)
        _check_workspace_model(self, set_, tol)
        if self.radii is None:
            _check_separation(starts, self.safety_radius, "start", tol)
            _check_separation(goals, self.safety_radius, "goal", tol)
        else:
            _check_mixed_separation(starts, self.radii, "start", tol)
            _check_mixed_separation(goals, self.radii, "goal", tol)
        from .missions import check_mission_fields  # it imports this module's helpers

        check_mission_fields(self, set_)
        _check_sensing(self.sensing)

    def _check_step(self, points: np.ndarray, big: float) -> None:
        """One step, ``max_speed * dt``, must be resolvable and at most the scene size.

        Navigation measures stalls in fractions of a step and rotates targets for
        detours; a step larger than the whole scene overshoots every rotated
        target, and detouring robots spiral out of the scene (``circle(n=20,
        max_speed=1e4)`` sent robots kilometres away).

        Parameters
        ----------
        points : (P, 2) array, m
            Every point of the scene (starts, goals, polygon vertices, center box).
        big : float, m
            Largest coordinate magnitude.
        """
        size = float(np.ptp(points, axis=0).max())
        limit = max(size, MIN_SCENE_SIZE)
        step = float(self.robot_speeds.max()) * self.dt
        if not math.isfinite(step) or step > limit:
            raise ScenarioError(
                f"max_speed: one step max_speed * dt = {step:.3g} m is larger than the scene "
                f"({size:.3g} m across; the limit is max(scene size, {MIN_SCENE_SIZE:g} m)); "
                f"use max_speed <= {limit / self.dt:.3g} m/s at dt = {self.dt:g} s"
            )
        resolution = RESOLUTION_ULPS * float(np.spacing(big))
        if step < resolution:
            raise ScenarioError(
                f"max_speed: one step max_speed * dt = {step:.3g} m is below the coordinate resolution "
                f"{resolution:.3g} m ({RESOLUTION_ULPS} ulp of {big:.3g} m): robots could not move"
            )

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return len(self.starts)

    @property
    def mixed(self) -> bool:
        """Whether robots differ in radius or weight (cells then use per-robot shifts)."""
        return self.radii is not None or self.weights is not None

    @property
    def robot_radii(self) -> np.ndarray:
        """(N,) radius of every robot, m (``safety_radius`` unless ``radii`` is given)."""
        return _per_robot(self.radii, self.safety_radius, self.n_robots)

    @property
    def robot_speeds(self) -> np.ndarray:
        """(N,) top speed of every robot, m/s (``max_speed`` unless ``speeds`` is given)."""
        return _per_robot(self.speeds, self.max_speed, self.n_robots)

    @property
    def robot_weights(self) -> np.ndarray:
        """(N,) weight of every robot (1 unless ``weights`` is given)."""
        return _per_robot(self.weights, 1.0, self.n_robots)

    @property
    def max_radius(self) -> float:
        """Largest robot radius, m."""
        return self.safety_radius if self.radii is None else float(self.radii.max())

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again).

        A non-convex ``workspace`` / ``obstacles`` is stored as convex pieces; the copy
        starts again from the polygons the user gave, so replacing one of them does not
        keep the other's pieces.
        """
        user = getattr(self, "_user_geometry", None)
        if user is not None:
            changes = {**user, **changes}
        return dataclasses.replace(self, **changes)
