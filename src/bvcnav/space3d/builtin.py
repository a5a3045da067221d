"""Built-in 3D scenarios: a sphere swap, a formation change, two crossing layers, RVO2-3D's Sphere.

Distances are in units of the robot spacing ``2 r_s`` or stated in metres.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenarios.model import ScenarioError, builtin_count, builtin_length
from .scenario import CenterBall, Scenario3D

__all__ = ["sphere", "formation", "layers", "rvo2_sphere", "BUILTINS_3D", "fibonacci_sphere"]


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (the Fibonacci lattice: golden-angle spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    rho = np.sqrt(1.0 - z * z)
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])


def sphere(
    n: int = 100,
    radius: float | None = None,
    *,
    seed=0,
    perturbation: float = 0.01,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 4000,
    downwash: float = 1.0,
) -> Scenario3D:
    """N robots on a sphere swap to their antipodes (the 3D analogue of Guo & Zuo's circle).

    Starts are a Fibonacci lattice on the sphere, each displaced by a uniform
    random offset of up to ``perturbation`` m per axis (the symmetric swap is
    the hard deadlock case, as on the circle); goals are the antipodes of the
    unperturbed starts.

    Parameters
    ----------
    n : int
    radius : float, m, optional
        Default ``6 r_s sqrt(n)`` (the lattice spacing is then about 21 r_s):
        12.0 m for 100 robots, 37.9 m for 1,000 at ``r_s = 0.2`` m.
    seed : int, Generator or None
    """
    n = builtin_count(n, "n")
    r = 6.0 * safety_radius * math.sqrt(n) if radius is None else builtin_length(radius, "radius")
    base = fibonacci_sphere(n) * r
    jitter = _rng(seed).uniform(-perturbation, perturbation, base.shape)
    return Scenario3D(
        name="sphere",
        starts=base + jitter,
        goals=-base,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        downwash=downwash,
    )


def _grid(nx: int, ny: int, nz: int, spacing: float) -> np.ndarray:
    axes = [(np.arange(k) - (k - 1) / 2) * spacing for k in (nx, ny, nz)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def formation(
    side: int = 4,
    *,
    spacing: float = 1.0,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 2000,
    downwash: float = 2.0,
) -> Scenario3D:
    """A cube of ``side^3`` drones re-forms into a sphere shell (a formation change) above it.

    Starts: a cubic grid of ``spacing`` m centred at ``z = 2 + extent``; goals:
    a Fibonacci sphere shell of the same robots, centred at the same point,
    robot ``k`` assigned to the shell point closest in height order (so the
    cube's top layer goes to the shell's top). Downwash ``c = 2`` by default
    (Crazyswarm-style ellipsoids). Workspace: a box around both shapes.
    """
    side = builtin_count(side, "side", minimum=2)
    spacing = builtin_length(spacing, "spacing")
    n = side**3
    extent = (side - 1) * spacing / 2
    centre = np.array([0.0, 0.0, 2.0 + extent * downwash])
    starts = _grid(side, side, side, spacing) * np.array([1.0, 1.0, downwash]) + centre
    shell_r = max(extent * 2.0, spacing * math.sqrt(n / (4 * math.pi)) * 1.6 * max(1.0, downwash))
    shell = fibonacci_sphere(n) * shell_r + centre
    goals = shell[np.argsort(-shell[:, 2], kind="stable")][np.argsort(np.argsort(-starts[:, 2], kind="stable"))]
    pts = np.vstack([starts, goals])
    pad = 2.0 + 2 * safety_radius * downwash
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    lo[2] = min(lo[2], 0.0)
    return Scenario3D(
        name="formation3d",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        downwash=downwash,
        box=np.array([lo, hi]),
    )


def layers(
    per_layer: int = 8,
    *,
    spacing: float = 1.0,
    gap: float = 0.6,
    length: float = 10.0,
    dt: float = 0.2,
    safety_radius: float = 0.2,
    max_speed: float = 1.0,
    goal_tolerance: float = 0.05,
    max_steps: int = 2000,
    downwash: float = 2.0,
    center_radius: float | None = None,
) -> Scenario3D:
    """Two layers of ``per_layer x per_layer`` drones cross: one flies east, the other north, swapping height.

    The lower layer (``z = h``) flies along +x and climbs to the upper height,
    the upper one (``z = h + gap``) along +y and descends: their paths cross
    in the middle of the box. With ``downwash = 2`` the layers' ellipsoids
    (vertical radius 0.4 m) must pass ``>= 0.8 m`` apart vertically, so a
    ``gap`` of 0.6 m forces them to interleave in the crossing zone.
    """
    k = builtin_count(per_layer, "per_layer")
    spacing = builtin_length(spacing, "spacing")
    gap = builtin_length(gap, "gap")
    length = builtin_length(length, "length")
    if spacing < 2 * safety_radius:
        raise ScenarioError(f"spacing: expected >= 2 * safety_radius = {2 * safety_radius:g} m, got {spacing:g}")
    off = (np.arange(k) - (k - 1) / 2) * spacing
    a, b = np.meshgrid(off, off, indexing="ij")
    a, b = a.ravel(), b.ravel()
    block = (k - 1) * spacing
    h = 2.0
    far = length / 2 + block / 2
    z_lo, z_hi = h, h + gap + 2 * safety_radius * downwash
    lower_s = np.column_stack([a - far, b, np.full(k * k, z_lo)])
    lower_g = np.column_stack([a + far, b, np.full(k * k, z_hi)])
    upper_s = np.column_stack([a, b - far, np.full(k * k, z_hi)])
    upper_g = np.column_stack([a, b + far, np.full(k * k, z_lo)])
    starts = np.vstack([lower_s, upper_s])
    goals = np.vstack([lower_g, upper_g])
    ext = far + block / 2 + 1.0
    box = np.array([[-ext, -ext, 0.0], [ext, ext, z_hi + h]])
    center = None if center_radius is None else CenterBall(np.array([0.0, 0.0, (z_lo + z_hi) / 2]), center_radius)
    return Scenario3D(
        name="layers",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=safety_radius,
        max_speed=max_speed,
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        downwash=downwash,
        box=box,
        center=center,
    )


def _rvo2_sphere_points() -> np.ndarray:
    """(812, 3) start positions of RVO2-3D's ``examples/Sphere.cc``, m, in its float32 arithmetic."""
    f = np.float32
    two_pi = f(6.28318530717958647692)
    points = []
    i = 0
    while f(i) < f(5.0) * two_pi:  # latitude rings 0.1 rad apart on a 100 m sphere
        z = f(100.0) * np.cos(f(i) / f(10.0), dtype=f)
        r = f(100.0) * np.sin(f(i) / f(10.0), dtype=f)
        j = 0
        while f(j) < r / f(2.5):  # agents 2.5 m apart along the ring
            a = f(j) * two_pi / (r / f(2.5))
            points.append((r * np.cos(a, dtype=f), r * np.sin(a, dtype=f), z))
            j += 1
        i += 1
    return np.array(points, dtype=float)


def rvo2_sphere(*, max_steps: int = 6000) -> Scenario3D:
    """RVO2-3D's ``Sphere`` example: agents on a 100 m sphere fly to their antipodes.

    A port of ``examples/Sphere.cc`` of RVO2-3D (van den Berg, Guy, Snape, Lin &
    Manocha): time step 0.125 s, agent radius 1.5 m (``r_s``), preferred speed
    1 m/s (the example's preferred velocity has unit length; its ``maxSpeed``
    of 2 m/s is never asked for), goals the antipodes, an agent counts as
    arrived within two radii (3 m) as in its ``reachedGoal``. Starts are the
    example's rings of latitude (0.1 rad apart, agents 2.5 m apart along each
    ring, computed in float32 as the C++ does). The example overlaps three
    pairs of agents (a ring's last agent lands within 0.3-2.8 m of its first:
    ``r / 2.5`` is not an integer); ORCA pushes them apart, BVC needs
    ``>= 2 r_s`` at the start, so the later agent of each overlapping pair is
    left out: 809 of 812 agents. No workspace bounds (the example has none).
    """
    points = _rvo2_sphere_points()
    keep: list[int] = []
    for k, p in enumerate(points):  # ring order, as the example adds them
        if not keep or np.min(np.linalg.norm(points[keep] - p, axis=1)) >= 3.0:
            keep.append(k)
    starts = points[keep]
    return Scenario3D(
        name="rvo2_sphere",
        starts=starts,
        goals=-starts,
        dt=0.125,
        safety_radius=1.5,
        max_speed=1.0,
        goal_tolerance=3.0,
        max_steps=max_steps,
    )


#: Built-in 3D scenarios by name.
BUILTINS_3D = {"sphere": sphere, "formation3d": formation, "layers": layers, "rvo2_sphere": rvo2_sphere}
