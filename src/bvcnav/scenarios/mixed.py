"""Built-in mixed fleets: robots of several sizes and speeds.

``mixed``
    Two groups cross at right angles (west to east, south to north) through a
    shared square; robot ``i`` belongs to class ``i mod K`` of the given radii
    and speeds (default: 0.15 m at 1.5 m/s, 0.3 m at 1.0 m/s, 0.6 m at 0.5 m/s,
    a warehouse mix of small fast and large slow robots).
``mixed_circle``
    Guo & Zuo's antipodal circle with the classes cycling around the circle.
"""

from __future__ import annotations

import math

import numpy as np

from .builtin import _rng, circle
from .model import Scenario, ScenarioError, builtin_count, builtin_length, check_run_size

__all__ = ["mixed", "mixed_circle", "MIXED_BUILTINS"]

#: Default classes: radius (m) and top speed (m/s).
RADII = (0.15, 0.3, 0.6)
SPEEDS = (1.5, 1.0, 0.5)
#: Fraction of a start strip covered by robot discs.
DENSITY = 0.12


def _classes(n: int, radii, speeds) -> tuple[np.ndarray, np.ndarray]:
    r = np.array([builtin_length(x, f"radii[{k}]") for k, x in enumerate(radii)])
    v = np.array([builtin_length(x, f"speeds[{k}]") for k, x in enumerate(speeds)])
    if len(r) != len(v) or len(r) == 0:
        raise ScenarioError(f"speeds: expected one speed per radius class ({len(r)}), got {len(v)}")
    k = np.arange(n) % len(r)
    return r[k], v[k]


def _place(radii: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Centres in the box [lo, hi] with pairs >= 1.05 (r_i + r_j) apart, largest robots first."""
    pts = np.full((len(radii), 2), np.nan)
    for i in np.argsort(-radii, kind="stable"):  # (generator: runs once, a few hundred robots)
        for _ in range(2000):
            q = rng.uniform(lo, hi)
            ok = ~np.isfinite(pts[:, 0])
            d = np.hypot(*(pts[~ok] - q).T)
            if np.all(d >= 1.05 * (radii[~ok] + radii[i])):
                pts[i] = q
                break
        else:
            raise ScenarioError(f"n: could not place {len(radii)} robots at density {DENSITY}; use fewer robots")
    return pts


def mixed(
    n: int = 60,
    seed=0,
    *,
    radii=RADII,
    speeds=SPEEDS,
    weights=None,
    dt: float = 0.2,
    goal_tolerance: float = 0.05,
    max_steps: int = 3000,
) -> Scenario:
    """Two groups of a mixed fleet cross at right angles (seeded).

    Half the robots start in a strip west of the crossing and go to the
    mirrored strip east of it, the other half go south to north. Robot ``i``
    has radius ``radii[i % K]`` and speed ``speeds[i % K]``; each strip is
    sized so that robot discs cover ``DENSITY`` (12 %) of it. Goals mirror the
    starts, so they are as well separated.

    Parameters
    ----------
    n : int
    seed : int, Generator or None
    radii, speeds : sequences of K floats, m and m/s
    weights : sequence of K floats, optional
        Per-class weights (weighted cells); default none.

    Returns
    -------
    Scenario
        ``safety_radius`` is the smallest radius (the default for robots
        added later), ``max_speed`` the largest speed.
    """
    n = builtin_count(n, "n", minimum=2)
    check_run_size(n, max_steps)
    r, v = _classes(n, radii, speeds)
    rng = _rng(seed)
    west = np.arange(n) % 2 == 0
    area = math.pi * float((r**2).sum()) / 2 / DENSITY  # one strip
    depth = math.sqrt(area / 2.5)
    half = 1.25 * depth
    gap = half + 2 * float(r.max()) + 1.0  # strips of the two groups never overlap
    starts = np.empty((n, 2))
    goals = np.empty((n, 2))
    for group, axis in ((west, 0), (~west, 1)):
        lo = np.array([-gap - depth, -half])
        hi = np.array([-gap, half])
        pts = _place(r[group], lo, hi, rng)
        if axis == 1:  # south group: rotate the strip by 90 degrees
            pts = np.stack([pts[:, 1], pts[:, 0]], axis=1)
        starts[group] = pts
        mirrored = pts.copy()
        mirrored[:, axis] = -mirrored[:, axis]
        goals[group] = mirrored
    w = None
    if weights is not None:
        w_classes = np.array([builtin_length(x, f"weights[{k}]") for k, x in enumerate(weights)])
        if len(w_classes) != len(np.atleast_1d(radii)):
            raise ScenarioError(f"weights: expected one weight per radius class, got {len(w_classes)}")
        w = w_classes[np.arange(n) % len(w_classes)]
    return Scenario(
        name="mixed",
        starts=starts,
        goals=goals,
        dt=dt,
        safety_radius=float(r.min()),
        max_speed=float(v.max()),
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        radii=r,
        speeds=v,
        weights=w,
    )


def mixed_circle(
    n: int = 60,
    radius: float | None = None,
    perturbation: float = 0.1,
    seed=0,
    *,
    radii=RADII,
    speeds=SPEEDS,
    center_radius: float | None = 2.0,
    dt: float = 0.2,
    goal_tolerance: float = 0.05,
    max_steps: int = 5000,
) -> Scenario:
    """Guo & Zuo's antipodal circle with a mixed fleet (classes cycle around the circle).

    Parameters
    ----------
    n : int
    radius : float, m, optional
        Circle radius; default the smallest with neighbours ``>= 1.5 (r_i + r_j)
        + 2 perturbation`` apart, at least 20 m.
    perturbation, seed, center_radius
        As in :func:`bvcnav.scenarios.circle`.
    radii, speeds : sequences of K floats, m and m/s

    Returns
    -------
    Scenario
    """
    n = builtin_count(n, "n", minimum=2)
    r, v = _classes(n, radii, speeds)
    pair = float((r + np.roll(r, -1)).max())  # neighbours on the circle
    if radius is None:
        gap = 1.5 * pair + 2 * builtin_length(perturbation, "perturbation", nonneg=True)
        need = gap / (2 * math.sin(math.pi / n))
        radius = max(20.0, need)
    base = circle(
        n, radius, perturbation, seed, center_radius=center_radius, dt=dt, safety_radius=0.0, max_speed=float(v.max())
    )
    return base.replace(
        name="mixed_circle",
        safety_radius=float(r.min()),
        goal_tolerance=goal_tolerance,
        max_steps=max_steps,
        radii=r,
        speeds=v,
    )


#: Mixed-fleet generators by name (to join :data:`bvcnav.scenarios.BUILTINS`).
MIXED_BUILTINS = {"mixed": mixed, "mixed_circle": mixed_circle}
