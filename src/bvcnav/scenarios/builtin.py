"""Built-in scenarios; defaults reproduce Guo & Zuo's experiments (section IV)."""

from __future__ import annotations

import math

import numpy as np

from .model import CenterRegion, Scenario, ScenarioError, builtin_count, builtin_length, check_run_size

__all__ = ["intersection", "circle", "random", "BUILTINS"]


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def intersection(
    *,
    half_width: float = 4.0,
    center_radius: float = 0.5,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 2000,
) -> Scenario:
    """Guo & Zuo's 3-robot corridor intersection (IV-A), modelled as Guo & Zuo do.

    A convex square workspace ``[-w, w]^2`` (``w = half_width + 1``) stands
    for the intersection, with a center region of radius ``center_radius`` at
    the origin. Robot 0 starts in the west arm and goes north, robot 1 starts
    south and goes west, robot 2 starts east and goes south; each first enters
    the center region (two-phase navigation).

    Returns
    -------
    Scenario
    """
    w = builtin_length(half_width, "half_width")
    starts = np.array([[-w, 0.0], [0.0, -w], [w, 0.0]])
    goals = np.array([[0.0, w], [-w, 0.0], [0.0, -w]])
    b = w + 1.0
    return Scenario(
        name="intersection",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        workspace=np.array([[-b, -b], [b, -b], [b, b], [-b, b]]),
        center=CenterRegion(np.zeros(2), center_radius),
    )


def circle(
    n: int = 100,
    radius: float = 20.0,
    perturbation: float = 0.1,
    seed=0,
    *,
    center_radius: float | None = 2.0,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 5000,
) -> Scenario:
    """Robots evenly on a circle swap to antipodal points (Guo & Zuo, IV-A).

    Parameters
    ----------
    n : int
        Number of robots.
    radius : float, m
        Circle radius (Guo & Zuo: 20 m for 100 robots).
    perturbation : float, m
        Each start is moved by a uniform random offset in a disc of this
        radius to break symmetry (0 gives the perfectly symmetric circle).
        Goals are the antipodes of the unperturbed positions.
    seed : int, Generator or None
    center_radius : float or None, m
        Radius of the center region at the origin that robots pass through
        first (Guo & Zuo's two-phase strategy); None disables it.

    Returns
    -------
    Scenario
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    radius = builtin_length(radius, "radius")
    perturbation = builtin_length(perturbation, "perturbation", nonneg=True)
    safety_radius = builtin_length(safety_radius, "safety_radius", nonneg=True)
    theta = 2 * np.pi * np.arange(n) / n
    nominal = radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    rng = _rng(seed)
    r = perturbation * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(0, 2 * np.pi, size=n)
    starts = nominal + np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    spacing = 2 * radius * math.sin(math.pi / n) if n > 1 else math.inf
    if spacing - 2 * perturbation < 2 * safety_radius:
        raise ScenarioError(
            f"radius: {radius} m is too small for {n} robots (spacing {spacing:.3g} m); "
            f"use radius >= {n * (2 * safety_radius + 2 * perturbation) / (2 * np.pi) * 1.1:.3g}"
        )
    return Scenario(
        name="circle",
        starts=starts,
        goals=-nominal,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        center=None if center_radius is None else CenterRegion(np.zeros(2), center_radius),
    )


def _jittered_grid(n: int, side: float, min_sep: float, rng: np.random.Generator) -> np.ndarray:
    """n points in [0, side]^2, pairwise >= min_sep, from a jittered grid."""
    m = math.ceil(math.sqrt(n / 0.7))
    s = side / m
    if s <= min_sep * 1.02:
        raise ScenarioError(f"box: {side} m is too small for {n} robots; use box >= {min_sep * 1.05 * m:.3g}")
    sites = rng.choice(m * m, size=n, replace=False)
    centres = (np.stack([sites % m, sites // m], axis=1) + 0.5) * s
    a = 0.5 * (s - min_sep * 1.01)
    return centres + rng.uniform(-a, a, size=(n, 2))


def random(
    n: int = 50,
    seed=0,
    *,
    box: float | None = None,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 3000,
) -> Scenario:
    """Random collision-free starts and goals in a square box (seeded).

    Starts and goals are drawn independently from a jittered grid, so every
    pair is at least ``2.02 r_s`` apart. The box is also the workspace.

    Parameters
    ----------
    n : int
    seed : int, Generator or None
    box : float, m
        Side of the box; default ``sqrt(2 n)`` m (2 m^2 per robot: 50 robots
        in 10 m x 10 m).

    Returns
    -------
    Scenario
    """
    n = builtin_count(n, "n")
    check_run_size(n, max_steps)
    side = math.sqrt(2.0 * n) if box is None else builtin_length(box, "box")
    safety_radius = builtin_length(safety_radius, "safety_radius", nonneg=True)
    rng = _rng(seed)
    starts = _jittered_grid(n, side, 2 * safety_radius, rng) - side / 2
    goals = _jittered_grid(n, side, 2 * safety_radius, rng) - side / 2
    h = side / 2
    return Scenario(
        name="random",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        workspace=np.array([[-h, -h], [h, -h], [h, h], [-h, h]]),
    )


#: Built-in scenario generators by name.
BUILTINS = {"intersection": intersection, "circle": circle, "random": random}

from .corridors import bottleneck, cross, cross_convex, obstacles  # noqa: E402 (corridors imports model only)

BUILTINS.update({"cross": cross, "cross_convex": cross_convex, "bottleneck": bottleneck, "obstacles": obstacles})

from .fleets import blocks_groups, formation, warehouse  # noqa: E402

BUILTINS.update({"formation": formation, "blocks_groups": blocks_groups, "warehouse": warehouse})

from .mixed import MIXED_BUILTINS  # noqa: E402

BUILTINS.update(MIXED_BUILTINS)

from .ports import PORT_BUILTINS  # noqa: E402

BUILTINS.update(PORT_BUILTINS)

from .steerbench import STEERBENCH_BUILTINS  # noqa: E402

BUILTINS.update(STEERBENCH_BUILTINS)

from .menge import MENGE_BUILTINS  # noqa: E402

BUILTINS.update(MENGE_BUILTINS)
