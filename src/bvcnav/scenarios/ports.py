"""Ports of public benchmark scenes: Menge's core examples and CrowdNav's crossing scenes.

Each generator follows the original's geometry, agent radii, speeds, time step
and goal test; where the original draws random numbers, the same
distributions are drawn from numpy's generator (so seeds do not reproduce the
original's exact layouts).

* Menge (Curtis, Best and Manocha 2016), ``examples/core``: ``4square``
  (four 5 x 5 groups swap diagonally through the corridors between four
  square blocks; the fourth group is bigger and slower)
  and ``circle`` (100 agents of random radius on a 8.56 m circle to the
  antipodes). Menge's agents walk at ``pref_speed``; here that is each
  robot's top speed.
* CrowdNav (Chen, Liu, Kreiss and Alahi 2019, ``crowd_sim.py``):
  ``circle_crossing`` (humans on a 4 m circle with +-0.5 m noise to the
  mirrored point) and ``square_crossing`` (random starts on one half of a
  10 m square, goals on the other half), human radius 0.3 m, preferred
  speed 1 m/s, dt 0.25 s, rejection sampling at 2 r + 0.2 m and arrival
  within one radius, as the original.
"""

from __future__ import annotations

import math

import numpy as np

from .model import Scenario, ScenarioError, builtin_count, check_run_size

__all__ = ["menge_4square", "menge_circle", "crowdnav_circle", "crowdnav_square", "PORT_BUILTINS"]

#: Menge 4square: per-group radius (m) and preferred speed (m/s); group 4 is ``r 0.35, 0.75 m/s``.
_SQUARE_RADII = (0.2, 0.2, 0.2, 0.35)
_SQUARE_SPEEDS = (1.34, 1.34, 1.34, 0.75)
#: CrowdNav's humans: radius (m) and the rejection distance ``2 r + discomfort_dist`` (m).
_CROWDNAV_RADIUS = 0.3
_CROWDNAV_MIN_DIST = 2 * _CROWDNAV_RADIUS + 0.2
_MAX_DRAWS = 10_000


def menge_4square(n: int = 100, seed=0, *, max_steps: int = 8000) -> Scenario:
    """Menge's ``4square``: four square groups in the corners swap diagonally between four blocks.

    Four 4 m square obstacles (corners at +-1.333 and +-5.333 m) leave a
    cross of 2.67 m wide corridors through the centre. Each group is a
    ``k x k`` grid (``n = 4 k^2``, default ``k = 5``) of pitch 1.333 m
    whose inner corner is at ``(+-7.3, +-7.3)`` m; every start is displaced
    by a uniform distance in [0, 0.25] m in a random direction (Menge's
    ``displace_dist``). Goals mirror the starts through the origin (Menge's
    ``mirror`` goal selector). Groups 1-3: radius 0.2 m, 1.34 m/s; group 4
    (north-east): radius 0.35 m, 0.75 m/s. dt 0.1 s, goal reached within
    0.05 m, as in Menge. The free space is eroded by the largest radius
    (``safety_radius`` 0.35 m), so every disc stays clear of the blocks.

    Parameters
    ----------
    n : int
        Robots, ``4 k^2`` for an integer ``k >= 1``.
    seed : int, Generator or None
        The start displacements.
    """
    n = builtin_count(n, "n", minimum=4)
    k = math.isqrt(n // 4)
    if 4 * k * k != n:
        raise ScenarioError(f"n: menge_4square needs four square groups, n = 4 k^2 (4, 16, 36, 64, 100, ...), got {n}")
    check_run_size(n, max_steps)
    rng = np.random.default_rng(seed)
    ij = np.stack(np.meshgrid(np.arange(k), np.arange(k), indexing="ij"), -1).reshape(-1, 2)
    corners = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)], float)
    starts = np.concatenate([c * (7.3 + 1.333 * ij) for c in corners])
    angle = rng.uniform(0.0, 2 * np.pi, n)
    starts += rng.uniform(0.0, 0.25, n)[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    group = np.repeat(np.arange(4), k * k)
    block = np.array([[1.333, 1.333], [5.333, 1.333], [5.333, 5.333], [1.333, 5.333]])  # CCW
    obstacles = tuple(block * c if c[0] * c[1] > 0 else (block * c)[::-1] for c in corners)  # mirrors stay CCW
    return Scenario(
        name="menge_4square",
        starts=starts,
        goals=-starts,
        dt=0.1,
        # the free space is eroded by the largest radius, so every disc stays clear of the blocks
        safety_radius=max(_SQUARE_RADII),
        max_speed=max(_SQUARE_SPEEDS),
        goal_tolerance=0.05,
        max_steps=max_steps,
        obstacles=obstacles,
        radii=np.asarray(_SQUARE_RADII)[group],
        speeds=np.asarray(_SQUARE_SPEEDS)[group],
    )


def menge_circle(n: int = 100, seed=0, *, max_steps: int = 8000) -> Scenario:
    """Menge's ``circle``: agents of random radius on a circle go to the antipodes.

    Menge's example: 100 agents evenly spaced on a circle of radius
    8.555987 m (for ``n`` above 100 the radius grows with ``n`` to keep the
    0.54 m spacing; below 100 it stays, so the ring is sparser), radii
    uniform in [0.15, 0.25] m, preferred speed 1.3 m/s, dt 0.1 s, goal
    reached within 0.1 m. The ring is dense: neighbours start 0.04-0.24 m
    apart edge to edge.

    Parameters
    ----------
    n : int
    seed : int, Generator or None
        The radii.
    """
    n = builtin_count(n, "n", minimum=2)
    check_run_size(n, max_steps)
    radius = 8.555987 * max(n, 100) / 100
    a = 2 * np.pi * np.arange(n) / n
    starts = radius * np.c_[np.cos(a), np.sin(a)]
    radii = np.random.default_rng(seed).uniform(0.15, 0.25, n)
    return Scenario(
        name="menge_circle",
        starts=starts,
        goals=-starts,
        dt=0.1,
        safety_radius=float(radii.min()),
        max_speed=1.3,
        goal_tolerance=0.1,
        max_steps=max_steps,
        radii=radii,
    )


def _place(draw, taken: list[np.ndarray], min_dist: float, name: str, n: int) -> np.ndarray:
    """CrowdNav's rejection loop: draw points until one is ``min_dist`` from every point in ``taken``."""
    for _ in range(_MAX_DRAWS):
        point = draw()
        others = np.asarray(taken).reshape(-1, 2)
        if not (np.hypot(*(others - point).T) < min_dist).any():
            return point
    raise ScenarioError(f"n: {name} could not place {n} humans ({_MAX_DRAWS} draws for one; too crowded)")


def _crowdnav_scenario(name: str, starts: list, goals: list, max_steps: int) -> Scenario:
    """CrowdNav's humans: radius 0.3 m, 1 m/s, dt 0.25 s; arrived within one radius (CrowdNav's test)."""
    return Scenario(
        name=name,
        starts=np.asarray(starts),
        goals=np.asarray(goals),
        dt=0.25,
        safety_radius=_CROWDNAV_RADIUS,
        max_speed=1.0,
        goal_tolerance=_CROWDNAV_RADIUS,
        max_steps=max_steps,
    )


def crowdnav_circle(n: int = 5, seed=0, *, max_steps: int = 2000) -> Scenario:
    """CrowdNav's ``circle_crossing``: humans near a 4 m circle go to the mirrored point.

    A start is a random point of the circle plus uniform noise in
    [-0.5, 0.5] m on each coordinate (``(random - 0.5) * v_pref``), its goal
    the start mirrored through the centre; a draw is rejected when it is
    within ``2 r + 0.2`` m of another human's start or goal (CrowdNav's
    ``generate_circle_crossing_human``). Radius 0.3 m, 1 m/s, dt 0.25 s;
    a human has arrived within one radius of its goal (CrowdNav's test).

    Parameters
    ----------
    n : int
        Humans (CrowdNav's default is 5).
    seed : int, Generator or None
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    rng = np.random.default_rng(seed)
    v, radius = 1.0, 4.0

    def draw():
        a = rng.uniform(0.0, 2 * np.pi)
        return radius * np.array([np.cos(a), np.sin(a)]) + (rng.random(2) - 0.5) * v

    starts: list[np.ndarray] = []
    for _ in range(n):
        s = _place(draw, starts + [-q for q in starts], _CROWDNAV_MIN_DIST, "crowdnav_circle", n)
        starts.append(s)
    return _crowdnav_scenario("crowdnav_circle", starts, [-s for s in starts], max_steps)


def crowdnav_square(n: int = 5, seed=0, *, max_steps: int = 2000) -> Scenario:
    """CrowdNav's ``square_crossing``: random starts on one half of a 10 m square, goals on the other.

    Each human draws its side once (``sign``); its start is drawn uniform on
    that half (``x in [0, 5] * sign``, ``y in [-5, 5]`` m) until it is ``2 r +
    0.2`` m from every other start, then its goal uniform on the other half
    until it is as far from every other goal (CrowdNav's
    ``generate_square_crossing_human``: two rejection loops). Radius 0.3 m,
    1 m/s, dt 0.25 s; a human has arrived within one radius of its goal.

    Parameters
    ----------
    n : int
        Humans (CrowdNav's default is 5).
    seed : int, Generator or None
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    rng = np.random.default_rng(seed)
    half = 10.0 * 0.5
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    for _ in range(n):
        sign = -1.0 if rng.random() > 0.5 else 1.0

        def start(sign=sign):
            return np.array([rng.random() * half * sign, (rng.random() - 0.5) * 2 * half])

        def goal(sign=sign):
            return np.array([rng.random() * half * -sign, (rng.random() - 0.5) * 2 * half])

        starts.append(_place(start, starts, _CROWDNAV_MIN_DIST, "crowdnav_square", n))
        goals.append(_place(goal, goals, _CROWDNAV_MIN_DIST, "crowdnav_square", n))
    return _crowdnav_scenario("crowdnav_square", starts, goals, max_steps)


PORT_BUILTINS = {
    "menge_4square": menge_4square,
    "menge_circle": menge_circle,
    "crowdnav_circle": crowdnav_circle,
    "crowdnav_square": crowdnav_square,
}
