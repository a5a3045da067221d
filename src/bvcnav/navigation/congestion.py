"""Congestion-aware route assignment on a roadmap (a directional load field).

Shortest paths send every robot of a crowd through the same corridor: in
RVO2's ``Blocks`` all four groups cross the centre square and jam there. This
module assigns routes one robot at a time on the router's roadmap with edge
costs that grow with the robots already planned through the same place,
weighted by how much their headings conflict (a traffic-assignment scheme,
Wardrop 1952; sequential loading as in Ortuzar & Willumsen, *Modelling
Transport*, ch. 10).

Notation: ``h`` cell side of the load grid (m), ``n_c`` robots planned through
grid cell ``c`` (each counts the fraction ``l / h`` of its route length ``l``
inside ``c``), ``S_c`` the sum of their unit headings weighted the same way,
``u`` the heading of a candidate segment, ``L = h / (2 r_s)`` the lanes of a
cell (robot diameters across it).

Cost of a segment of length ``l`` crossing cells ``c`` (sampled every
``h / 2`` at most)::

    cost = l + beta / L * sum_c l_c * (kappa n_c + (1 - kappa) (n_c - u . S_c) / 2)

``(n_c - u . S_c) / 2`` is the sum of ``(1 - u . v_j) / 2`` over the planned
headings ``v_j`` in the cell: 0 for a robot going the same way, 1/2 crossing
at a right angle, 1 head-on. ``kappa`` also charges same-direction traffic
(spreads a stream over parallel corridors). Costs are directed, so the
shortest path of each robot is a Dijkstra search on the directed roadmap with
its start and goal added; each leg still lies in one convex region and
misses the obstacles (the roadmap's legs), so following is unchanged.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .length_quanta import first_leg_tiebreak, in_quanta, length_quantum

__all__ = ["LoadGrid", "sample_segments", "assign_routes", "router_options", "GRID_SNAP"]

#: A point within this fraction of a cell side of a load-grid line lies on it (rounding of scaled or
#: shifted coordinates moves such a point by ulps of its coordinates, far less).
GRID_SNAP = 1e-6


def sample_segments(a: np.ndarray, b: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Midpoints of equal pieces of each segment ``a -> b``, pieces at most ``spacing`` long.

    Parameters
    ----------
    a, b : (S, 2) arrays, m
    spacing : float, m

    Returns
    -------
    seg : (P,) int array
        Segment of each piece.
    points : (P, 2) array, m
        Piece midpoints.
    lengths : (P,) array, m
        Piece lengths (summing to each segment's length).
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    length = np.hypot(*(b - a).T)
    # a whole number of pieces (up to GRID_SNAP) is that many, whatever the rounding of a scaled scene
    k = np.maximum(1, np.ceil(length / spacing - GRID_SNAP)).astype(np.int64)
    seg = np.repeat(np.arange(len(a)), k)
    start = np.cumsum(k) - k
    j = np.arange(len(seg)) - start[seg]
    t = (j + 0.5) / k[seg]
    points = a[seg] + t[:, None] * (b - a)[seg]
    return seg, points, (length / k)[seg]


class LoadGrid:
    """Directional load of planned routes on a square grid.

    Parameters
    ----------
    lo, hi : (2,) arrays, m
        Corners of the box that holds every route (routes lie in the convex
        hull of the roadmap nodes, starts and goals).
    cell : float, m
        Cell side ``h``.

    Attributes
    ----------
    n : (C,) array
        Robots through each cell (route length inside / ``h``).
    s : (C, 2) array
        Their headings, weighted the same way.
    """

    def __init__(self, lo, hi, cell: float):
        self.cell = float(cell)
        self.lo = np.asarray(lo, dtype=float) - self.cell
        span = np.asarray(hi, dtype=float) + self.cell - self.lo
        self.shape = np.maximum(1, np.ceil(span / self.cell)).astype(np.int64)
        c = int(self.shape[0] * self.shape[1])
        self.n = np.zeros(c)
        self.s = np.zeros((c, 2))

    def cells(self, points: np.ndarray) -> np.ndarray:
        """(P,) int cell index of each point (clipped to the grid)."""
        q = (np.asarray(points, dtype=float) - self.lo) / self.cell
        # a point on a cell boundary (routes along a lattice of starts and goals) goes to the upper cell
        # whatever the rounding of its coordinates: the same cell in a scaled or shifted scene
        r = np.rint(q)
        ij = np.floor(np.where(np.abs(q - r) <= GRID_SNAP, r, q)).astype(np.int64)
        ij = np.clip(ij, 0, self.shape - 1)
        return ij[:, 0] * self.shape[1] + ij[:, 1]

    def add(self, a: np.ndarray, b: np.ndarray, sign: float = 1.0) -> None:
        """Add (``sign = -1``: remove) one robot driving the segments ``a -> b`` (S, 2)."""
        seg, pts, ln = sample_segments(a, b, self.cell / 2)
        if not len(seg):
            return
        d = np.asarray(b, dtype=float).reshape(-1, 2) - np.asarray(a, dtype=float).reshape(-1, 2)
        norm = np.hypot(*d.T)
        u = d / np.where(norm > 0, norm, 1.0)[:, None]
        c = self.cells(pts)
        w = sign * ln / self.cell
        np.add.at(self.n, c, w)
        np.add.at(self.s, c, w[:, None] * u[seg])


class _Sampled:
    """Pieces of a fixed set of segments, for fast repeated costing."""

    def __init__(self, a: np.ndarray, b: np.ndarray, grid: LoadGrid):
        self.n_seg = len(a)
        self.seg, pts, self.lengths = sample_segments(a, b, grid.cell / 2)
        self.cells = grid.cells(pts)
        d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
        norm = np.hypot(*d.T) if len(d) else np.zeros(0)
        self.u = d / np.where(norm > 0, norm, 1.0)[:, None]

    def costs(self, grid: LoadGrid, factor: float, kappa: float) -> tuple[np.ndarray, np.ndarray]:
        """Extra (congestion) cost of each segment forwards and backwards, m."""
        n = grid.n[self.cells]
        us = np.einsum("pj,pj->p", self.u[self.seg], grid.s[self.cells])
        fw = self.lengths * (kappa * n + (1 - kappa) * 0.5 * (n - us))
        bw = self.lengths * (kappa * n + (1 - kappa) * 0.5 * (n + us))
        return (
            factor * np.bincount(self.seg, fw, minlength=self.n_seg),
            factor * np.bincount(self.seg, bw, minlength=self.n_seg),
        )


def assign_routes(
    nodes: np.ndarray,
    weights: np.ndarray,
    legs,
    starts: np.ndarray,
    goals: np.ndarray,
    rows: np.ndarray,
    *,
    cell: float,
    lanes: float,
    congestion: float,
    same_direction: float,
    passes: int = 2,
    fixed=(),
    speeds: np.ndarray | None = None,
    others_time: float = 0.0,
) -> dict[int, list[int]]:
    """Node sequences of congestion-aware routes for robots ``rows`` (sequential, then re-planned).

    Parameters
    ----------
    nodes : (M, 2) array, m
        Roadmap nodes.
    weights : (M, M) array, m
        Leg lengths between nodes (``inf``: not joined).
    legs : tuple
        ``((w_sn, _), (w_ng, _), (direct, _))`` as built by the router for
        ``rows``: start -> node (K, M), node -> goal (M, K), start -> goal (K,), m.
    starts, goals : (K, 2) arrays, m
        Of robots ``rows`` (in the same order).
    rows : (K,) int array
        Robot indices (keys of the result).
    cell, lanes : float
        Grid cell side ``h`` (m) and lanes per cell ``L``.
    congestion, same_direction : float
        ``beta`` and ``kappa`` of the module docstring.
    passes : int
        Passes over the robots: the first loads them one by one; each further
        pass removes a robot's route, plans it again against everybody else's
        and adds it back.
    fixed : iterable of (S, 2), (S, 2) arrays
        Segments of routes that are not planned here (other robots), loaded first.
    speeds : (K,) array, m/s, optional
        With speeds, the robot whose route would be the slowest of all (free-flow time
        ``length / speed`` above every other robot's and above ``others_time``) and is a
        detour is re-planned with ``beta`` halved until it is not (``beta = 0``: its
        shortest route): a robot on a congestion detour must not set the makespan alone.
    others_time : float, s
        Longest free-flow time of the robots not planned here.

    Returns
    -------
    dict robot -> list of node indices (empty: the direct leg start -> goal)
    """
    (w_sn, _), (w_ng, _), (direct, _) = legs
    M, K = len(nodes), len(rows)
    pts = np.concatenate([nodes, starts, goals]).reshape(-1, 2)
    grid = LoadGrid(pts.min(axis=0), pts.max(axis=0), cell)
    for a, b in fixed:
        grid.add(a, b)
    ia, ib = np.nonzero(np.isfinite(weights) & np.triu(np.ones((M, M), dtype=bool), 1))
    edges = _Sampled(nodes[ia], nodes[ib], grid)
    # per robot: start -> nodes, nodes -> goal, start -> goal
    s_leg = [np.flatnonzero(np.isfinite(w_sn[k])) for k in range(K)]
    g_leg = [np.flatnonzero(np.isfinite(w_ng[:, k])) for k in range(K)]
    factor = congestion / max(lanes, 1e-12)
    quantum = length_quantum(cell)
    routes: dict[int, list[int]] = {}

    def segments(k: int, path: list[int]) -> tuple[np.ndarray, np.ndarray]:
        p = np.concatenate([starts[k][None], nodes[path].reshape(-1, 2), goals[k][None]])
        return p[:-1], p[1:]

    def plan(k: int, factor: float) -> list[int]:
        fw, bw = edges.costs(grid, factor, same_direction)
        js, jg = s_leg[k], g_leg[k]
        own = _Sampled(
            np.concatenate([np.repeat(starts[k][None], len(js), 0), nodes[jg], starts[k][None]]),
            np.concatenate([nodes[js], np.repeat(goals[k][None], len(jg), 0), goals[k][None]]),
            grid,
        )
        extra, _ = own.costs(grid, factor, same_direction)
        # the graph's edges, each once: roadmap legs both ways, start (node M) -> nodes, nodes -> goal
        # (node M + 1), start -> goal; built as a sparse matrix in canonical (sorted) form, as from
        # the dense matrix before (same Dijkstra), without the dense (M + 2)^2 matrix per plan
        direct_ok = bool(np.isfinite(direct[k]))
        row = np.concatenate([ia, ib, np.full(len(js), M), jg, [M] if direct_ok else []]).astype(np.int64)
        col = np.concatenate([ib, ia, js, np.full(len(jg), M + 1), [M + 1] if direct_ok else []]).astype(np.int64)
        data = np.concatenate([
            weights[ia, ib] + fw,
            weights[ia, ib] + bw,
            w_sn[k, js] + extra[: len(js)],
            w_ng[jg, k] + extra[len(js) : len(js) + len(jg)],
            [direct[k] + extra[-1]] if direct_ok else [],
        ])  # fmt: skip
        data = in_quanta(data, quantum)  # whole quanta: equal costs exactly equal at every scale (.length_quanta)
        data[2 * len(ia) : 2 * len(ia) + len(js)] += first_leg_tiebreak(w_sn[k, js], quantum)  # ties: nearest first
        data[data <= 0] = 1.0 if quantum > 0 else 1e-12  # zero-length legs must stay edges (a sparse graph
        # drops explicit zeros)
        graph = csr_matrix((data, (row, col)), shape=(M + 2, M + 2))
        graph.sum_duplicates()  # canonical: sorted column indices (no duplicates: each edge once)
        _, pred = dijkstra(graph, directed=True, indices=M, return_predecessors=True)
        path: list[int] = []
        j = int(pred[M + 1])
        while j != M and j >= 0:
            path.append(j)
            j = int(pred[j])
        return path[::-1]

    for sweep in range(max(1, passes)):
        for k in range(K):
            if sweep > 0:
                grid.add(*segments(k, routes[int(rows[k])]), sign=-1.0)
            routes[int(rows[k])] = plan(k, factor)
            grid.add(*segments(k, routes[int(rows[k])]))
    if speeds is not None and K:
        _bound_slowest(routes, rows, segments, plan, grid, factor, np.asarray(speeds, dtype=float), others_time)
    return routes


def _bound_slowest(routes, rows, segments, plan, grid, factor, speeds, others_time) -> None:
    """Re-plan the unique slowest robot with ``beta`` halved until it is not the slowest (in place)."""

    def time(k: int, path) -> float:
        a, b = segments(k, path)
        return float(np.hypot(*(b - a).T).sum()) / speeds[k]

    times = np.array([time(k, routes[int(r)]) for k, r in enumerate(rows)])
    k = int(np.argmax(times))
    rest = max(float(np.delete(times, k).max(initial=0.0)), float(others_time))
    if times[k] <= rest * (1 + 1e-9):
        return
    grid.add(*segments(k, routes[int(rows[k])]), sign=-1.0)
    best = routes[int(rows[k])]
    f = factor
    for _ in range(8):
        f = 0.5 * f if _ < 7 else 0.0
        path = plan(k, f)
        if time(k, path) < time(k, best):
            best = path
        if time(k, best) <= rest * (1 + 1e-9):
            break
    routes[int(rows[k])] = best
    grid.add(*segments(k, best))


def router_options(options, scenario) -> dict:
    """:class:`bvcnav.navigation.routing.Router` keywords from :class:`DeadlockOptions` (lengths in units of r_s)."""
    unit = scenario.safety_radius if scenario.safety_radius > 0 else scenario.max_speed * scenario.dt
    return dict(
        congestion=options.route_congestion,
        congestion_cell=options.route_cell_rs * unit,
        same_direction=options.route_same_direction,
        passes=options.route_passes,
        lane=options.route_lane_rs * unit,
        junction=options.junction_radius_rs * unit if options.junction_roundabout else 0.0,
        junction_routes=options.junction_min_routes,
    )
