"""SteerBench test cases as Menge ships them (``examples/core/steerbench``).

SteerBench (Singh, Kapadia, Faloutsos and Reinman, "SteerBench: a benchmark
suite for evaluating steering behaviors", Computer Animation and Virtual Worlds
20(5-6), 2009) defines small scenes, each testing one steering skill; Menge
(Curtis, Best and Manocha 2016) ports nine of them. Each generator here reads
the Menge scene (``*S.xml``: agent positions, radius, speed, time step,
obstacles) and behaviour (``*B.xml``: goal selectors, arrival tests):

* every agent has Menge's radius ``r = 0.5`` m; its top speed is Menge's
  ``pref_speed`` 1.04 m/s (as :mod:`bvcnav.scenarios.ports` does for Menge; the
  profiles' ``max_speed`` 2 m/s is ORCA's slack, not a walking speed); dt 0.1 s;
* the goal is the point the behaviour sends the agent to: ``mirror`` selectors
  reflect the agent's start, ``farthest`` picks the farthest goal of the set;
  for multi-state behaviours it is the *final* goal (``doorwayTwoway``: the far
  end past the door, the door point ``(0, 0.4)`` is only an intermediate goal
  that the obstacle router replaces); ``simple`` walks up and back, so its
  first goal is the goal and the return a waypoint;
* ``goal_tolerance`` is the arrival distance of the final state's
  ``goal_reached`` condition (Menge's test ``|p - g| <= distance`` for a point
  goal);
* every closed Menge obstacle (all are convex quadrilaterals) is an obstacle;
  the free space is eroded by ``r``, so the whole disc stays off the walls;
* starts displaced by Menge's ``displace_dist="u"`` are displaced here by a
  uniform distance in ``[displace_min, displace_max]`` in a uniform direction
  from numpy's generator (seeds do not reproduce Menge's layouts); goals that
  depend on the start (``mirror``, ``farthest``) use the displaced start.

One adaptation: in ``doubleSqueeze`` and ``wallSqueeze`` two agents that start
side by side (1 m apart) are sent to one Menge point goal. Two discs of radius
0.5 m cannot both be within 0.25 m of a point, and a scenario needs goals
``>= r_i + r_j`` apart, so agents sharing a goal keep their start formation
around it: goal_i = goal + (start_i - mean of the group's starts).

Names: ``steerbench_`` + the Menge folder name in snake case
(``doorwayTwoway`` -> ``steerbench_doorway_twoway``, ``4wayconfusion`` ->
``steerbench_4way_confusion``); :data:`STEERBENCH_BUILTINS` maps each to its
generator. The scenes with displaced starts (:data:`SEEDED`: frogger,
oncoming_obstacle, simple, surprise) take ``seed``; the others reject one
(they have no randomness). Every generator takes ``max_steps``; ``n`` may
be given but must equal the scene's agent count.
"""

from __future__ import annotations

import numpy as np

from .corridors import _no_seed
from .model import Scenario, ScenarioError, builtin_count, check_run_size

__all__ = [
    "steerbench_4way_confusion",
    "steerbench_curves",
    "steerbench_doorway_twoway",
    "steerbench_double_squeeze",
    "steerbench_frogger",
    "steerbench_oncoming_obstacle",
    "steerbench_simple",
    "steerbench_surprise",
    "steerbench_wall_squeeze",
    "STEERBENCH_BUILTINS",
    "MENGE_RADIUS",
    "MENGE_PREF_SPEED",
    "MENGE_DT",
]

#: Every SteerBench profile in Menge: ``r`` (m), ``pref_speed`` (m/s) and the scene's ``time_step`` (s).
MENGE_RADIUS = 0.5
MENGE_PREF_SPEED = 1.04
MENGE_DT = 0.1
_MAX_STEPS = 3000  # 300 s: ten times the slowest scene's straight-line time


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Menge's rectangular obstacle ``[x0, x1] x [y0, y1]`` as a CCW (4, 2) polygon, m."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _displace(points, low: float, high: float, rng: np.random.Generator) -> np.ndarray:
    """Menge's ``displace_dist="u"``: each point moved by U[low, high] m in a U[0, 2 pi) direction."""
    points = np.array(points, dtype=float)
    dist = rng.uniform(low, high, len(points))
    angle = rng.uniform(0.0, 2 * np.pi, len(points))
    return points + dist[:, None] * np.c_[np.cos(angle), np.sin(angle)]


def _farthest(starts: np.ndarray, goal_set) -> np.ndarray:
    """Menge's ``farthest`` goal selector: the goal of the set farthest from each start, (N, 2) m."""
    g = np.asarray(goal_set, dtype=float)
    d = np.linalg.norm(starts[:, None, :] - g[None, :, :], axis=2)
    return g[np.argmax(d, axis=1)]


def _spread_shared(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Agents sent to one point keep their start formation around it (``goal + start - mean start``)."""
    out = goals.copy()
    _, inverse = np.unique(goals, axis=0, return_inverse=True)
    for k in np.unique(inverse):
        group = np.flatnonzero(inverse.ravel() == k)
        if len(group) > 1:
            out[group] = goals[group] + starts[group] - starts[group].mean(axis=0)
    return out


#: The scenes whose starts are displaced at random (Menge's ``displace_dist``): the only ones taking ``seed``.
SEEDED = frozenset({"steerbench_frogger", "steerbench_oncoming_obstacle", "steerbench_simple", "steerbench_surprise"})


def _count(n, expected: int, name: str) -> None:
    if n is not None and builtin_count(n, "n") != expected:
        raise ScenarioError(f"n: {name} has a fixed {expected} agents (Menge's scene), got {n}")


def _scene(name, starts, goals, tolerance, max_steps, obstacles=None, waypoints=None) -> Scenario:
    """A SteerBench scenario: Menge's radius, pref_speed and dt for every agent."""
    starts = np.asarray(starts, dtype=float)
    check_run_size(len(starts), max_steps)
    return Scenario(
        name=name,
        starts=starts,
        goals=np.asarray(goals, dtype=float),
        dt=MENGE_DT,
        safety_radius=MENGE_RADIUS,
        max_speed=MENGE_PREF_SPEED,
        goal_tolerance=tolerance,
        max_steps=max_steps,
        obstacles=None if obstacles is None else tuple(obstacles),
        waypoints=waypoints,
    )


def steerbench_4way_confusion(n=None, seed=None, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``4wayconfusion``: two head-on pairs cross one point from four directions, open plane.

    Agents at ``(-1, -10.1)`` and ``(-1, 10.1)`` swap along ``x = -1`` (mirror
    in y); agents at ``(-10, -1)`` and ``(10, -1)`` swap along ``y = -1``
    (mirror in x). Both lines are exactly collinear head-on swaps. Arrived
    within 0.1 m. No obstacles, no randomness (a ``seed`` is an error).
    """
    _count(n, 4, "steerbench_4way_confusion")
    _no_seed(seed, "steerbench_4way_confusion")
    starts = np.array([[-1.0, -10.1], [-1.0, 10.1], [-10.0, -1.0], [10.0, -1.0]])
    goals = starts * np.array([[1, -1], [1, -1], [-1, 1], [-1, 1]])
    return _scene("steerbench_4way_confusion", starts, goals, 0.1, max_steps)


def steerbench_curves(n=None, seed=None, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``curves``: one agent follows an S-shaped channel between six walls to ``(0, 13)``.

    The agent starts at ``(-1, -3)`` below a wall block reaching to ``x = 2.1``
    (``y`` -1.99 .. 0) and ``x = 4.1`` (``y`` 0.01 .. 4); it must go round
    the right end, left through the 2 m channel ``4 < y < 6.01`` and round the
    left end of the upper block (``x = -4.1``) up to the goal. The blocks
    touch within 0.01 m, closed for a 0.5 m disc. Menge steers with a
    roadmap; here the obstacle router plans the route. Arrived within 0.25 m.
    """
    _count(n, 1, "steerbench_curves")
    _no_seed(seed, "steerbench_curves")
    walls = [
        _box(-100, -1.99, 2.1, 0),
        _box(-100, 0.01, 4.1, 2),
        _box(-100, 2.001, 2.1, 4),
        _box(-2.1, 6.01, 100, 8),
        _box(-4.1, 8.01, 100, 10),
        _box(-2.1, 10.001, 100, 12),
    ]
    return _scene("steerbench_curves", [[-1.0, -3.0]], [[0.0, 13.0]], 0.25, max_steps, walls)


def steerbench_doorway_twoway(n=None, seed=None, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``doorwayTwoway``: two agents pass each other through a 1.2 m door in a wall.

    A corridor ``-1 < y < 3.1`` between two 40 m walls is split at ``x = -0.2
    .. 0`` by a wall with a door ``-0.1 < y < 1.1`` (one agent wide: 0.2 m of
    slack for a 1 m disc). Agents start at ``(10, 1)`` and ``(-10, 1)``;
    Menge first sends both to the door point ``(0, 0.4)`` (within 0.75 m),
    then out to ``(-30, 1.05)`` and ``(30, 1.05)`` (within 0.25 m, the final
    state): those final goals are the goals here.
    """
    _count(n, 2, "steerbench_doorway_twoway")
    _no_seed(seed, "steerbench_doorway_twoway")
    walls = [
        _box(-20, 3.1, 20, 5.0),
        _box(-20, -3, 20, -1),
        _box(-0.2, -3, 0, -0.1),
        _box(-0.2, 1.1, 0, 5.0),
    ]
    starts = [[10.0, 1.0], [-10.0, 1.0]]
    goals = [[-30.0, 1.05], [30.0, 1.05]]
    return _scene("steerbench_doorway_twoway", starts, goals, 0.25, max_steps, walls)


def steerbench_double_squeeze(n=None, seed=None, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``doubleSqueeze``: two pairs side by side meet head on in a 2.5 m corridor.

    Walls at ``|y| >= 1.25`` (x -20 .. 20); pairs at ``x = -10`` and ``x =
    10``, ``y = +-0.5``, each going to the farthest of ``(+-15, 0)``. Two
    discs cannot share a point goal: each pair keeps its formation around
    it (goals ``(+-15, +-0.5)``, see the module docstring). Arrived within 0.25 m.
    """
    _count(n, 4, "steerbench_double_squeeze")
    _no_seed(seed, "steerbench_double_squeeze")
    walls = [_box(-20, 1.25, 20, 3), _box(-20, -3, 20, -1.25)]
    starts = np.array([[-10.0, -0.5], [10.0, -0.5], [-10.0, 0.5], [10.0, 0.5]])
    goals = _spread_shared(starts, _farthest(starts, [[15.0, 0.0], [-15.0, 0.0]]))
    return _scene("steerbench_double_squeeze", starts, goals, 0.25, max_steps, walls)


def steerbench_frogger(n=None, seed=0, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``frogger``: one agent walks north across the paths of three agents walking east or west.

    The agent starts near ``(-0.5, -8.5)`` (displaced by U[0, 1] m) and goes
    to its start mirrored in y; the three crossers at ``(-9.5, 0.5)``,
    ``(13.5, 4.5)`` and ``(-16.5, 6.5)`` go to their starts mirrored in x.
    Arrived within 0.1 m; open plane.
    """
    _count(n, 4, "steerbench_frogger")
    rng = np.random.default_rng(seed)
    walker = _displace([[-0.5, -8.5]], 0.0, 1.0, rng)
    crossers = np.array([[-9.5, 0.5], [13.5, 4.5], [-16.5, 6.5]])
    starts = np.concatenate([walker, crossers])
    goals = np.concatenate([walker * [1, -1], crossers * [-1, 1]])
    return _scene("steerbench_frogger", starts, goals, 0.1, max_steps)


def steerbench_oncoming_obstacle(n=None, seed=0, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``oncomingObstacle``: two agents meet head on at a box that blocks one side of their line.

    Starts near ``(-1, 10.1)`` and ``(-1, -10)`` (displaced by U[0, 1] m), goals
    the farthest of ``(0, 10)`` and ``(0, -10)``; a 1.28 x 1 m box ``x -1.98
    .. -0.7, y -0.5 .. 0.5`` stands on the way. Arrived within 0.25 m.
    """
    _count(n, 2, "steerbench_oncoming_obstacle")
    rng = np.random.default_rng(seed)
    starts = _displace([[-1.0, 10.1], [-1.0, -10.0]], 0.0, 1.0, rng)
    goals = _farthest(starts, [[0.0, 10.0], [0.0, -10.0]])
    walls = [_box(-1.98, -0.5, -0.7, 0.5)]
    return _scene("steerbench_oncoming_obstacle", starts, goals, 0.25, max_steps, walls)


def steerbench_simple(n=None, seed=0, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``simple``: one agent walks 10 m north and back.

    It starts near ``(-1, 0)`` (displaced by U[0, 1] m); Menge's ``Walk`` state
    sends it to the farthest of ``(-1, 10)`` and ``(-1, 0)``, then ``Walk2``
    to the farthest from there. Here the first is the goal and the second a
    waypoint (:mod:`bvcnav.scenarios.missions`); each within 0.25 m.
    """
    _count(n, 1, "steerbench_simple")
    rng = np.random.default_rng(seed)
    goal_set = [[-1.0, 10.0], [-1.0, 0.0]]
    starts = _displace([[-1.0, 0.0]], 0.0, 1.0, rng)
    goals = _farthest(starts, goal_set)
    back = _farthest(goals, goal_set)
    return _scene("steerbench_simple", starts, goals, 0.25, max_steps, waypoints=(back,))


def steerbench_surprise(n=None, seed=0, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``surprise``: two agents meet at a blind crossing of two 2.2 m corridors.

    Four blocks leave the cross ``|x| < 1.1`` or ``|y| < 1.1``. One agent
    starts near ``(0, 10)`` (displaced by U[0, 0.5] m) and goes to its start
    mirrored in y; the other starts at ``(10, 0)`` and goes to ``(-10, 0)``.
    Arrived within 0.1 m.
    """
    _count(n, 2, "steerbench_surprise")
    rng = np.random.default_rng(seed)
    walker = _displace([[0.0, 10.0]], 0.0, 0.5, rng)
    starts = np.concatenate([walker, [[10.0, 0.0]]])
    goals = np.concatenate([walker * [1, -1], [[-10.0, 0.0]]])
    walls = [
        _box(1.1, 1.1, 50, 50),
        _box(-50, 1.1, -1.1, 50),
        _box(1.1, -50, 50, -1.1),
        _box(-50, -50, -1.1, -1.1),
    ]
    return _scene("steerbench_surprise", starts, goals, 0.1, max_steps, walls)


def steerbench_wall_squeeze(n=None, seed=None, *, max_steps: int = _MAX_STEPS) -> Scenario:
    """``wallSqueeze``: one agent meets a pair where a wall block narrows the corridor to one lane.

    Walls at ``|y| >= 1.25``; a block ``x -0.9 .. 0`` rises from the lower wall
    to ``y = -0.1``, leaving 1.35 m (one agent). One agent from ``(10, 0)`` to
    ``(-10, 0)``, a pair from ``(-10, +-0.5)`` to ``(10, 0)`` kept in formation
    (goals ``(10, +-0.5)``, see the module docstring). Arrived within 0.25 m.
    """
    _count(n, 3, "steerbench_wall_squeeze")
    _no_seed(seed, "steerbench_wall_squeeze")
    walls = [_box(-20, 1.25, 20, 3), _box(-20, -3, 20, -1.25), _box(-0.9, -3, 0, -0.1)]
    starts = np.array([[10.0, 0.0], [-10.0, 0.5], [-10.0, -0.5]])
    goals = _spread_shared(starts, _farthest(starts, [[10.0, 0.0], [-10.0, 0.0]]))
    return _scene("steerbench_wall_squeeze", starts, goals, 0.25, max_steps, walls)


STEERBENCH_BUILTINS = {
    "steerbench_4way_confusion": steerbench_4way_confusion,
    "steerbench_curves": steerbench_curves,
    "steerbench_doorway_twoway": steerbench_doorway_twoway,
    "steerbench_double_squeeze": steerbench_double_squeeze,
    "steerbench_frogger": steerbench_frogger,
    "steerbench_oncoming_obstacle": steerbench_oncoming_obstacle,
    "steerbench_simple": steerbench_simple,
    "steerbench_surprise": steerbench_surprise,
    "steerbench_wall_squeeze": steerbench_wall_squeeze,
}
