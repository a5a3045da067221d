"""Ports of public benchmark scenes: Menge's core examples and CrowdNav's crossing scenes.

Each generator follows the original's geometry, agent radii, speeds, time step
and goal test; where the original draws random numbers, the same
distributions are drawn from numpy's generator (so seeds do not reproduce the
original's exact layouts).

* Menge (Curtis, Best and Manocha 2016), ``examples/core``: ``4square``
  (four 5 x 5 groups swap diagonally; the fourth group is bigger and slower)
  and ``circle`` (100 agents of random radius on a 8.56 m circle to the
  antipodes). Menge's agents walk at ``pref_speed``; here that is each
  robot's top speed.
* CrowdNav (Chen, Liu, Kreiss and Alahi 2019, ``crowd_sim.py``):
  ``circle_crossing`` (humans on a 4 m circle with +-0.5 m noise to the
  mirrored point) and ``square_crossing`` (random starts on one half of a
  10 m square, goals on the other half), human radius 0.3 m, preferred
  speed 1 m/s, dt 0.25 s, rejection sampling at 2 r + 0.2 m as the
  original.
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
    """Menge's ``4square``: four square groups in the corners swap diagonally.

    Each group is a ``k x k`` grid (``n = 4 k^2``, default ``k = 5``) of pitch
    1.333 m whose inner corner is at ``(+-7.3, +-7.3)`` m; every start is
    displaced by a uniform distance in [0, 0.25] m in a random direction
    (Menge's ``displace_dist``). Goals mirror the starts through the origin
    (Menge's ``mirror`` goal selector). Groups 1-3: radius 0.2 m, 1.34 m/s;
    group 4 (north-east): radius 0.35 m, 0.75 m/s. dt 0.1 s, goal reached
    within 0.05 m, as in Menge.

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
    return Scenario(
        name="menge_4square",
        starts=starts,
        goals=-starts,
        dt=0.1,
        safety_radius=min(_SQUARE_RADII),
        max_speed=max(_SQUARE_SPEEDS),
        goal_tolerance=0.05,
        max_steps=max_steps,
        radii=np.asarray(_SQUARE_RADII)[group],
        speeds=np.asarray(_SQUARE_SPEEDS)[group],
    )


def menge_circle(n: int = 100, seed=0, *, max_steps: int = 8000) -> Scenario:
    """Menge's ``circle``: agents of random radius on a circle go to the antipodes.

    Menge's example: 100 agents evenly spaced on a circle of radius
    8.555987 m (for other ``n`` the radius scales with ``n`` to keep the 0.54
    m spacing), radii uniform in [0.15, 0.25] m, preferred speed 1.3 m/s,
    dt 0.1 s, goal reached within 0.1 m. The ring is dense: neighbours start
    0.04-0.24 m apart edge to edge.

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


def _rejection(draw, n: int, min_dist: float, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``(start, goal)`` pairs until ``n`` are accepted (CrowdNav's rejection test)."""
    starts: list[np.ndarray] = []
    goals: list[np.ndarray] = []
    for _ in range(_MAX_DRAWS):
        if len(starts) == n:
            break
        s, g, check_goal_vs_starts = draw()
        others = np.asarray(starts).reshape(-1, 2)
        other_goals = np.asarray(goals).reshape(-1, 2)
        near = np.hypot(*(others - s).T) < min_dist
        near |= np.hypot(*(other_goals - g).T) < min_dist
        if check_goal_vs_starts:
            near |= np.hypot(*(others - g).T) < min_dist
        if not near.any():
            starts.append(s)
            goals.append(g)
    if len(starts) < n:
        raise ScenarioError(f"n: {name} placed only {len(starts)} of {n} robots in {_MAX_DRAWS} draws (too crowded)")
    return np.asarray(starts), np.asarray(goals)


def _crowdnav_scenario(name: str, starts: np.ndarray, goals: np.ndarray, max_steps: int) -> Scenario:
    """CrowdNav's humans: radius 0.3 m, 1 m/s, dt 0.25 s; goal tolerance 0.05 m."""
    return Scenario(
        name=name,
        starts=starts,
        goals=goals,
        dt=0.25,
        safety_radius=_CROWDNAV_RADIUS,
        max_speed=1.0,
        goal_tolerance=0.05,
        max_steps=max_steps,
    )


def crowdnav_circle(n: int = 5, seed=0, *, max_steps: int = 2000) -> Scenario:
    """CrowdNav's ``circle_crossing``: humans near a 4 m circle go to the mirrored point.

    A start is a random point of the circle plus uniform noise in
    [-0.5, 0.5] m on each coordinate (``(random - 0.5) * v_pref``), its goal
    the start mirrored through the centre; a draw is rejected when its start
    or goal is within ``2 r + 0.2`` m of another's start or goal. Radius
    0.3 m, 1 m/s, dt 0.25 s (CrowdNav's defaults); goal tolerance 0.05 m.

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
        s = radius * np.array([np.cos(a), np.sin(a)]) + (rng.random(2) - 0.5) * v
        return s, -s, True

    starts, goals = _rejection(draw, n, _CROWDNAV_MIN_DIST, "crowdnav_circle")
    return _crowdnav_scenario("crowdnav_circle", starts, goals, max_steps)


def crowdnav_square(n: int = 5, seed=0, *, max_steps: int = 2000) -> Scenario:
    """CrowdNav's ``square_crossing``: random starts on one half of a 10 m square, goals on the other.

    Each human draws a side; its start is uniform on that half
    (``x in [0, 5] * sign``, ``y in [-5, 5]`` m) and its goal uniform on the
    other half; a draw is rejected when the start is within ``2 r + 0.2`` m
    of another start or the goal of another goal. Radius 0.3 m, 1 m/s, dt
    0.25 s; goal tolerance 0.05 m.

    Parameters
    ----------
    n : int
        Humans (CrowdNav's default is 5).
    seed : int, Generator or None
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    rng = np.random.default_rng(seed)
    width = 10.0

    def draw():
        sign = -1.0 if rng.random() > 0.5 else 1.0
        s = np.array([rng.random() * width * 0.5 * sign, (rng.random() - 0.5) * width])
        g = np.array([rng.random() * width * 0.5 * -sign, (rng.random() - 0.5) * width])
        return s, g, False

    starts, goals = _rejection(draw, n, _CROWDNAV_MIN_DIST, "crowdnav_square")
    return _crowdnav_scenario("crowdnav_square", starts, goals, max_steps)


PORT_BUILTINS = {
    "menge_4square": menge_4square,
    "menge_circle": menge_circle,
    "crowdnav_circle": crowdnav_circle,
    "crowdnav_square": crowdnav_square,
}
