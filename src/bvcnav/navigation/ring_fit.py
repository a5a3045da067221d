"""Roundabout rings that fit: spacing in the fleet's own radii, and a speed test of the capped disc.

A roundabout (:func:`bvcnav.navigation.flow.roundabout_paths`) sends the
``K`` robots of a predicted crowd round a disc of radius ``rho`` on which they
pass side by side. Robots following one another at centre distance ``d``
inside their buffered Voronoi cells advance at most ``(d - r_i - r_j) / 2``
per step (the cell edge between them is the bisector moved ``(r_i + r_j) /
2`` towards each; Zhou et al. 2017, eq. 3, with the radii of unequal discs),
so a ring moving at full speed ``s`` (m per step) needs

    ``d >= r_i + r_j + 2 s``,   circumference ``2 pi rho >= K (2 r_bar + g s)``

with ``g = 2`` gap steps and ``r_bar`` the mean radius of the ring's robots
(the sum of the pair contacts ``r_i + r_{i+1}`` round a ring is ``2 K
r_bar``). Two corrections to the uniform ring ``K (2 r_s + g s)``:

Mixed radii
    ``r_s`` is the *smallest* radius of a mixed fleet: a ring spaced in it is
    ``2 (r_bar - r_s) K`` too short, and its robots circulate in contact.
    :func:`ring_spacing` uses the fleet's mean radius instead (the same value
    in a uniform fleet).

A capped disc
    ``rho`` is capped at a fraction of the distance from the crowd point to
    the start and the goal (the ring must not reach past the starts). When
    the cap binds, the ring is denser than the spacing above, and a ring of
    spacing ``d`` circulates at ``f = (d - 2 r_bar) / (2 s)`` of full speed,
    for the whole arc. Menge's circle of 100 robots of radius 0.15-0.25 m,
    0.54 m apart on its 8.56 m circle, needs ``rho`` = 10.5 m; the cap leaves
    7.7 m, ``d`` = 0.48 m and ``f`` = 0.3: the robots went round at 0.45 of
    their speed for 40 s. :func:`ring_speed_fractions` bounds ``f`` from
    above for each path, and robots whose bound is below a threshold keep
    their via point instead (the right offset and the deadlock rules resolve
    the crowd at full speed where there is room).

Only targets change: every robot still moves inside its buffered Voronoi
cell (Zhou et al. 2017, Theorem 1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..scenarios.model import Scenario
    from .flow import RoundaboutPaths

__all__ = ["ring_slowdowns", "ring_spacing", "ring_speed_fractions", "slow_rings", "via_offsets"]


def ring_spacing(safety_radius: float, gap_steps: float, step: float, radii: np.ndarray | None = None) -> float:
    """Centre spacing of a roundabout ring moving at full speed, m.

    Parameters
    ----------
    safety_radius : float, m
        ``r_s`` of a uniform fleet.
    gap_steps : float, units of ``step``
        Gap kept beyond contact (``roundabout_gap_steps``).
    step : float, m
        One step ``max_speed * dt``.
    radii : (N,) array-like, m, optional
        Radius of each robot of a mixed fleet (None: all ``r_s``).

    Returns
    -------
    float
        ``2 r_bar + gap_steps * step``, ``r_bar`` the mean radius (``r_s`` without ``radii``).

    Examples
    --------
    >>> round(ring_spacing(0.2, 2.0, 0.1), 12)
    0.6
    >>> round(ring_spacing(0.1, 2.0, 0.1, radii=[0.1, 0.3]), 12)
    0.6
    """
    r_bar = float(safety_radius)
    if radii is not None:
        r = np.asarray(radii, dtype=float).reshape(-1)
        r_bar = float(r.mean()) if r.size else r_bar
    return 2.0 * r_bar + float(gap_steps) * float(step)


def via_offsets(starts: np.ndarray, goals: np.ndarray, via: np.ndarray) -> np.ndarray:
    """(N,) right offset ``b_i`` of each via point from the line start -> goal, m (0 for NaN rows).

    Parameters
    ----------
    starts, goals, via : (N, 2) array-like, m
    """
    s = np.asarray(starts, dtype=float).reshape(-1, 2)
    rel = np.asarray(goals, dtype=float).reshape(-1, 2) - s
    length = np.hypot(rel[:, 0], rel[:, 1])
    u = rel / np.where(length > 0, length, 1.0)[:, None]
    w = np.asarray(via, dtype=float).reshape(-1, 2) - s
    b = w[:, 0] * u[:, 1] - w[:, 1] * u[:, 0]  # w . right(u), right(u) = (u_y, -u_x)
    return np.where(np.isfinite(b), b, 0.0)


def ring_speed_fractions(
    radius: np.ndarray,
    offset: np.ndarray,
    via_clearance: float,
    contact: float,
    step: float,
) -> np.ndarray:
    """Upper bound of the speed fraction at which each robot's roundabout ring can circulate.

    The via point's right offset ``b_i = K_i c / (2 pi)`` names the crowd
    ``K_i`` (:func:`bvcnav.navigation.flow.via_points`; ``b_i`` may itself be
    capped, so ``K_i >= 2 pi b_i / c``). On the disc of radius ``rho_i`` the
    ``K_i`` robots are at most ``d_i = 2 pi rho_i / K_i <= rho_i c / b_i``
    apart, and move at most ``(d_i - contact) / 2`` per step.

    Parameters
    ----------
    radius : (N,) array-like, m
        Disc radius ``rho_i`` of each path (after its cap).
    offset : (N,) array-like, m
        Right offset ``b_i`` of each robot's via point (<= 0: no crowd).
    via_clearance : float, m
        ``c`` of :func:`~bvcnav.navigation.flow.via_points`.
    contact : float, m
        Mean centre distance of two robots of the ring in contact, ``2 r_bar``.
    step : float, m
        One step ``max_speed * dt`` (> 0).

    Returns
    -------
    (N,) array
        ``min(1, (rho_i c / b_i - contact) / (2 step))``, at least 0; 1 where ``b_i <= 0``.

    Examples
    --------
    >>> ring_speed_fractions([3.0], [3.0], 0.6, 0.4, 0.1).round(6).tolist()
    [1.0]
    >>> ring_speed_fractions([2.4], [3.0], 0.6, 0.4, 0.1).round(6).tolist()
    [0.4]
    """
    rho = np.asarray(radius, dtype=float).reshape(-1)
    b = np.asarray(offset, dtype=float).reshape(-1)
    crowded = b > 0
    d = np.where(crowded, rho * float(via_clearance) / np.where(crowded, b, 1.0), np.inf)
    f = (d - float(contact)) / (2.0 * float(step))
    return np.clip(f, 0.0, 1.0)


def ring_slowdowns(l1: np.ndarray, arc: np.ndarray, l2: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """(N,) extra time of each roundabout path whose arc is driven at ``fraction`` of full speed.

    ``(l1 + l2 + arc / f) / (l1 + arc + l2) - 1``: the share by which the slow
    ring lengthens the trip over the path at full speed (``inf`` where
    ``f = 0`` on an arc, 0 for empty paths).

    Parameters
    ----------
    l1, arc, l2 : (N,) array-like, m
        Lengths of the tangent, the arc and the second tangent (:class:`~bvcnav.navigation.flow.RoundaboutPaths`).
    fraction : (N,) array-like
        Speed fraction ``f`` on the arc (:func:`ring_speed_fractions`).

    Examples
    --------
    >>> ring_slowdowns([1.0], [2.0], [1.0], [0.5]).tolist()
    [0.5]
    """
    a = np.asarray(arc, dtype=float).reshape(-1)
    ends = np.asarray(l1, dtype=float).reshape(-1) + np.asarray(l2, dtype=float).reshape(-1)
    f = np.asarray(fraction, dtype=float).reshape(-1)
    total = ends + a
    with np.errstate(divide="ignore", invalid="ignore"):
        slow = np.where(a > 0, a / f, 0.0)
        out = np.where(total > 0, (ends + slow) / total - 1.0, 0.0)
    return out


def slow_rings(
    scenario: Scenario,
    goals: np.ndarray,
    via: np.ndarray,
    paths: RoundaboutPaths,
    active: np.ndarray,
    ring: float,
    via_clearance: float,
    min_crowd: int,
    max_slowdown: float,
) -> np.ndarray:
    """(N,) robots whose roundabout ring, on its capped disc, lengthens their trip by more than ``max_slowdown``.

    Only robots whose disc is capped (its radius below ``ring / via_clearance
    * b_i``, or the via offset ``b_i`` at its own cap of half the travel) are
    tested; their crowd ``K_i`` comes from the via points recomputed without
    the cap (:func:`bvcnav.navigation.flow.via_points`), the ring's contact
    from the fleet's mean radius.

    Parameters
    ----------
    scenario : Scenario
        Starts, radii, ``max_speed``, ``dt``, ``safety_radius``.
    goals : (N, 2) array, m
        The targets the via points were planned for.
    via : (N, 2) array, m
        The via points (NaN rows: none).
    paths : RoundaboutPaths
    active : (N,) bool array
        Robots following their paths.
    ring : float, m
        The ring spacing the paths were planned with (:func:`ring_spacing`).
    via_clearance : float, m
    min_crowd : int
    max_slowdown : float
        Largest allowed :func:`ring_slowdowns`.

    Returns
    -------
    (N,) bool array
    """
    from .flow import via_points

    starts = np.asarray(scenario.starts, dtype=float)
    g = np.asarray(goals, dtype=float)
    step = scenario.max_speed * scenario.dt
    b = via_offsets(starts, g, via)
    length = np.hypot(*(g - starts).T)
    capped = (paths.radius < (ring / via_clearance) * b * (1 - 1e-9)) | (b >= 0.5 * length * (1 - 1e-9))
    capped &= np.asarray(active, dtype=bool)
    if not capped.any():
        return capped
    b = via_offsets(starts, g, via_points(starts, g, scenario.max_speed, via_clearance, min_crowd, np.inf))
    contact = ring_spacing(scenario.safety_radius, 0.0, step, radii=scenario.radii)  # 2 r_bar
    f = ring_speed_fractions(paths.radius, b, via_clearance, contact, step)
    return capped & (ring_slowdowns(paths.l1, paths.arc, paths.l2, f) > max_slowdown)
