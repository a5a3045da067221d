"""Ports of Menge's core examples whose agents have one fixed final goal.

Menge (Curtis, Best and Manocha 2016), ``examples/core/<name>/<name>S.xml``
(agents, radii ``r``, ``pref_speed``, ``time_step``, obstacles) and
``<name>B.xml`` (goals, goal selectors, the ``goal_reached`` distance).
The conventions follow :mod:`bvcnav.scenarios.ports`:

* each robot's top speed is its Menge ``pref_speed``; radii are the
  profiles' ``r`` (a mixed fleet); ``dt`` is Menge's ``time_step``;
* with obstacles, the free space is eroded by the largest radius
  (``safety_radius = max r``, as :func:`~bvcnav.scenarios.menge_4square`),
  so every disc stays clear of them; without, ``safety_radius`` is the
  smallest radius (as :func:`~bvcnav.scenarios.menge_circle`);
* obstacles are Menge's closed obstacle polygons; a non-convex one is split
  into convex pieces along its own diagonals (our obstacles are convex);
* a robot has arrived within Menge's ``goal_reached`` distance of its goal.
  A Menge ``AABB`` goal is reached within that distance of the *box*; here
  a robot needs a point, so it gets the box centre, or, when several agents
  share a box, one slot each of a hexagonal packing inside the box
  (:func:`bvcnav.goals.hexagonal_slots`, pitch three radii: one radius of
  gap between parked robots), assigned by CAPT (``assignment="unlabelled"``).
  This test is stricter than Menge's (the point lies inside the box);
* random draws (``displace_dist``, ``Property dist="u"``) come from numpy's
  generator with the same distributions, so seeds do not reproduce Menge's
  exact layouts.

Ported: ``headon``, ``swap`` (its first leg: Menge's agents swap back and
forth forever, growing), ``concave``, ``bottleneck``, ``goalDistance``,
``stadium`` and ``maze``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..goals import hexagonal_slots
from .model import Scenario, check_run_size

__all__ = [
    "menge_headon",
    "menge_swap",
    "menge_concave",
    "menge_bottleneck",
    "menge_goal_distance",
    "menge_stadium",
    "menge_maze",
    "maze_geometry",
    "MENGE_BUILTINS",
]


def _box(min_x: float, min_y: float, max_x: float, max_y: float) -> np.ndarray:
    """A Menge ``AABB`` as a CCW rectangle, (4, 2) m."""
    return np.array([[min_x, min_y], [max_x, min_y], [max_x, max_y], [min_x, max_y]], float)


def _box_slots(box: np.ndarray, radii: np.ndarray, field: str) -> np.ndarray:
    """Goal points for agents of ``radii`` (m) sharing a Menge ``AABB`` goal, (n, 2) m.

    One agent: the box centre. Several: a hexagonal packing inside the box,
    pitch: the two largest bodies touching plus one smallest radius of gap
    (``3 r`` for equal radii).
    """
    if len(radii) == 1:
        return box.mean(axis=0)[None]
    r = np.sort(np.asarray(radii, float))
    pitch = r[-1] + r[-2] + r[0]
    return hexagonal_slots(len(radii), pitch, polygon=box, field=field)


def _menge_scenario(name: str, *, starts, goals, radii, speeds, tolerance: float, max_steps: int, **kw) -> Scenario:
    """Menge's common settings: dt 0.1 s (every core example), per-robot radii and top speeds."""
    radii = np.asarray(radii, float)
    speeds = np.asarray(speeds, float)
    check_run_size(len(radii), max_steps)
    obstacles = kw.get("obstacles")
    return Scenario(
        name=name,
        starts=np.asarray(starts, float),
        goals=np.asarray(goals, float),
        dt=0.1,
        # eroded free space: by the largest radius, so every disc stays clear of the walls
        safety_radius=float(radii.max() if obstacles else radii.min()),
        max_speed=float(speeds.max()),
        goal_tolerance=tolerance,
        max_steps=max_steps,
        radii=radii,
        speeds=speeds,
        **kw,
    )


def menge_headon(*, max_steps: int = 2000, n: int | None = None, seed=None) -> Scenario:
    """Menge's ``headon``: two agents of different size walk straight at each other.

    Agent 1 (radius 0.2 m) from (2, 0) to (-3, 0), agent 2 (radius 0.39 m)
    from (-2, 0.001) to (3, 0), both at 1.34 m/s; dt 0.1 s; arrived within
    0.2 m. The 1 mm offset is Menge's symmetry breaker.

    Parameters
    ----------
    max_steps : int
    n, seed : None
        Accepted for ``bvcnav run`` (the scene is fixed): ``n`` must be None or 2.
    """
    _fixed(n, 2, "menge_headon")
    from .corridors import _no_seed

    _no_seed(seed, "menge_headon")
    return _menge_scenario(
        "menge_headon",
        starts=[(2.0, 0.0), (-2.0, 0.001)],
        goals=[(-3.0, 0.0), (3.0, 0.0)],
        radii=[0.2, 0.39],
        speeds=[1.34, 1.34],
        tolerance=0.2,
        max_steps=max_steps,
    )


def menge_swap(seed=0, *, max_steps: int = 2000, n: int | None = None) -> Scenario:
    """Menge's ``swap``, first leg: two agents (radii 0.19 and 0.39 m) swap sides.

    Agent 1 starts at (2, 0) displaced by a uniform distance in [0, 1] m in a
    uniform direction (Menge's ``displace_dist="u"``) and goes to (-3, 0);
    agent 2 from (-2, 0.001) to (3, 0); 1.04 m/s, dt 0.1 s, arrived within
    0.2 m. Menge's agents then turn back and repeat forever, agent 1 growing
    by 0.025 m and speeding up by 5 % each leg; a BVC robot has one final
    goal, so the port is the first leg.

    Parameters
    ----------
    seed : int, Generator or None
        The displacement.
    max_steps : int
    n : None or 2
    """
    _fixed(n, 2, "menge_swap")
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2 * np.pi)
    start = np.array([2.0, 0.0]) + rng.uniform(0.0, 1.0) * np.array([np.cos(angle), np.sin(angle)])
    return _menge_scenario(
        "menge_swap",
        starts=[start, (-2.0, 0.001)],
        goals=[(-3.0, 0.0), (3.0, 0.0)],
        radii=[0.19, 0.39],
        speeds=[1.04, 1.04],
        tolerance=0.2,
        max_steps=max_steps,
    )


#: Menge concave's cup (CCW): two arms on a base, opening upwards; split along its two inner diagonals.
_CUP = np.array([(5.5, -4), (8.5, 1.0), (6.2, 2.4), (4, -2.6), (-4, -2.6), (-6.2, 2.4), (-8.5, 1.0), (-5.5, -4)], float)
_CUP_PIECES = ((0, 1, 2, 3), (0, 3, 4, 7), (7, 4, 5, 6))


def menge_concave(seed=0, *, max_steps: int = 2000, n: int | None = None) -> Scenario:
    """Menge's ``concave``: one agent must leave a cup-shaped obstacle's mouth and walk around it.

    The agent (radius 0.2 m, ``pref_speed`` uniform in [0.5, 1.8] m/s as
    Menge's profile draws it) starts at (0, 6) above the cup's mouth and goes
    to (0, -9) below it; dt 0.1 s, arrived within 0.25 m. The cup is
    Menge's 8-vertex polygon (two arms 3 m apart at the top, a 1.4 m base
    from y = -4 to -2.6), split into three convex pieces (right arm, base,
    left arm) along its two inner diagonals. Menge guides the agent with a
    hand-made roadmap (``concaveRM.txt``); here the obstacle roadmap of
    :mod:`bvcnav.navigation.routing` does.

    Parameters
    ----------
    seed : int, Generator or None
        The preferred speed.
    max_steps : int
    n : None or 1
    """
    _fixed(n, 1, "menge_concave")
    speed = np.random.default_rng(seed).uniform(0.5, 1.8)
    return _menge_scenario(
        "menge_concave",
        starts=[(0.0, 6.0)],
        goals=[(0.0, -9.0)],
        radii=[0.2],
        speeds=[speed],
        tolerance=0.25,
        max_steps=max_steps,
        obstacles=tuple(_CUP[list(p)] for p in _CUP_PIECES),
    )


def menge_bottleneck(n: int = 5, *, max_steps: int = 3000, seed=None) -> Scenario:
    """Menge's ``bottleneck``: a row of agents squeezes through a 2 m gap, 10 m long, to a box beyond.

    Two walls ``[-30, -1] x [-5, 5]`` and ``[1, 30] x [-5, 5]`` leave a gap 2 m
    wide; agents (radius 0.19 m, 1.04 m/s) start in Menge's ``rect_grid`` row
    ``(-18 + k, -6)`` and go to the box ``[-20, -10] x [6, 8]``, each to its
    own slot of a hexagonal packing inside the box (the module's AABB rule);
    dt 0.1 s, arrived within 0.25 m. Menge's roadmap (``bottleneckMap.txt``)
    is replaced by the obstacle roadmap. This is Menge's scene;
    :func:`bvcnav.scenarios.bottleneck` is a different one (two groups
    swapping rooms).

    Parameters
    ----------
    n : int
        Agents in the row (Menge: 5), one metre apart.
    max_steps : int
    seed : None
        The scene is fixed.
    """
    from .corridors import _no_seed
    from .model import builtin_count

    _no_seed(seed, "menge_bottleneck")
    n = builtin_count(n, "n")
    r = 0.19
    starts = np.c_[-18.0 + np.arange(n), np.full(n, -6.0)]
    goals = _box_slots(_box(-20, 6, -10, 8), np.full(n, r), "n: menge_bottleneck's goal box")
    return _menge_scenario(
        "menge_bottleneck",
        starts=starts,
        goals=goals,
        radii=np.full(n, r),
        speeds=np.full(n, 1.04),
        tolerance=0.25,
        max_steps=max_steps,
        obstacles=(_box(-30, -5, -1, 5), _box(1, -5, 30, 5)),
        assignment="unlabelled",
    )


#: goalDistance's ring (``ring.nav``): two regular 20-gons about (10.611, 0), vertices at -9 + 18 k degrees.
_RING_CENTRE = np.array([10.611, 0.0])
_RING_INNER, _RING_OUTER = 8.5, 13.1
#: The thin wall that closes the ring just below the agents (``ring.nav`` vertices 9, 40, 41, 29).
_RING_WALL = np.array([(2.21565, -1.32969), (2.30503, -1.75869), (-2.23834, -2.47829), (-2.32772, -2.04929)])


def _ring(radius: float) -> np.ndarray:
    a = np.deg2rad(-9.0 + 18.0 * np.arange(20))
    return _RING_CENTRE + radius * np.c_[np.cos(a), np.sin(a)]


def menge_goal_distance(*, max_steps: int = 3000, n: int | None = None, seed=None) -> Scenario:
    """Menge's ``goalDistance``: four agents in a walled-off ring pick goals by four distance rules.

    The walkable ring (``ring.nav``) lies between two regular 20-gons about
    (10.611, 0) m (radii 8.5 and 13.1 m), closed by a thin wall just below
    the agents, who stand side by side across the ring at x = -1.54, -0.54,
    0.46, 1.46 m with radii 0.19, 0.29, 0.39, 0.49 m (1.04 m/s). The goal
    boxes: ``G0`` ``[-1, 1.9] x [-3.6, -2.6]`` (just past the wall),
    ``G1`` ``[0.21, 3.2] x [5.6, 6.6]`` (up the ring), ``G2`` ``[19.8, 22.8]
    x [-0.47, 0.53]`` (the far side). Menge's selectors give agent 1
    ``nearest`` (Euclidean: G0), agent 2 ``farthest`` (G2), agent 3
    ``nearest_nav_mesh`` (by path: G1) and agent 4 ``farthest_nav_mesh``
    (by path, the long way round past the wall: G0); their choices are
    fixed here. Agents 1 and 4 share G0 and get one slot each. The outer
    20-gon is the workspace, the inner one and the wall are obstacles;
    dt 0.1 s, arrived within 0.2 m.

    Parameters
    ----------
    max_steps : int
    n : None or 4
    seed : None
    """
    _fixed(n, 4, "menge_goal_distance")
    from .corridors import _no_seed

    _no_seed(seed, "menge_goal_distance")
    radii = np.array([0.19, 0.29, 0.39, 0.49])
    g0 = _box_slots(_box(-1, -3.6, 1.9, -2.6), radii[[0, 3]], "G0")
    goals = np.array([g0[0], _box(19.8, -0.47, 22.8, 0.534).mean(0), _box(0.21, 5.6, 3.2, 6.6).mean(0), g0[1]])
    return _menge_scenario(
        "menge_goal_distance",
        starts=np.c_[[-1.54, -0.54, 0.46, 1.46], [0.0, 0.001, 0.0, 0.0]],
        goals=goals,
        radii=radii,
        speeds=np.full(4, 1.04),
        tolerance=0.2,
        max_steps=max_steps,
        workspace=_ring(_RING_OUTER),
        obstacles=(_ring(_RING_INNER), _RING_WALL),
    )


#: stadium.nav's boundary (x y pairs, m): the field (y < 0), the centre aisle x in [-1, 1] and the rows of stands.
_STADIUM_WALKABLE = """
1 0   10 0   10 -10   -10 -10   -10 0   -1 0   -1 0.35   -10 0.35   -10 0.85   -1 0.85   -1 1.05
-10 1.05   -10 1.55   -1 1.55   -1 1.75   -10 1.75   -10 2.25   -1 2.25   -1 2.45   -10 2.45
-10 2.95   -1 2.95   -1 3.15   -10 3.15   -10 3.65   -1 3.65   -1 3.85   -10 3.85   -10 4.35
-1 4.35   -1 4.55   -10 4.55   -10 5.05   -1 5.05   -1 5.25   -10 5.25   -10 5.75   -1 5.75
-1 5.95   -10 5.95   -10 6.45   -1 6.45   -1 6.65   -10 6.65   -10 7.15   -1 7.15   -1 7.5
1 7.5   1 7.15   10 7.15   10 6.65   1 6.65   1 6.45   10 6.45   10 5.95   1 5.95   1 5.75
10 5.75   10 5.25   1 5.25   1 5.05   10 5.05   10 4.55   1 4.55   1 4.35   10 4.35   10 3.85
1 3.85   1 3.65   10 3.65   10 3.15   1 3.15   1 2.95   10 2.95   10 2.45   1 2.45   1 2.25
10 2.25   10 1.75   1 1.75   1 1.55   10 1.55   10 1.05   1 1.05   1 0.85   10 0.85   10 0.35
1 0.35
"""


def menge_stadium(n: int | None = None, *, max_steps: int = 4000, seed=None) -> Scenario:
    """Menge's ``stadium``: 90 spectators leave their rows through the centre aisle onto the field.

    The walkable area is ``stadium.nav``'s boundary: a 20 x 10 m field
    (``y < 0``), a 2 m centre aisle up to y = 7.5 m and, on both sides of it,
    rows 0.5 m deep between benches 0.2 m deep (a robot of radius 0.19 m
    has 0.12 m of play across a row). Agents (radius 0.19 m, 1.04 m/s) are
    Menge's two ``rect_grid`` blocks of 5 x 9, ``(-7 + i, 6.9 - 0.7 j)`` and
    ``(3 + i, 6.9 - 0.7 j)``, one per row and metre, and go to the box
    ``[-7.5, 7.5] x [-9.5, -2.5]`` on the field (one slot each, the module's
    AABB rule); dt 0.1 s, arrived within 0.25 m. The scene is the boundary's
    bounding box grown by 1 m, minus the walkable polygon, cut into convex
    obstacles (:func:`bvcnav.geometry.decompose.convex_pieces`). Menge
    walks the stands as an elevation mesh; here they are flat.

    Parameters
    ----------
    n : None or 90
    max_steps : int
    seed : None
    """
    from ..geometry.decompose import convex_pieces
    from .corridors import _no_seed

    _no_seed(seed, "menge_stadium")
    _fixed(n, 90, "menge_stadium")
    walkable = np.array(_STADIUM_WALKABLE.split(), float).reshape(-1, 2)
    lo, hi = walkable.min(axis=0) - 1.0, walkable.max(axis=0) + 1.0
    box = _box(lo[0], lo[1], hi[0], hi[1])
    i, j = np.meshgrid(np.arange(5), np.arange(9), indexing="xy")
    grid = np.c_[i.ravel(), 6.9 - 0.7 * j.ravel()]
    starts = np.concatenate([grid + (-7.0, 0.0), grid + (3.0, 0.0)])
    r = 0.19
    return _menge_scenario(
        "menge_stadium",
        starts=starts,
        goals=_box_slots(_box(-7.5, -9.5, 7.5, -2.5), np.full(90, r), "menge_stadium's goal box"),
        radii=np.full(90, r),
        speeds=np.full(90, 1.04),
        tolerance=0.25,
        max_steps=max_steps,
        workspace=box,
        obstacles=tuple(convex_pieces([box, walkable])),
        assignment="unlabelled",
    )


#: mazeS.xml's ten closed wall polygons (x y pairs, m; ``;`` between polygons), as written in the file.
_MAZE_WALLS = """
20.999998 -7.000001  20.999998 -4  12 -4  12 -0  10.999998 -0  10.999998 -5.000001
19.999997 -5.000001  19.999997 -11  13 -11  13 -10.000001  19 -10.000001  19 -6  12 -6  12 -12
20.999998 -12  20.999998 -8  23.999998 -8  23.999998 -19  13.999997 -19  13.999997 -15.000001
4.999998 -15.000001  4.999998 -8  1.999998 -8  1.999998 -3  7.999998 -3  7.999998 -2.000001
-2.000001 -2.000001  -2.000001 -1  -1 -1  -1 4.999998  1.999998 4.999998  1.999998 0.999999
3 0.999999  3 6  -8 6  -8 4.999998  -2.000001 4.999998  -2.000001 -0  -5.000001 -0  -5.000001 3
-4 3  -4 0.999999  -3 0.999999  -3 3.999999  -8 3.999999  -8 0.999999  -7.000001 0.999999
-7.000001 3  -6 3  -6 -0  -9 -0  -9 6.999999  -2.000001 6.999999  -2.000001 10.999998  3 10.999998
3 17  -2.000001 16.999997  -2.000001 22  0 22  0 22.999997  -9 22.999997  -9 17.999999
-5.000001 17.999998  -5.000001 16.999997  -13 16.999997  -13 16  -6 16  -6 14.999998
-17 14.999998  -17 13.999997  -7.000001 13.999997  -7.000001 13  -9.999999 13
-10.000001 10.999998  -19 10.999998  -19 6.999999  -14 6.999999  -14 -5.000001  -9 -5.000001
-9 -1  -3 -1  -3 -3  0.999999 -3  0.999999 -6  -19.999999 -6  -19.999999 -7.000001  -9 -7.000001
-9 -16  -10.000001 -16  -9.999999 -8  -19.999999 -8  -19.999999 -9  -11 -9  -10.999998 -17  -8 -17
-8 -12  -2.000001 -12  -2.000001 -16  3 -16  3 -10.000001  0.999999 -10.000001
0.999999 -15.000001  0 -15.000001  0 -11  -8 -11  -8 -10.000001  -7.000001 -10.000001
-7.000001 -7.000001  -6 -7.000001  -6 -8  -2.000001 -8  -2.000001 -7.000001  0.999999 -7.000001
0.999999 -8  -1 -8  -1 -9  -6 -9  -6 -10.000001  0 -10.000001  0 -9  3.999999 -9  3.999999 -16
13 -16  13 -17  -3 -17  -3 -13  -7.000001 -13  -7.000001 -17  -6 -17  -6 -17.999999
-12 -17.999999  -12 -15.000001  -13 -15.000001  -13 -19  -6 -19  -6 -22  -16 -22  -16 -17.999999
-22 -17.999999  -22 -19  -17 -19  -17 -22.999999  -5.000001 -22.999999  -5.000001 -14  -4 -14
-4 -17.999999  13 -17.999999  13 -22.999999  22.999997 -22.999999  22.999997 -20.999999
13.999997 -21.012697  13.999997 -19.999999  23.999998 -19.999999  23.999998 -23.999999
-3 -23.999999  -3 -20.999999  3.999999 -20.999999  3.999999 -19.999999  10.999998 -19.999999
10.999998 -22.999999  12 -22.999999  12 -19  -4 -19  -4 -23.999999  -19.999999 -23.999999
-19.999999 -20.999999  -19 -20.999999  -19 -22.999999  -17.999999 -22.999999
-17.999999 -19.999999  -22 -19.999999  -22 -20.999999  -20.999999 -20.999999
-20.999999 -23.999999  -23.999999 -23.999999  -23.999999 -20.999999  -22.999999 -20.999999
-22.999999 -2.000001  -23.999999 -2.000001  -23.999999 13.999997  -17.999999 13.999997
-17.999999 14.999998  -23.999999 14.999998  -23.999999 19  -21.999997 19  -22 20.999998
-19.999999 20.999998  -19.999999 22  -22.999999 21.999997  -22.999999 19.999997
-23.999999 19.999997  -23.999999 23.999998  -22.999999 23.999998  -22.999999 22.999997
-17.999999 22.999997  -17.999999 23.999998  -11 23.999998  -11 22.999997  -17 22.999997
-17 21.999997  -19 21.999997  -19 19.999997  -20.999999 19.999997  -20.999999 19  -19 19
-19 17.999998  -16 17.999998  -16 19  -17.999999 19  -17.999999 20.999998  -17 20.999998
-17 19.999997  -12 19.999997  -12 20.999998  -16 20.999998  -16 21.999997  -11 22  -11 19
-15.000001 19  -15.000001 16.999997  -19.999999 16.999997  -19.999999 17.999998
-20.999999 17.999998  -20.999999 16.999997  -22 16.999997  -22 17.999998  -22.999999 17.999998
-22.999999 16  -14 16  -14 17.999998  -9.999999 17.999999  -10.000001 23.999998
0.999999 23.999998  0.999999 19  0 19  0 20.999998  -1 20.999998  -1 17.999999  3.999999 17.999998
3.999999 9.999999  -1 9.999999  -1 6.999999  3.999999 6.999999  3.999999 3  9 3  9 3.999999
6.999999 3.999999  6.999999 4.999998  9 4.999998  9 6  6 6  6 3.999999  4.999998 3.999999
4.999998 6.999999  9.999999 6.999999  9.999999 1.999998  3.999999 1.999998  3.999999 0.999999
6 0.999999  6 -0  0.999999 -0  0.999999 3.999999  0 3.999999  0 -1  9 -1  9 -4  3 -4  3 -7.000001
6 -7.000001  6 -14  14.999998 -14  14.999998 -16  16 -16  16 -14  22 -14  22 -17  14.999998 -17
14.999998 -17.999999  22.999997 -17.999999  22.999997 -9  22 -9  22 -13  10.999998 -13
10.999998 -9  9.999999 -9  9.999999 -13  6.999999 -13  6.999999 -6  3.999999 -6
3.999999 -5.000001  9.999999 -5.000001  9.999999 -0  6.999999 -0  6.999999 0.999999
19.999997 0.999999  19.999997 -2.000001  13.999997 -2.000001  13.999997 -1  19 -1  19 -0  13 -0
13 -3  20.999998 -3  20.999998 1.999998  10.999998 1.999998  10.999998 7.999998  12 7.999998  12 3
20.999998 3  20.999998 3.999999  13 3.999999  13 12  9 12  9 16.999997  20.999998 16.999997
20.999998 17.999998  13 17.999998  13 20.999998  3.999999 20.999998  3.999999 22  13.999997 22
13.999997 19  22.999997 19  22.999997 19.999997  14.999998 19.999997  14.999998 20.999998
22.999997 20.999998  22.999997 22.999997  3 22.999997  3 19.999997  12 19.999997  12 17.999998
10.999998 17.999998  10.999998 19  7.999998 19  7.999998 10.999998  12 10.999998  12 9
10.999998 9  10.999998 9.999999  6.999999 9.999999  6.999999 19  6 19  6 9  9.999999 9
9.999999 7.999998  0 7.999998  0 9  4.999998 9  4.999998 19  1.999998 19  1.999998 23.999998
22.999997 23.999998  22.999997 25  -25 25  -25 -25  25 -25  25 25  23.999998 25
23.999998 17.999998  22 17.999998  22 16.999997  23.999998 16.999997  23.999998 7.999998
20.999998 7.999998  20.999998 6.999999  23.999998 6.999999  23.999998 -5.000001
22.999997 -5.000001  22.999997 6  14.999998 6  14.999998 13  16 13  16 6.999999
19.999997 6.999999  19.999997 7.999998  16.999997 7.999998  17 13.999997  10.999998 13.999997
10.999998 14.999998  22 14.999998  22 9.999999  19 9.999999  19 13  19.999997 13
19.999997 10.999998  20.999998 10.999998  20.999998 13.999997  17.999999 13.999997  17.999999 9
22.999997 9  22.999997 16  9.999999 16  9.999999 13  13.999997 13  13.999997 4.999998  22 4.999998
21.999997 -6  23.999998 -6  23.999998 -7.000001
;
4.999998 -20.999999  4.999998 -22  -2.000001 -22  -2.000001 -22.999999  9.999999 -22.999999
9.999999 -20.999999
;
-22 4.999998  -22.999999 4.999998  -22.999999 -1  -21.999997 -1  -21.999997 -17  -16 -17  -16 -13
-15.000001 -13  -15.000001 -20.999999  -7.000001 -20.999999  -7.000001 -19.999999  -14 -19.999999
-14 -12  -17 -12  -17 -16  -20.999999 -16  -20.999999 -11  -13 -11  -13 -14  -12 -14
-12 -9.999999  -20.999999 -10.000001  -20.999999 -0  -21.999997 -0
;
20.999998 -15.000001  16.999997 -15.000001  16.999997 -16  20.999998 -16
;
-17.999999 -15.000001  -17.999999 -12  -19.999999 -12  -19.999999 -15.000001
;
10.999998 -6  7.999998 -6  7.999998 -12  9 -12  9 -7.000001  9.999999 -7.000001  9.999999 -8
10.999998 -8
;
-12 9  -13 9  -13 9.999999  -17.999999 9.999999  -17.999999 7.999998  -13 7.999998  -13 1.999998
-10.999998 1.999998  -11 -3  -12 -3  -12 0.999999  -13 0.999999  -13 -4  -10.000001 -4
-10.000001 9.999999  -11 9.999999  -11 3  -12 3
;
-8 -5.000001  0 -5.000001  0 -4  -7.000001 -4  -7.000001 -3  -4 -3  -4 -2.000001  -8 -2.000001
;
-19.999999 12  -11 12  -11 13  -22.999999 13  -22.999999 6  -22 6  -22 12  -20.999999 12
-20.999999 0.999999  -19.999999 0.999999  -19.999999 -5.000001  -19 -5.000001  -19 3  -17.999999 3
-17.999999 -5.000001  -17 -5.000001  -17 3.999999  -19.999999 3.999999  -19.999999 4.999998
-16 4.999998  -16 -5.000001  -15.000001 -5.000001  -15.000001 6  -19.999999 6
;
-3 12  1.999998 12  1.999998 16  -3 16  -3 22  -8 22  -8 19  -5.000001 19  -5.000001 19.999997
-7.000001 19.999997  -7.000001 20.999998  -4 20.999998  -4 16  -5.000001 16  -5.000001 14.999998
0.999999 14.999998  0.999999 13  -2.000001 13  -2.000001 13.999997  -6 13.999997  -6 12  -9 12
-9 7.999998  -3 7.999998  -3 9  -8 9  -8 10.999998  -7.000001 10.999998  -7.000001 9.999999
-6 9.999999  -6 10.999998  -5.000001 10.999998  -5.000001 9.999999  -4 9.999999  -4 12
-5.000001 12  -5.000001 13  -3 13
"""
#: mazeS.xml's 30 agents (x y pairs, m).
_MAZE_AGENTS = """
12.594 16.422  -23.363198 -21.593773  -23.595285 -22.440891  -23.398011 -23.183569
-22.481267 -23.50849  -21.494898 -23.357634  -22.342015 -22.475704  -21.726985 -22.533725
-21.63415 -21.593773  -22.411641 -21.431312  -17.574114 -15.393007  -4.562053 -18.310798
-19.488914 22.457822  -4.503054 2.486508  23.497525 -4.23524  14.608004 -10.507932
4.410068 -20.474972  7.450207 -12.54752  6.488138 6.462973  0.56179 8.50256  11.606347 10.503664
-9.419777 -15.29264  -19.631403 11.483279  -16.69069 23.637857  -17.832768 22.59509
-6.440938 -3.448755  -3.683118 -3.340605  -5.547939 17.501204  -6.498055 17.552561
-7.345455 17.501204
"""
#: The maze is drawn on a 1 m grid; vertices are snapped to 0.1 m (see :func:`menge_maze`).
_MAZE_SNAP = 0.1


def maze_geometry() -> tuple[np.ndarray, tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Menge's ``maze``: agent starts (30, 2), its ten wall polygons, and their convex pieces (m).

    The walls are snapped to a 0.1 m grid before they are cut into convex
    pieces (:func:`menge_maze` says why).
    """
    from ..geometry.decompose import convex_pieces

    walls = tuple(np.array(w.split(), float).reshape(-1, 2) for w in _MAZE_WALLS.split(";"))
    snapped = [np.round(w / _MAZE_SNAP) * _MAZE_SNAP for w in walls]
    pieces = tuple(p for w in snapped for p in convex_pieces([w]))
    return np.array(_MAZE_AGENTS.split(), float).reshape(-1, 2), walls, pieces


def menge_maze(n: int | None = None, *, max_steps: int = 8000, seed=None) -> Scenario:
    """Menge's ``maze``: 30 agents find the exit of a 50 m maze of 1 m corridors and gather in a box outside.

    Agents (radius 0.19 m, 1.04 m/s) start where ``mazeS.xml`` puts them (a
    cluster of nine in the south-west corner, the rest spread through the
    maze) and go to the box ``[21, 26] x [26, 31]`` outside the exit at the
    north-east corner, each to its own slot (the module's AABB rule); dt
    0.1 s, arrived within 0.25 m. The ten wall polygons (534 vertices) are
    cut into 213 convex obstacles. Menge's file is drawn on a 1 m grid,
    with export noise (``20.999998``) and one vertex 13 mm off the grid
    (``(14, -21.013)``); that vertex would leave a convex piece 9 m long and
    13 mm wide whose 0.08 degree corner, offset outwards by the roadmap
    (mitered), spears through the corridors, so the walls are snapped to a
    0.1 m grid (no vertex moves more than 13 mm). Menge guides the agents
    with a roadmap (``mazeRoadmap.txt``) and switches to the goal once in
    the exit cell; here the obstacle roadmap routes them. Building the scene
    takes about a minute (the roadmap among 213 obstacles).

    Parameters
    ----------
    n : None or 30
    max_steps : int
    seed : None
    """
    from .corridors import _no_seed

    _no_seed(seed, "menge_maze")
    _fixed(n, 30, "menge_maze")
    starts, _, pieces = maze_geometry()
    r = 0.19
    return _menge_scenario(
        "menge_maze",
        starts=starts,
        goals=_box_slots(_box(21, 26, 26, 31), np.full(len(starts), r), "menge_maze's goal box"),
        radii=np.full(len(starts), r),
        speeds=np.full(len(starts), 1.04),
        tolerance=0.25,
        max_steps=max_steps,
        obstacles=pieces,
        assignment="unlabelled",
    )


def _fixed(n, count: int, name: str) -> None:
    """``bvcnav run --n`` on a fixed Menge scene: only its own agent count."""
    from .model import ScenarioError

    if n is not None and n != count:
        raise ScenarioError(f"n: {name} is Menge's fixed scene of {count} agents, got {n}")


MENGE_BUILTINS: dict[str, Callable[..., Scenario]] = {
    "menge_headon": menge_headon,
    "menge_swap": menge_swap,
    "menge_concave": menge_concave,
    "menge_bottleneck": menge_bottleneck,
    "menge_goal_distance": menge_goal_distance,
    "menge_stadium": menge_stadium,
    "menge_maze": menge_maze,
}
