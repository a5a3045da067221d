"""Metrics of a run: pure functions of arrays.

Definitions (keys of ``SimulationResult.metrics``):

``n_robots``
    N.
``success``
    True when every robot ended within ``goal_tolerance`` of its goal
    (robots removed from the run before they arrived,
    :meth:`bvcnav.Simulator.remove_robots`, are not counted).
``reached``, ``deadlocked``, ``timed_out``, ``removed``
    Robots per final status (``reached`` / ``deadlock`` / ``timeout`` /
    ``removed``: taken out of the run before arriving).
``steps``
    Simulation steps run (T); the run stops as soon as all robots are home.
``makespan_s``
    ``steps * dt`` when the run succeeded, else None.
``min_distance``
    Smallest centre-to-centre distance over all pairs and all T+1 recorded
    configurations, m. Safe runs have ``min_distance >= 2 * safety_radius``.
``min_normalised_distance``
    Smallest ``d_ij / (r_i + r_j)`` over all pairs and configurations
    (``min_distance / (2 r_s)`` for one radius); >= 1 in a safe run, inf
    when every radius is 0.
``collisions``
    Pair-steps closer than ``r_i + r_j - 1e-9`` m (``2 * safety_radius`` for
    one radius), over all T+1 configurations.
``workspace_violations``
    Robot-steps whose centre lies more than 1e-9 m outside the workspace.
``path_length_total``
    Sum over robots of the travelled polyline length, m.
``path_length_ratio``
    ``path_length_total`` / sum of straight-line start-goal distances (>= 1
    for successful runs; 1 is a straight line for everyone).
``mean_step_ms``
    Mean wall time of one step (cells + navigation + controller), ms.
``mean_sq_accel``, ``mean_sq_jerk``
    Mean over robots and steps of the squared norm of the finite-difference
    acceleration (m^2/s^4) and jerk (m^2/s^6) of the positions
    (:func:`bvcnav.smoothness.smoothness`).
``deadlock_events``
    Times a robot became flagged (stuck or without progress).
``robots_ever_stuck``
    Robots flagged at least once.
``solver_failures``, ``projections``
    Robot-steps where an optimiser failed and fell back to a safe step, or
    where a planned step was projected back into its cell.
``collision_rate``, ``pair_steps`` (runs with sensing)
    Pair-steps ``(i, j, t)`` whose pair was within sensing range at ``t``
    and closer than ``2 r_s - 1e-9`` at ``t + 1``, over all such pair-steps
    (:func:`collision_rate`); compare with the collision probability delta.
``collision_rate_near``, ``near_pair_steps``
    The same among pairs that could collide in that step (closer than
    ``2 (r_s + max_speed * dt)`` at ``t``): the rate a per-pair chance
    constraint bounds, without diluting it by far pairs.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .geometry.polygon import points_in_polygon
from .tolerances import COLLISION_TOL

__all__ = [
    "COLLISION_TOL",
    "Separation",
    "separation",
    "fleet_separation",
    "workspace_violations",
    "path_lengths",
    "run_metrics",
    "collision_rate",
]


@njit(cache=True)
def _min_edge_length(points, ptr, idx):
    """Shortest edge of a CSR neighbour graph, m."""
    best = np.inf
    for i in range(points.shape[0]):
        for e in range(ptr[i], ptr[i + 1]):
            j = idx[e]
            dx = points[j, 0] - points[i, 0]
            dy = points[j, 1] - points[i, 1]
            d = dx * dx + dy * dy
            if d < best:
                best = d
    return np.sqrt(best)


def separation(positions: np.ndarray, threshold: float, neighbour_ptr=None, neighbour_idx=None) -> tuple[float, int]:
    """Minimum pairwise distance and number of pairs closer than ``threshold``.

    Parameters
    ----------
    positions : (N, 2) array, m
    threshold : float, m
    neighbour_ptr, neighbour_idx : CSR arrays, optional
        A superset of the Delaunay graph of ``positions`` (as in
        :class:`bvcnav.Cells`). The nearest neighbour of every point is a
        Delaunay neighbour, so the minimum over these edges is exact; only when
        it falls below ``threshold`` is a k-d tree built to count all pairs.

    Returns
    -------
    min_distance : float, m (inf for one robot)
    n_close : int
    """
    n = len(positions)
    if n < 2:
        return float("inf"), 0
    if neighbour_ptr is not None:
        dmin = _min_edge_length(np.ascontiguousarray(positions, dtype=float), neighbour_ptr, neighbour_idx)
        if dmin >= threshold:
            return dmin, 0
        tree = cKDTree(positions, balanced_tree=False, compact_nodes=False)
    else:
        tree = cKDTree(positions, balanced_tree=False, compact_nodes=False)
        dd, _ = tree.query(positions, k=2)
        dmin = float(dd[:, 1].min())
        if dmin >= threshold:
            return dmin, 0
    pairs = tree.query_pairs(threshold, output_type="ndarray")
    return dmin, len(pairs)


class Separation(NamedTuple):
    """Separation of one configuration of a fleet with per-robot radii.

    Attributes
    ----------
    min_distance : float, m
        Smallest centre distance ``d_ij`` (inf for one robot).
    min_normalised : float
        Smallest ``d_ij / (r_i + r_j)`` (inf for one robot or all radii 0).
    collisions : int
        Pairs with ``d_ij < r_i + r_j - tol``.
    """

    min_distance: float
    min_normalised: float
    collisions: int


@njit(cache=True)
def _min_normalised_edge(points, radii, ptr, idx):
    best = np.inf
    for i in range(points.shape[0]):
        for e in range(ptr[i], ptr[i + 1]):
            j = idx[e]
            s = radii[i] + radii[j]
            if s > 0.0:
                d = np.sqrt((points[j, 0] - points[i, 0]) ** 2 + (points[j, 1] - points[i, 1]) ** 2)
                best = min(best, d / s)
    return best


def fleet_separation(
    positions: np.ndarray, radii, tol: float = COLLISION_TOL, neighbour_ptr=None, neighbour_idx=None
) -> Separation:
    """Minimum distance, minimum normalised distance and collisions for per-robot radii.

    Exact in O(N log N): the nearest neighbour of every robot is a Delaunay
    neighbour, so the minimum over the edges of a Delaunay superset (or of the
    nearest neighbours) gives ``d_min`` and an upper bound ``lam`` of the
    normalised minimum. A pair below ``max(lam, 1)`` has ``d_ij <
    max(lam, 1) (r_i + r_max)``: one ball query per robot finds every such pair,
    among them every collision.

    Parameters
    ----------
    positions : (N, 2) array, m
    radii : float or (N,) array, m
    tol : float, m
        Collision tolerance.
    neighbour_ptr, neighbour_idx : CSR arrays, optional
        A superset of the Delaunay graph (as in :class:`bvcnav.Cells`).

    Returns
    -------
    Separation
    """
    p = np.ascontiguousarray(positions, dtype=float)
    n = len(p)
    r = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    if n < 2:
        return Separation(float("inf"), float("inf"), 0)
    r_max = float(r.max())
    if r_max == float(r.min()):  # one radius: the classic check
        d, c = separation(p, 2 * r_max - tol, neighbour_ptr, neighbour_idx)
        return Separation(d, d / (2 * r_max) if r_max > 0 else float("inf"), c)
    r = np.ascontiguousarray(r)
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    if neighbour_ptr is not None:
        dmin = float(_min_edge_length(p, neighbour_ptr, neighbour_idx))
        lam = float(_min_normalised_edge(p, r, neighbour_ptr, neighbour_idx))
    else:
        dd, jj = tree.query(p, k=2)
        other = np.where(jj[:, 1] == np.arange(n), jj[:, 0], jj[:, 1])
        dmin = float(dd[:, 1].min())
        s = r + r[other]
        lam = float(np.min(np.where(s > 0, dd[:, 1] / np.where(s > 0, s, 1.0), np.inf)))
    reach = max(lam, 1.0) * (r + r_max) * (1 + 1e-12) + tol
    found = tree.query_ball_point(p, reach, return_sorted=False)
    lens = np.fromiter((len(f) for f in found), dtype=np.int64, count=n)
    j = np.fromiter((k for f in found for k in f), dtype=np.int64, count=int(lens.sum()))
    i = np.repeat(np.arange(n), lens)
    keep = i < j
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return Separation(dmin, lam, 0)
    d = np.hypot(*(p[j] - p[i]).T)
    s = r[i] + r[j]
    pos = s > 0
    if pos.any():
        lam = min(lam, float((d[pos] / s[pos]).min()))
    return Separation(dmin, lam, int((d < s - tol).sum()))


def workspace_violations(positions: np.ndarray, workspace: np.ndarray | None, tol: float = COLLISION_TOL) -> int:
    """Robots whose centre lies outside the convex workspace by more than ``tol``."""
    if workspace is None:
        return 0
    return int((~points_in_polygon(positions, workspace, tol)).sum())


def path_lengths(trajectory: np.ndarray) -> np.ndarray:
    """(N,) travelled length of each robot, m, for a ``(T+1, N, 2)`` trajectory.

    NaN rows (a robot absent from a step: it joined later or left) add nothing.
    """
    if len(trajectory) < 2:
        return np.zeros(trajectory.shape[1])
    return np.nansum(np.linalg.norm(np.diff(trajectory, axis=0), axis=2), axis=0)


def run_metrics(
    scenario,
    positions: np.ndarray,
    status: np.ndarray,
    *,
    min_distance: float,
    collisions: int,
    min_normalised_distance: float | None = None,
    workspace_violations: int,
    step_times: np.ndarray,
    navigation: dict,
    solver_failures: int,
    projections: int,
    steps: int | None = None,
    lengths: np.ndarray | None = None,
    smoothness: dict | None = None,
) -> dict:
    """The metrics dict of a run (definitions in the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Starts and goals of every robot that took part.
    positions : (M, N, 2) array, m
        NaN where a robot was absent; every configuration (M = T+1) unless
        ``steps``, ``path_lengths`` and ``smoothness`` are given.
    status : (N,) str array
        ``reached`` / ``deadlock`` / ``timeout`` / ``removed``.
    min_distance, collisions, workspace_violations
        Measured during the run (every configuration).
    min_normalised_distance : float, optional
        Measured during the run; default ``min_distance / (2 safety_radius)``.
    step_times : (T,) array, s
    navigation : dict
        ``deadlock_events``, ``robots_ever_stuck`` (:meth:`Navigator.metrics`).
    solver_failures, projections : int
    steps : int, optional
        Steps run, T; default ``len(positions) - 1``.
    lengths : (N,) array, m, optional
        Travelled length of each robot over every step (measured during a
        run whose ``positions`` keep only some steps); default from ``positions``.
    smoothness : dict, optional
        ``mean_sq_accel`` and ``mean_sq_jerk`` over every step, likewise.
    """
    from .smoothness import smoothness as smoothness_of  # numpy only; kept here to read the metric list in one place

    if steps is None:
        steps = len(positions) - 1
    lengths = path_lengths(positions) if lengths is None else np.asarray(lengths, dtype=float)
    straight = float(np.linalg.norm(scenario.goals - scenario.starts, axis=1).sum())
    reached = status == "reached"
    removed = status == "removed"
    success = bool((reached | removed).all() and reached.any())
    return {
        "n_robots": len(status),
        "success": success,
        "reached": int(reached.sum()),
        "deadlocked": int((status == "deadlock").sum()),
        "timed_out": int((status == "timeout").sum()),
        "removed": int(removed.sum()),
        "steps": steps,
        "makespan_s": steps * scenario.dt if success else None,
        "min_distance": float(min_distance),
        "min_normalised_distance": float(min_normalised_distance)
        if min_normalised_distance is not None
        else (min_distance / (2 * scenario.safety_radius) if scenario.safety_radius > 0 else float("inf")),
        "collisions": int(collisions),
        "workspace_violations": int(workspace_violations),
        "path_length_total": float(lengths.sum()),
        "path_length_ratio": float(lengths.sum() / straight) if straight > 0 else 1.0,
        "mean_step_ms": float(np.mean(step_times) * 1e3) if len(step_times) else 0.0,
        **(smoothness_of(positions, scenario.dt) if smoothness is None else smoothness),
        **navigation,
        "solver_failures": int(solver_failures),
        "projections": int(projections),
    }


def _pairs_within(p: np.ndarray, radius: float) -> np.ndarray:
    """(P, 2) int pairs ``i < j`` of ``p`` at most ``radius`` apart (every pair for inf)."""
    n = len(p)
    if np.isinf(radius):
        return np.stack(np.triu_indices(n, 1), axis=1)
    return cKDTree(p).query_pairs(radius, output_type="ndarray")


def collision_rate(positions, safety_radius: float, sensing_range: float = np.inf, near: float | None = None) -> dict:
    """Collisions per pair-step among pairs within ``sensing_range`` (module docstring).

    Parameters
    ----------
    positions : (T+1, N, 2) array_like, m
        True positions; NaN rows (absent robots) are skipped.
    safety_radius : float, m
        A pair closer than ``2 r_s - 1e-9`` collides.
    sensing_range : float, m
        Pairs farther apart at the start of a step are not counted.
    near : float, m, optional
        Also count among pairs closer than this at the start of a step
        (``2 (r_s + max_speed * dt)``: the pairs that can collide).

    Returns
    -------
    dict with ``collision_rate``, ``pair_steps``, ``collision_pair_steps``
    and, with ``near``, ``collision_rate_near``, ``near_pair_steps``,
    ``near_collision_pair_steps``.
    """
    traj = np.asarray(positions, dtype=float)
    threshold = 2.0 * float(safety_radius) - COLLISION_TOL
    counts = {"pair": 0, "hit": 0, "near": 0, "near_hit": 0}
    for t in range(len(traj) - 1):
        ok = np.flatnonzero(np.isfinite(traj[t]).all(axis=1) & np.isfinite(traj[t + 1]).all(axis=1))
        if len(ok) < 2:
            continue
        p0, p1 = traj[t, ok], traj[t + 1, ok]
        pairs = _pairs_within(p0, sensing_range)
        counts["pair"] += len(pairs)
        hits = cKDTree(p1).query_pairs(threshold, output_type="ndarray") if threshold > 0 else np.zeros((0, 2), int)
        if len(hits) == 0 and near is None:
            continue
        seen = np.linalg.norm(p0[hits[:, 0]] - p0[hits[:, 1]], axis=1) <= sensing_range
        counts["hit"] += int(seen.sum())
        if near is not None:
            counts["near"] += len(_pairs_within(p0, min(near, sensing_range)))
            d0 = np.linalg.norm(p0[hits[:, 0]] - p0[hits[:, 1]], axis=1)
            counts["near_hit"] += int((seen & (d0 <= near)).sum())
    out = {
        "collision_rate": counts["hit"] / counts["pair"] if counts["pair"] else 0.0,
        "pair_steps": counts["pair"],
        "collision_pair_steps": counts["hit"],
    }
    if near is not None:
        out |= {
            "collision_rate_near": counts["near_hit"] / counts["near"] if counts["near"] else 0.0,
            "near_pair_steps": counts["near"],
            "near_collision_pair_steps": counts["near_hit"],
        }
    return out
