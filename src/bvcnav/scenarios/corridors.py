"""Built-in scenarios with non-convex workspaces and static obstacles.

``cross``: a real 4-arm corridor intersection, the union of two convex bars.
``bottleneck``: two rooms joined by a doorway (three convex regions).
``obstacles``: a seeded field of random convex obstacles crossed by 30 robots.
``cross_convex``: Guo & Zuo's model of the same cross (its convex hull as the
workspace plus a center region), for the corner-cutting comparison.

All regions are eroded by ``r_s`` by default, so the whole robot disc stays
inside (see :mod:`bvcnav.workspace`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from .model import CenterRegion, Scenario, ScenarioError, builtin_count, builtin_length, check_run_size

__all__ = ["cross", "cross_convex", "cross_regions", "bottleneck", "obstacles"]


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _box(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def cross_regions(width: float = 3.0, arm: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """The two convex bars whose union is the cross ``|x| <= w/2 or |y| <= w/2`` within ``[-arm, arm]^2``.

    Returns
    -------
    (horizontal bar, vertical bar), each (4, 2) CCW, m
    """
    h = width / 2
    return _box(-arm, -h, arm, h), _box(-h, -arm, h, arm)


def _no_seed(seed, name: str) -> None:
    if seed is not None:
        raise ScenarioError(f"seed: the {name} scenario has no randomness")


def _cross_robots(width: float, arm: float, per_arm: int, safety_radius: float):
    """Starts and goals: slot j of arm a goes to slot j of arm (a + j + 1) mod 4."""
    width = builtin_length(width, "width")
    arm = builtin_length(arm, "arm")
    safety_radius = builtin_length(safety_radius, "safety_radius", nonneg=True)
    if isinstance(per_arm, bool) or not isinstance(per_arm, (int, np.integer)) or per_arm < 1 or per_arm > 3:
        raise ScenarioError(f"per_arm: expected 1, 2 or 3 robots per arm, got {per_arm}")
    lane = width / 2 - safety_radius
    if lane < 2 * safety_radius:
        raise ScenarioError(f"width: {width} m is too narrow; use width >= {6 * safety_radius:.3g} m")
    slots = []
    for j in range(per_arm):
        along = arm - 1.0 - 1.4 * j
        lateral = (j - (per_arm - 1) / 2) * min(0.5 * lane, 0.9)
        slots.append((along, lateral))
    # Arm a points along the unit vector R(a * 90 deg) e_x: east, north, west, south.
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    perp = np.array([[-d[1], d[0]] for d in dirs])

    def slot(a, j):
        along, lat = slots[j]
        return dirs[a] * along + perp[a] * lat

    starts, goals = [], []
    for a in range(4):
        for j in range(per_arm):
            starts.append(slot(a, j))
            goals.append(slot((a + j + 1) % 4, j))
    return np.array(starts), np.array(goals)


def cross(
    width: float = 3.0,
    arm: float = 8.0,
    per_arm: int = 3,
    *,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 2000,
    erode: bool = True,
    n: int | None = None,
    seed=None,
) -> Scenario:
    """A 4-arm corridor intersection as the union of two convex bars.

    Robot ``j`` of each arm (``per_arm`` robots, 3 by default: 12 in all)
    goes to arm ``a + j + 1``: one turns left, one goes straight, one turns
    right, so every arm sends a robot to every other arm. Robots route through
    the overlap of the two bars (the central square).

    Parameters
    ----------
    width : float, m
        Corridor width.
    arm : float, m
        Half length of each bar (distance from the centre to an arm's end).
    per_arm : int
        Robots per arm (1 to 3).
    erode : bool
        Keep the whole robot disc inside the corridors.
    n : int, optional
        Total robots (4, 8 or 12), instead of ``per_arm`` (for ``bvcnav run --n``).
    seed : None
        Accepted for the CLI; the scenario has no randomness.

    Returns
    -------
    Scenario
    """
    _no_seed(seed, "cross")
    if n is not None:
        if n not in (4, 8, 12):
            raise ScenarioError(f"n: the cross takes 4, 8 or 12 robots (1 to 3 per arm), got {n}")
        per_arm = n // 4
    starts, goals = _cross_robots(width, arm, per_arm, safety_radius)
    return Scenario(
        name="cross",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        regions=cross_regions(width, arm),
        erode=erode,
    )


def cross_convex(
    width: float = 3.0,
    arm: float = 8.0,
    per_arm: int = 3,
    *,
    center_radius: float = 0.5,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 2000,
    n: int | None = None,
    seed=None,
) -> Scenario:
    """The :func:`cross` robots with Guo & Zuo's model: convex hull of the cross + a center region.

    Centres-only workspace constraint (Guo & Zuo eq. 2) and two-phase navigation
    through a disc of ``center_radius`` at the origin. Robots may leave the
    true cross (cut corners); :func:`bvcnav.workspace.Workspace.violations`
    on :func:`cross_regions` counts it. ``n`` and ``seed`` as in :func:`cross`.

    Returns
    -------
    Scenario
    """
    _no_seed(seed, "cross_convex")
    if n is not None:
        if n not in (4, 8, 12):
            raise ScenarioError(f"n: the cross takes 4, 8 or 12 robots (1 to 3 per arm), got {n}")
        per_arm = n // 4
    starts, goals = _cross_robots(width, arm, per_arm, safety_radius)
    pts = np.concatenate(cross_regions(width, arm))
    hull = pts[ConvexHull(pts).vertices]
    return Scenario(
        name="cross_convex",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        workspace=hull,
        center=CenterRegion(np.zeros(2), center_radius),
    )


def bottleneck(
    per_side: int = 5,
    door_width: float = 1.6,
    *,
    room: float = 6.0,
    door_length: float = 2.0,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 3000,
    erode: bool = True,
    n: int | None = None,
    seed=None,
) -> Scenario:
    """Two groups swap rooms through one doorway.

    Rooms ``[-(d + room), -d] x [-room/2, room/2]`` and its mirror, joined by
    the door region ``[-d - 0.5, d + 0.5] x [-door_width/2, door_width/2]``
    (``d = door_length / 2``). ``per_side`` robots start in a column in each
    room and go to the mirrored column of the other room. ``n`` (even)
    gives the total instead of ``per_side`` (for ``bvcnav run --n``); the
    scenario has no randomness (``seed`` must be None).

    Returns
    -------
    Scenario
    """
    _no_seed(seed, "bottleneck")
    if n is not None:
        n = builtin_count(n, "n")
        if n < 2 or n % 2:
            raise ScenarioError(f"n: the bottleneck takes an even number of robots >= 2, got {n}")
        per_side = n // 2
    per_side = builtin_count(per_side, "per_side")
    check_run_size(2 * per_side, max_steps)
    door_width = builtin_length(door_width, "door_width")
    room = builtin_length(room, "room")
    door_length = builtin_length(door_length, "door_length")
    safety_radius = builtin_length(safety_radius, "safety_radius", nonneg=True)
    d = door_length / 2
    h = room / 2
    left = _box(-d - room, -h, -d, h)
    right = _box(d, -h, d + room, h)
    door = _box(-d - 0.5, -door_width / 2, d + 0.5, door_width / 2)
    if per_side < 1:
        raise ScenarioError(f"per_side: expected at least 1 robot, got {per_side}")
    spacing = min(1.0, (room - 1.0) / max(per_side - 1, 1))
    if spacing < 2.2 * safety_radius:
        raise ScenarioError(f"per_side: {per_side} robots do not fit in a room of {room} m")
    ys = (np.arange(per_side) - (per_side - 1) / 2) * spacing
    x = d + room * 0.6
    west = np.column_stack([np.full(per_side, -x), ys])
    east = np.column_stack([np.full(per_side, x), ys])
    starts = np.concatenate([west, east])
    goals = np.concatenate([east, west])
    return Scenario(
        name="bottleneck",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        regions=(left, door, right),
        erode=erode,
    )


def _random_convex(rng: np.random.Generator, centre: np.ndarray, radius: float) -> np.ndarray:
    """A random convex polygon: the hull of 5-8 points on a circle with jittered angles."""
    k = int(rng.integers(5, 9))
    ang = np.sort(rng.uniform(0, 2 * np.pi, size=k))
    r = radius * rng.uniform(0.6, 1.0, size=k)
    pts = centre + np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    return pts[ConvexHull(pts).vertices]


def obstacles(
    n: int = 30,
    n_obstacles: int = 12,
    seed=0,
    *,
    size: float = 20.0,
    obstacle_radius: tuple[float, float] = (0.6, 1.4),
    gap: float = 1.2,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 3000,
    erode: bool = True,
) -> Scenario:
    """A seeded field of random convex obstacles crossed by ``n`` robots.

    The workspace is the square ``[-size/2, size/2]^2``. Obstacles (random
    convex polygons of circumradius in ``obstacle_radius``) are placed by
    rejection sampling in the middle band ``|x| <= size/2 - 3`` so that any two
    are at least ``gap`` apart. Half the robots start in a column at the west
    edge and the others at the east edge; each goes to a random slot of the
    opposite column.

    Parameters
    ----------
    n : int
        Robots (even split west / east).
    n_obstacles : int
    seed : int, Generator or None

    Returns
    -------
    Scenario
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    n_obstacles = builtin_count(n_obstacles, "n_obstacles", minimum=0)
    size = builtin_length(size, "size")
    gap = builtin_length(gap, "gap", nonneg=True)
    safety_radius = builtin_length(safety_radius, "safety_radius", nonneg=True)
    if not (isinstance(obstacle_radius, (tuple, list)) and len(obstacle_radius) == 2):
        raise ScenarioError(f"obstacle_radius: expected (min, max) in m, got {obstacle_radius!r}")
    r_lo = builtin_length(obstacle_radius[0], "obstacle_radius[0]")
    r_hi = builtin_length(obstacle_radius[1], "obstacle_radius[1]")
    if r_lo > r_hi:
        raise ScenarioError(f"obstacle_radius: expected min <= max, got {obstacle_radius!r}")
    obstacle_radius = (r_lo, r_hi)
    if size <= 6.0:
        raise ScenarioError(f"size: expected more than 6 m (3 m edge bands for the robots), got {size:g}")
    rng = _rng(seed)
    h = size / 2
    band = h - 3.0
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for _ in range(200 * max(n_obstacles, 1)):
        if len(centres) == n_obstacles:
            break
        c = rng.uniform([-band, -h + 1.5], [band, h - 1.5])
        r = rng.uniform(*obstacle_radius)
        if all(np.linalg.norm(c - c2) >= r + r2 + gap for c2, r2 in zip(centres, radii)):
            centres.append(c)
            radii.append(r)
    if len(centres) < n_obstacles:
        raise ScenarioError(f"n_obstacles: could place only {len(centres)} of {n_obstacles} in {size} m")
    polys = tuple(_random_convex(rng, c, r) for c, r in zip(centres, radii))
    n_west = (n + 1) // 2
    n_east = n - n_west
    rows = max(n_west, 1)
    spacing = (size - 2.0) / rows
    if spacing < 2.2 * safety_radius:
        raise ScenarioError(f"n: {n} robots do not fit along a {size} m edge")
    ys = -h + 1.0 + spacing * (np.arange(rows) + 0.5)
    xw, xe = -h + 1.0, h - 1.0
    west_slots = np.column_stack([np.full(rows, xw), ys])
    east_slots = np.column_stack([np.full(rows, xe), ys])
    starts = np.concatenate([west_slots[:n_west], east_slots[:n_east]])
    goals = np.concatenate([east_slots[rng.permutation(rows)[:n_west]], west_slots[rng.permutation(rows)[:n_east]]])
    return Scenario(
        name="obstacles",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        regions=(_box(-h, -h, h, h),),
        obstacles=polys or None,
        erode=erode,
    )
