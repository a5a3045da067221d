"""The open carrot's and head-on rules' pair searches as they were (SciPy k-d trees, array code).

References for tests/test_contact_kernels.py.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from bvcnav.navigation.flow import first_conflict_times
from bvcnav.validation import as_points


def straight_conflict_free_reference(
    positions, steps, velocities, clearance: float, horizon: float, rows=None, parked=None, parked_horizon: float = 0.0
) -> np.ndarray:
    """Whether each robot's straight motion meets no other robot within ``horizon`` steps.

    Parameters
    ----------
    positions : (N, 2) array-like, m
    steps : (N, 2) array-like, m per step
        The robot's own next step ``s_i``.
    velocities : (N, 2) array-like, m per step
        Every robot's last step ``w_j`` (neighbours are predicted to move on at it).
    clearance : float, m
        Centre distance below which two robots conflict.
    horizon : float, steps
    rows : (N,) bool array-like, optional
        Only these robots are tested (default: all).
    parked : (N,) bool array-like, optional
        Robots parked at their goals: conflicts with them are looked for over
        ``max(horizon, parked_horizon)`` steps (default: none parked).
    parked_horizon : float, steps
        (A second neighbour search, tested robots against parked ones, so the long horizon does not
        widen the search among moving robots.)

    Returns
    -------
    (M,) bool new array for the M robots tested; True when ``|p_j - p_i + t (w_j - s_i)| >=
    clearance`` for every ``t in [0, horizon]`` and every other robot ``j`` (already closer: only
    if the two are closing, :func:`bvcnav.navigation.flow.first_conflict_times`).
    """
    p = as_points(positions, "positions")
    s = as_points(steps, "steps", len(p))
    w = as_points(velocities, "velocities", len(p))
    n = len(p)
    test = np.ones(n, dtype=bool) if rows is None else np.asarray(rows, dtype=bool).reshape(-1)
    if n < 2 or not test.any():
        return np.ones(int(test.sum()), dtype=bool)
    still = np.zeros(n, dtype=bool) if parked is None else np.asarray(parked, dtype=bool).reshape(-1)
    c, h = float(clearance), float(horizon)
    step_max = float(np.hypot(s[:, 0], s[:, 1])[test].max())
    # only pairs that can come within the clearance in the horizon: |d| < c + H (|s_i| + |w_j|)
    speed = step_max + float(np.hypot(w[:, 0], w[:, 1]).max())
    pairs = cKDTree(p, balanced_tree=False, compact_nodes=False).query_pairs(c + h * speed, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])  # each pair in both orders: robot i, neighbour j
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    keep = test[i]
    i, j = i[keep], j[keep]
    conflict = np.zeros(n, dtype=bool)
    conflict[i[np.isfinite(first_conflict_times(p[j] - p[i], w[j] - s[i], c, h))]] = True
    far = float(parked_horizon)
    if far > h and still.any():  # parked neighbours over the longer horizon: tested robots x parked ones
        rows_i, rows_j = np.flatnonzero(test & ~conflict), np.flatnonzero(still)
        if len(rows_i):
            # |p_j + t w_j - p_i - t s_i| < c for some t in [0, T] puts p_j within c + T/2 |s_i| + T |w_j|
            # of the midpoint p_i + T/2 s_i of the robot's straight path
            mid = p[rows_i] + (0.5 * far) * s[rows_i]
            reach = c + 0.5 * far * step_max + far * float(np.hypot(w[rows_j, 0], w[rows_j, 1]).max())
            near = cKDTree(mid, balanced_tree=False, compact_nodes=False).sparse_distance_matrix(
                cKDTree(p[rows_j], balanced_tree=False, compact_nodes=False), reach, output_type="ndarray"
            )
            i, j = rows_i[near["i"]], rows_j[near["j"]]
            keep = i != j
            i, j = i[keep], j[keep]
            conflict[i[np.isfinite(first_conflict_times(p[j] - p[i], w[j] - s[i], c, far))]] = True
    return ~conflict[test]


def head_on_state_reference(
    positions,
    nominal,
    stall_count,
    detour_left,
    idle,
    *,
    contact: float,
    min_stall: int,
    radii=None,
    toward: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Head-on stalled pairs and robots whose way ahead is open (module docstring).

    Parameters
    ----------
    positions, nominal : (N, 2) array-likes, m
        Positions and nominal targets.
    stall_count : (N,) int array-like
        Consecutive stalled steps of each robot.
    detour_left : (N,) int array-like
        Steps left of each robot's detour (robots detouring are never flagged again).
    idle : (N,) bool array-like
        Robots home or waiting on purpose (never flagged).
    contact : float, m
        Contact distance ``2 r_s + gap`` of a uniform fleet.
    min_stall : int
        ``k``: stalled steps of both robots before the pair is flagged.
    radii : (N,) array-like, m, optional
        Robot radii of a mixed fleet: the contact distance of a pair is ``contact - 2 r_s + r_i + r_j``
        with ``r_s = min(radii)``.
    toward : float
        ``c``: the cosine above which a robot presses on the other.

    Returns
    -------
    early : (N,) bool array
        Robots of a head-on stalled pair.
    free : (N,) bool array
        Robots pressing on no robot in contact.
    """
    p = np.asarray(positions, dtype=float)
    m = len(p)
    early = np.zeros(m, dtype=bool)
    free = np.ones(m, dtype=bool)
    if m < 2:
        return early, free
    r = None if radii is None else np.asarray(radii, dtype=float)
    extra = 0.0 if r is None else 2 * float(r.max() - r.min())
    pairs = cKDTree(p).query_pairs(contact + extra, output_type="ndarray")
    if not len(pairs):
        return early, free
    i, j = pairs[:, 0], pairs[:, 1]
    d = p[j] - p[i]
    dist = np.hypot(d[:, 0], d[:, 1])
    if r is not None:
        near = dist < contact + r[i] + r[j] - 2 * r.min()
        i, j, d, dist = i[near], j[near], d[near], dist[near]
    rel = np.asarray(nominal, dtype=float) - p
    length = np.hypot(rel[:, 0], rel[:, 1])
    u = rel / np.maximum(length, 1e-300)[:, None]
    nn = d / np.maximum(dist, 1e-300)[:, None]
    press_i = (np.einsum("ij,ij->i", u[i], nn) > toward) & (length[i] > 0) & (dist > 0)
    press_j = (np.einsum("ij,ij->i", u[j], -nn) > toward) & (length[j] > 0) & (dist > 0)
    free[i[press_i]] = False
    free[j[press_j]] = False
    stalled = (np.asarray(stall_count) >= min_stall) & ~np.asarray(idle, dtype=bool)
    stalled &= np.asarray(detour_left) == 0
    opposed = np.einsum("ij,ij->i", u[i], u[j]) < 0
    hit = press_i & press_j & opposed & stalled[i] & stalled[j]
    early[i[hit]] = True
    early[j[hit]] = True
    return early, free


def open_carrot_targets_reference(
    positions,
    targets,
    rows,
    velocities,
    reach: float,
    clearance: float,
    horizon: float,
    step: float,
    parked=None,
    parked_horizon: float = 0.0,
) -> np.ndarray:
    """``targets`` of the robots ``rows`` whose straight motion is free pulled to at most ``reach`` ahead.

    Parameters
    ----------
    positions, targets : (N, 2) array-likes, m
    rows : (N,) bool array-like
        Robots heading for their (possibly offset) nominal target (no detour, waypoint or parking).
    velocities : (N, 2) array-like, m per step
        Last step of every robot.
    reach : float, m
        Carrot length ``k v dt`` (> 0).
    clearance : float, m
        Conflict distance ``2 r_s + g v dt``.
    horizon : float, steps
        Look-ahead ``H`` of the conflict test.
    step : float, m
        One step ``v dt``.
    parked : (N,) bool array-like, optional
        Robots parked at their goals (looked for over ``parked_horizon`` steps).
    parked_horizon : float, steps

    Returns
    -------
    (N, 2) new array, m
    """
    p = as_points(positions, "positions")
    t = np.array(as_points(targets, "targets", len(p)), dtype=float)
    sel = np.asarray(rows, dtype=bool).reshape(-1)
    if len(sel) != len(p):
        raise ValueError(f"rows: expected {len(p)} flags, got {len(sel)}")
    rel = t - p
    dist = np.hypot(rel[:, 0], rel[:, 1])
    cand = sel & (dist > reach)
    if not cand.any():
        return t
    s = rel * (np.minimum(dist, step) / np.where(dist > 0, dist, 1.0))[:, None]
    pull = cand.copy()
    pull[cand] = straight_conflict_free_reference(
        p, s, velocities, clearance, horizon, rows=cand, parked=parked, parked_horizon=parked_horizon
    )
    t[pull] = p[pull] + rel[pull] * (reach / dist[pull])[:, None]
    return t
