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

__all__ = [
    "crowd_labels",
    "crowd_sizes",
    "fit_rings",
    "lane_counts",
    "lane_ranks",
    "ring_slowdowns",
    "ring_spacing",
    "ring_speed_fractions",
    "slow_rings",
    "via_offsets",
]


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


def crowd_sizes(
    starts: np.ndarray, goals: np.ndarray, speed: float, via_clearance: float, min_crowd: int
) -> np.ndarray:
    """(N,) crowd ``K_i = 2 pi b_i / c`` of each robot's via point without its cap (0: no via point).

    Parameters
    ----------
    starts, goals : (N, 2) array-like, m
    speed : float, m/s
    via_clearance : float, m
        ``c`` of :func:`bvcnav.navigation.flow.via_points`.
    min_crowd : int
    """
    from .flow import via_points

    s = np.asarray(starts, dtype=float).reshape(-1, 2)
    g = np.asarray(goals, dtype=float).reshape(-1, 2)
    b = via_offsets(s, g, via_points(s, g, speed, via_clearance, min_crowd, np.inf))
    return 2 * np.pi * np.maximum(b, 0.0) / via_clearance


def lane_counts(radius: np.ndarray, crowd: np.ndarray, spacing: float, max_lanes: int) -> np.ndarray:
    """(N,) fewest concentric lanes, ``spacing`` apart, whose rings hold each robot's crowd at ``spacing``.

    Lane ``l`` is the circle of radius ``rho_i - l spacing``; it holds ``2 pi (rho_i - l
    spacing) / spacing`` robots. The count is the smallest ``L <= max_lanes`` (and with
    every lane's radius at least ``spacing``) whose lanes together hold ``K_i``; else the
    most that fit.

    Parameters
    ----------
    radius : (N,) array-like, m
        Outer lane radius ``rho_i`` (the capped disc).
    crowd : (N,) array-like
        ``K_i`` (:func:`crowd_sizes`).
    spacing : float, m
        Ring spacing at full speed, also the distance between lanes (> 0).
    max_lanes : int

    Examples
    --------
    >>> lane_counts([7.7, 7.7, 1.0], [60, 100, 100], 0.66, 3).tolist()
    [1, 2, 1]
    """
    rho = np.asarray(radius, dtype=float).reshape(-1)
    k = np.asarray(crowd, dtype=float).reshape(-1)
    out = np.ones(len(rho), dtype=np.int64)
    held = 2 * np.pi * rho / spacing
    for lanes in range(2, int(max_lanes) + 1):
        inner = rho - (lanes - 1) * spacing
        grow = (held < k) & (inner >= spacing)
        out[grow] = lanes
        held = np.where(grow, held + 2 * np.pi * inner / spacing, held)
    return out


def crowd_labels(centres: np.ndarray, clearance: float) -> np.ndarray:
    """(N,) crowd label of each crowd point: points in the same or neighbouring grid squares of side ``clearance``.

    Squares sharing an edge or a corner are joined transitively, so two points within
    ``clearance`` of each other always share a label (coincident points, such as the
    centre of a symmetric ring, cost one square, not ``N^2`` pairs).

    Parameters
    ----------
    centres : (N, 2) array-like, m
    clearance : float, m (> 0)
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = np.asarray(centres, dtype=float).reshape(-1, 2)
    if len(m) == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.floor(m / float(clearance)).astype(np.int64)
    cells, cell_of = np.unique(keys, axis=0, return_inverse=True)
    index = {(int(x), int(y)): k for k, (x, y) in enumerate(cells)}
    rows, cols = [], []
    for k, (x, y) in enumerate(cells):  # once per occupied square at planning time
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                j = index.get((int(x) + dx, int(y) + dy))
                if j is not None:
                    rows.append(k)
                    cols.append(j)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(cells), len(cells)))
    _, label = connected_components(graph, directed=False)
    return label[np.asarray(cell_of).reshape(-1)]


def lane_ranks(starts: np.ndarray, centres: np.ndarray, rows: np.ndarray, lanes: np.ndarray, clearance: float):
    """(N,) lane of each robot ``rows``: crowds alternate lanes in the order of their starts round the crowd point.

    Robots of one crowd (:func:`crowd_labels` of their crowd points), sorted by the polar
    angle of their starts about the crowd's mean point, take lanes ``0, 1, .., L - 1, 0,
    ..`` with ``L`` the crowd's largest lane count (neighbours on a ring go to different
    lanes). Other robots: lane 0.

    Parameters
    ----------
    starts, centres : (N, 2) array-like, m
    rows : (N,) bool array
    lanes : (N,) int array
        Lane counts (:func:`lane_counts`).
    clearance : float, m

    Returns
    -------
    lane : (N,) int array
    count : (N,) int array
        The crowd's lane count of each robot (1 outside ``rows``).
    """
    s = np.asarray(starts, dtype=float).reshape(-1, 2)
    m = np.asarray(centres, dtype=float).reshape(-1, 2)
    idx = np.flatnonzero(rows)
    lane = np.zeros(len(s), dtype=np.int64)
    count = np.ones(len(s), dtype=np.int64)
    if len(idx) == 0:
        return lane, count
    label = crowd_labels(m[idx], clearance)
    for g in np.unique(label):  # once per crowd at planning time (a few crowds), not per step
        members = idx[label == g]
        rel = s[members] - m[members].mean(axis=0)
        order = members[np.argsort(np.arctan2(rel[:, 1], rel[:, 0]), kind="stable")]
        big = int(np.asarray(lanes)[members].max())
        lane[order] = np.arange(len(order)) % big
        count[members] = big
    return lane, count


def fit_rings(
    scenario: Scenario,
    goals: np.ndarray,
    via: np.ndarray,
    paths: RoundaboutPaths,
    active: np.ndarray,
    ring: float,
    via_clearance: float,
    min_crowd: int,
    max_slowdown: float,
    max_lanes: int,
    radius_scale: float,
    max_radius_fraction: float,
    exempt: np.ndarray | None = None,
) -> tuple[RoundaboutPaths, np.ndarray]:
    """Roundabout paths whose rings circulate: concentric lanes where one ring is too dense, else none.

    Robots whose one-lane ring (:func:`slow_rings`) would slow their trip by more than
    ``max_slowdown`` are spread over up to ``max_lanes`` concentric lanes one full-speed
    ring spacing ``2 r_bar + (ring - 2 r_s)`` apart (:func:`lane_counts`,
    :func:`lane_ranks`): lane ``l`` is the disc shrunk by ``l`` spacings, and each lane
    carries ``K_i / L`` robots. Those still too slow lose their paths.

    Parameters
    ----------
    scenario, goals, via, paths, active, ring, via_clearance, min_crowd, max_slowdown
        As for :func:`slow_rings`.
    max_lanes : int
        Most lanes of one roundabout (1: none added).
    radius_scale, max_radius_fraction : float
        The arguments ``paths`` were planned with (:func:`bvcnav.navigation.flow.roundabout_paths`).
    exempt : (N,) bool array, optional
        Robots never changed (packing members).

    Returns
    -------
    paths : RoundaboutPaths
        ``paths`` itself if no robot moved to an inner lane.
    slow : (N,) bool array
        Robots to take off their paths.
    """
    from .flow import roundabout_paths

    n = len(np.asarray(active))
    keep = np.zeros(n, dtype=bool) if exempt is None else np.asarray(exempt, dtype=bool)
    slow, crowd = _slow_rings(scenario, goals, via, paths, active, ring, via_clearance, min_crowd, max_slowdown)
    slow &= ~keep
    if not slow.any() or max_lanes <= 1:
        return paths, slow
    assert crowd is not None  # computed whenever a disc is capped
    step = scenario.max_speed * scenario.dt
    contact = ring_spacing(scenario.safety_radius, 0.0, step, radii=scenario.radii)  # 2 r_bar
    spacing = contact + (ring - 2 * scenario.safety_radius)  # full-speed ring spacing, and between lanes
    own = lane_counts(paths.radius, crowd, spacing, max_lanes)
    lane, count = lane_ranks(scenario.starts, paths.centre, slow, own, via_clearance)
    # a member whose own disc holds fewer lanes than its crowd's largest count keeps to its own
    # (else its lane radius rho_i - l spacing could be <= 0)
    lane = np.minimum(lane, own - 1)
    inner = slow & (lane > 0)
    if inner.any():
        s = np.asarray(scenario.starts, dtype=float)
        g = np.asarray(goals, dtype=float)
        reach = np.minimum(np.hypot(*(s - paths.centre).T), np.hypot(*(g - paths.centre).T))
        rho = paths.radius - lane * spacing
        b = via_offsets(s, g, via)
        scale = np.where(inner, rho / np.where(b > 0, b, 1.0), radius_scale)
        frac = np.where(inner, rho / np.where(reach > 0, reach, 1.0), max_radius_fraction)
        # per-robot scale and cap: roundabout_paths' radius min(scale b, fraction reach) is elementwise
        paths = roundabout_paths(s, g, via, radius_scale=scale, max_radius_fraction=frac)  # type: ignore[arg-type]
    # each lane carries K_i / L robots: the slowdown test again on the lane discs
    f = ring_speed_fractions(paths.radius, crowd / count, 2 * np.pi, contact, step)
    still = slow & (ring_slowdowns(paths.l1, paths.arc, paths.l2, f) > max_slowdown)
    return paths, still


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
    return _slow_rings(scenario, goals, via, paths, active, ring, via_clearance, min_crowd, max_slowdown)[0]


def _slow_rings(scenario, goals, via, paths, active, ring, via_clearance, min_crowd, max_slowdown):
    """:func:`slow_rings` and the uncapped crowds ``K_i`` (None when no disc is capped)."""
    starts = np.asarray(scenario.starts, dtype=float)
    g = np.asarray(goals, dtype=float)
    step = scenario.max_speed * scenario.dt
    b = via_offsets(starts, g, via)
    length = np.hypot(*(g - starts).T)
    capped = (paths.radius < (ring / via_clearance) * b * (1 - 1e-9)) | (b >= 0.5 * length * (1 - 1e-9))
    capped &= np.asarray(active, dtype=bool)
    if not capped.any():
        return capped, None
    crowd = crowd_sizes(starts, g, scenario.max_speed, via_clearance, min_crowd)
    contact = ring_spacing(scenario.safety_radius, 0.0, step, radii=scenario.radii)  # 2 r_bar
    f = ring_speed_fractions(paths.radius, crowd, 2 * np.pi, contact, step)  # d = 2 pi rho / K
    return capped & (ring_slowdowns(paths.l1, paths.arc, paths.l2, f) > max_slowdown), crowd
