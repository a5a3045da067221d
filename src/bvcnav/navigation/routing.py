"""Global routes through a union of convex regions around convex obstacles.

The local layer (:mod:`bvcnav.workspace`, buffered Voronoi cells) keeps robots
safe but is greedy: a robot whose goal lies in another arm of a cross, or
behind an obstacle, would press against a wall. The router gives each robot a
polyline of waypoints whose every leg lies in *one* convex region and misses
every obstacle, and tells the simulator which region is the robot's base
polygon.

Roadmap
-------
Nodes: the robots' starts and goals; one *portal* per pair of overlapping
regions, the centroid of the overlap of the two eroded regions
``R_a' ∩ R_b'`` (the region adjacency graph has an edge where this overlap
has positive area); and the corners of every obstacle offset outwards by
``margin + clearance`` (mitered, the miter capped at ``sqrt 2`` times the
offset) that lie in the free space. Two nodes are
joined when some eroded region holds both (so the segment stays in that
convex region) and the segment misses every obstacle offset by
``margin + clearance / 2`` (a visibility graph). Edge weight: length. Each
robot follows a shortest path (Dijkstra, :func:`scipy.sparse.csgraph.dijkstra`)
from its start to its goal; a leg remembers the region that holds it.

Following
---------
Robot ``i`` on leg ``k`` aims at waypoint ``w_k`` and uses region ``r_k`` as
its base polygon. It moves on to leg ``k + 1`` when it lies inside
``r_{k+1}`` (for a portal: it is inside the overlap) and either is within
``reach`` of ``w_k`` or sees ``w_{k+1}`` (the segment misses the obstacles
grown by ``margin``). Switching keeps the robot inside its new base polygon,
so safety (module :mod:`bvcnav.workspace`) holds across the switch.
"""

from __future__ import annotations

import hashlib
import weakref

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..geometry.convex import capped_offset_halfplanes, intersect_convex, offset_polygon, segments_clear
from ..tolerances import INSIDE_TOL
from ..validation import check_nonnegative, check_number
from ..workspace import Workspace, workspace_of
from .length_quanta import first_leg_tiebreak, in_quanta, length_quantum

__all__ = ["Router", "Roadmap", "NoRouteError", "build_roadmap", "region_graph", "segments_clear_of_discs"]


class NoRouteError(ValueError):
    """No route from a robot's start to its goal; ``robot`` is its index."""

    def __init__(self, robot: int):
        self.robot = int(robot)
        super().__init__(
            f"robots[{robot}]: no route from start to goal in the workspace (is the free space connected?)"
        )


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a -> b`` (broadcast over leading axes), m."""
    d = b - a
    ll = np.einsum("...j,...j->...", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ll > 0, np.einsum("...j,...j->...", p - a, d) / ll, 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[..., None] * d
    return np.linalg.norm(p - q, axis=-1)


def segments_clear_of_discs(a: np.ndarray, b: np.ndarray, ws: Workspace, tol: float = INSIDE_TOL) -> np.ndarray:
    """Whether each segment ``a -> b`` keeps at least ``ws.margin`` from every obstacle.

    The exact test for the disc-grown obstacles ``O^m`` (no miter, no
    clearance): the segment must not cross an obstacle, and its distance to
    every obstacle edge must be at least ``margin - tol``. This is the test
    for legs that start or end where a robot actually is, which may be as
    close as ``margin`` to an obstacle.

    Parameters
    ----------
    a, b : (S, 2) arrays, m
    ws : Workspace
    tol : float, m

    Returns
    -------
    (S,) bool
    """
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    ok = np.ones(len(a), dtype=bool)
    if not ws.obstacles or not len(a):
        return ok
    A, c = inflated_obstacles(ws, -ws.margin)  # the raw obstacles
    ok &= segments_clear(a, b, A, c, eps=0.0)
    if ws.margin <= 0:
        return ok
    # Clear of the mitered offset by the margin (a superset of O^m): clear. Test the rest exactly.
    A, c = inflated_obstacles(ws, 0.0)
    unsure = np.flatnonzero(ok & ~segments_clear(a, b, A, c))
    if not len(unsure):
        return ok
    ok[unsure] = _clear_of_discs_exact(a[unsure], b[unsure], ws, tol)
    return ok


def _clear_of_discs_exact(a: np.ndarray, b: np.ndarray, ws: Workspace, tol: float) -> np.ndarray:
    """Segment-to-obstacle distances >= margin - tol, for segments that cross no obstacle."""
    ok = np.ones(len(a), dtype=bool)
    chunk = max(1, 2_000_000 // max(1, ws._obs_V.shape[0] * ws._obs_V.shape[1]))
    for lo in range(0, len(a), chunk):
        sa, sb = a[lo : lo + chunk, None, None, :], b[lo : lo + chunk, None, None, :]
        p = ws._obs_V[None]  # (1, K, E, 2); padding repeats the last vertex (zero-length edges)
        q = np.roll(ws._obs_V, -1, axis=1)[None]
        # the closing edge of a padded obstacle runs from its last real vertex to vertex 0
        last = np.arange(ws._obs_V.shape[1])[None, :] == (ws._obs_count[:, None] - 1)
        q = np.where(last[None, ..., None], ws._obs_V[None, :, :1, :], q)
        d = np.minimum.reduce(
            [
                _point_segment_distance(sa, p, q),
                _point_segment_distance(sb, p, q),
                _point_segment_distance(p, sa, sb),
                _point_segment_distance(q, sa, sb),
            ]
        )
        ok[lo : lo + chunk] &= d.min(axis=(1, 2)) >= ws.margin - tol
    return ok


def _centroid(poly: np.ndarray) -> np.ndarray:
    """Area centroid of a CCW polygon (m)."""
    x, y = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    cr = x * y2 - x2 * y
    a = cr.sum() / 2
    if abs(a) < 1e-15:
        return poly.mean(axis=0)
    return np.array([((x + x2) * cr).sum(), ((y + y2) * cr).sum()]) / (6 * a)


def region_graph(ws: Workspace) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Overlapping pairs of eroded regions and their portals.

    Returns
    -------
    edges : list of (a, b) with a < b
    portals : (E, 2) array, m; centroid of ``R_a' ∩ R_b'``
    """
    edges, portals = [], []
    for a in range(ws.n_regions):
        for b in range(a + 1, ws.n_regions):
            ov = intersect_convex(ws.free_regions[a], ws.free_regions[b])
            if len(ov):
                edges.append((a, b))
                portals.append(_centroid(ov))
    return edges, np.array(portals).reshape(-1, 2)


def inflated_obstacles(ws: Workspace, extra: float) -> tuple[np.ndarray, np.ndarray]:
    """Padded half-planes ``A (K, E, 2)``, ``b (K, E)`` of the obstacles offset by ``margin + extra``.

    Corners sharper than a right angle are bevelled
    (:func:`bvcnav.geometry.convex.capped_offset_halfplanes`): each grown
    obstacle still contains the obstacle grown by the disc of radius
    ``margin + extra``, without the spike a sliver's plain miter would drive
    through the free space. Padding rows are ``0 . x <= 1``.

    The obstacles are static, so the result is computed once per workspace and
    ``extra`` and then shared (read-only arrays).
    """
    memo = ws.__dict__.setdefault("_inflated_memo", {})  # a per-workspace cache (the dataclass is frozen)
    key = float(extra)
    if key in memo:
        return memo[key]
    k = len(ws.obstacles)
    if k == 0:
        return np.zeros((0, 1, 2)), np.zeros((0, 1))
    planes = [capped_offset_halfplanes(o, ws.margin + extra) for o in ws.obstacles]
    e = max(len(c) for _, c in planes)
    A = np.zeros((k, e, 2))
    b = np.ones((k, e))
    for j, (a, c) in enumerate(planes):
        A[j, : len(c)] = a
        b[j, : len(c)] = c
    A.setflags(write=False)  # shared by every caller of this workspace
    b.setflags(write=False)
    memo[key] = (A, b)
    return A, b


class Roadmap:
    """Static part of the visibility roadmap (portals and obstacle corners).

    Attributes
    ----------
    nodes : (M, 2) array, m
    weights : (M, M) array, m; ``inf`` where not connected
    leg_region : (M, M) int array; a region holding both nodes (-1: none)
    """

    def __init__(self, ws: Workspace, clearance: float):
        self.ws = ws
        self.clearance = float(clearance)
        #: shortest paths run on weights in these quanta, m: exact ties at every scale (:mod:`.length_quanta`)
        self.quantum = length_quantum(self.clearance)
        _, portals = region_graph(ws)
        corners = [offset_polygon(o, ws.margin + clearance) for o in ws.obstacles]
        pts = np.concatenate([portals] + corners + [np.zeros((0, 2))])
        self.block_A, self.block_b = inflated_obstacles(ws, 0.5 * clearance)
        if len(pts):
            ok = ws.in_regions(pts).any(axis=1) & ~self._blocked_points(pts)
            pts = pts[ok]
        self.nodes = pts
        self.weights, self.leg_region = self.connect(pts, pts)
        np.fill_diagonal(self.weights, np.inf)

    def shortest_paths(self, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shortest distances (in quanta, :attr:`quantum`) and predecessors from nodes ``sources`` to every node.

        Dijkstra (:func:`scipy.sparse.csgraph.dijkstra`, undirected) on the visibility weights,
        one row per source, each computed once: the weights are static, so every plan on this
        roadmap shares the rows. Returns the full ``(M, M)`` tables (read-only); only the rows
        of sources asked for so far are filled.
        """
        sh = self.__dict__.get("_shortest")
        m = len(self.nodes)
        if sh is None:
            # whole quanta (at least one: a sparse graph drops explicit zeros); sums exact (.length_quanta)
            w = np.where(np.isfinite(self.weights), np.maximum(in_quanta(self.weights, self.quantum), 1.0), 0.0)
            np.fill_diagonal(w, 0.0)
            sh = self._shortest = {
                "graph": csr_matrix(w),
                "dist": np.full((m, m), np.inf),
                "pred": np.full((m, m), -9999, dtype=np.int32),
                "done": np.zeros(m, dtype=bool),
            }
        src = np.asarray(sources, dtype=np.int64)
        todo = np.unique(src[~sh["done"][src]])
        if len(todo):
            d, p = dijkstra(sh["graph"], directed=False, indices=todo, return_predecessors=True)
            sh["dist"][todo], sh["pred"][todo], sh["done"][todo] = d, p, True
        dist, pred = sh["dist"].view(), sh["pred"].view()
        dist.flags.writeable = False
        pred.flags.writeable = False
        return dist, pred

    def _blocked_points(self, pts: np.ndarray) -> np.ndarray:
        if self.block_A.shape[0] == 0:
            return np.zeros(len(pts), dtype=bool)
        s = np.einsum("kej,nj->nke", self.block_A, pts) - self.block_b[None]
        return (s.max(axis=2) < 0).any(axis=1)

    def connect(
        self, a: np.ndarray, b: np.ndarray, *, exact: bool = False, pairwise: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Visibility weights and leg regions between point sets ``a (P, 2)`` and ``b (Q, 2)``.

        ``exact`` tests segments against the obstacles grown by the margin
        only (:func:`segments_clear_of_discs`), not by ``margin + clearance / 2``:
        for legs from where a robot is, which may be closer than that.
        ``pairwise`` joins ``a[i]`` to ``b[i]`` only (``P == Q``).

        Returns
        -------
        weights : (P, Q) array, m (inf: not connected); (P,) when pairwise
        region : (P, Q) int array, -1 where not connected; (P,) when pairwise
        """
        ia = self.ws.in_regions(a)
        ib = self.ws.in_regions(b)
        common = ia & ib if pairwise else ia[:, None, :] & ib[None, :, :]  # (P, [Q,] L)
        region = np.where(common.any(axis=-1), np.argmax(common, axis=-1), -1)
        weights = np.full(region.shape, np.inf)
        cand = np.flatnonzero(region.ravel() >= 0)
        if len(cand):
            Q = 1 if pairwise else len(b)
            pa = a[cand // Q]
            pb = b[cand if pairwise else cand % Q]
            if exact:
                clear = segments_clear_of_discs(pa, pb, self.ws)
            else:
                clear = segments_clear(pa, pb, self.block_A, self.block_b)
            w = weights.ravel()
            w[cand[clear]] = np.linalg.norm(pb[clear] - pa[clear], axis=1)
            weights = w.reshape(region.shape)
        region = np.where(np.isfinite(weights), region, -1)
        return weights, region


def _workspace_key(ws: Workspace) -> bytes:
    """Digest of what a roadmap depends on: the margin, the regions and the obstacles (their vertices)."""
    h = hashlib.sha1(np.float64(ws.margin).tobytes())
    for group in (ws.regions, ws.obstacles):
        h.update(np.int64(len(group)).tobytes())
        for poly in group:
            v = np.ascontiguousarray(poly, dtype=np.float64)
            h.update(np.int64(len(v)).tobytes())
            h.update(v.tobytes())
    return h.digest()


#: Roadmaps by workspace content and clearance, while some router or plan holds them: a scenario's
#: validation, the navigator's router (other options, same roadmaps) and a copy of the scenario with
#: other goals (an unlabelled assignment) build each roadmap once.
_ROADMAPS: weakref.WeakValueDictionary = weakref.WeakValueDictionary()


def build_roadmap(ws: Workspace, clearance: float, *, cache: bool = True) -> Roadmap:
    """The static roadmap of a workspace (see the module docstring).

    Parameters
    ----------
    ws : Workspace
    clearance : float, m
    cache : bool
        Reuse the roadmap of a workspace with the same regions, obstacles and margin and the same
        clearance while one is alive (its arrays are read-only); False: always build a new one.
    """
    if not cache:
        return Roadmap(ws, clearance)
    key = (_workspace_key(ws), float(clearance))
    rm = _ROADMAPS.get(key)
    if rm is None:
        rm = Roadmap(ws, clearance)
        for a in (rm.nodes, rm.weights, rm.leg_region):
            a.flags.writeable = False  # shared by every router of the workspace
        _ROADMAPS[key] = rm
    return rm


#: Plans per scenario (routes are read-only once planned; followers keep their own legs), with the
#: roadmaps the planning built (kept alive for the scenario's other routers).
_PLANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class Router:
    """Waypoint routes for every robot of a scenario; vectorised following.

    Parameters
    ----------
    scenario : Scenario
        Must have ``regions`` or ``obstacles`` (see :func:`bvcnav.workspace.workspace_of`).
    clearance : float, m, optional
        Extra distance of obstacle-corner waypoints beyond ``margin``;
        default ``r_s`` (``max_speed * dt`` when ``r_s = 0``). When some robot has no route with it
        (a passage narrower than ``2 margin + 1.5 clearance``), the roadmap is
        rebuilt with ``clearance / 4``, ``/ 16``, ``/ 64``, ``/ 256`` before
        :class:`NoRouteError` is raised; ``clearance_used`` is the one that routed.
    reach : float, m, optional
        A waypoint counts as reached within this distance; default
        ``max(max_speed * dt, goal_tolerance)``.
    congestion : float, optional
        ``beta`` of :mod:`bvcnav.navigation.congestion`: when > 0 routes are
        assigned one robot at a time with edge costs that grow with the
        robots already planned through the same place, weighted by heading
        conflict (0: shortest paths).
    congestion_cell : float, m, optional
        Side of the load grid; default ``5 r_s`` (``5 max_speed * dt`` when ``r_s = 0``).
    same_direction : float, optional
        ``kappa``: share of the congestion cost charged for traffic going the same way.
    passes : int, optional
        Assignment passes (the first loads robots one by one, later ones re-plan each against the others).
    lane : float, m, optional
        Keep-right offset of interior waypoints (:func:`bvcnav.navigation.lanes.keep_right`); 0: none.
    junction : float, m, optional
        Radius of the roundabout drawn round route junctions
        (:func:`bvcnav.navigation.junctions.roundabout_routes`); 0: none.
    junction_routes : int, optional
        Routes that must pass a roadmap node for it to be a junction.
    detour_bound : bool, optional
        A congestion-aware route whose free-flow time (length / speed) exceeds the longest
        free-flow time of the shortest routes of all robots (the makespan's lower bound along
        the roadmap) is replaced by the robot's shortest route: such a detour would set the
        makespan by itself.
    recover : bool, optional
        A robot pushed out of sight of its waypoint before it turned the
        corner of the previous one goes back a leg (:meth:`update`).
    detour_ratio : float, optional
        Without ``detour_bound``, a congestion-aware route whose free-flow time exceeds
        ``detour_ratio`` times that bound (the longest shortest-route time) is replaced by
        the robot's shortest route (``inf``: no bound). Mirror-image detours tie as the
        slowest, which the congestion assignment's slowest-robot bound does not catch
        (Menge's doubleSqueeze: two pairs sent round the ends of 40 m walls, 52 m for 25 m).
    detour_slack_rs : float, optional
        In units of ``r_s`` (of ``max_speed * dt`` when ``r_s = 0``). The roadmap's
        clearance is the largest of ``clearance / 4^k`` (k = 0..4) on which
        every robot's shortest route is at most this much longer than on the
        narrowest roadmap (``clearance / 256``): a door a robot fits through
        but the full clearance closes is taken instead of a long way round it
        (Menge's SteerBench doors and squeezes in finite walls). ``inf``: the
        largest clearance that routes every robot, as before.

    Attributes
    ----------
    region : (N,) int array
        Base region of each robot for this step.
    leg : (N,) int array
        Index of the waypoint each robot is aiming at.
    routes : list of (m_i, 2) arrays
        Waypoints of each robot (the last is its goal).
    """

    def __init__(
        self,
        scenario,
        *,
        clearance: float | None = None,
        reach: float | None = None,
        workspace: Workspace | None = None,
        congestion: float = 0.0,
        congestion_cell: float | None = None,
        same_direction: float = 0.2,
        passes: int = 2,
        lane: float = 0.0,
        junction: float = 0.0,
        junction_routes: int = 2,
        recover: bool = True,
        detour_bound: bool = False,
        slowest_bound: bool = False,
        detour_slack_rs: float = 8.0,
        detour_ratio: float = 1.5,
    ):
        ws = workspace_of(scenario) if workspace is None else workspace
        if ws is None:
            raise ValueError("scenario: the router needs workspace.regions or obstacles")
        self.ws = ws
        self.scenario = scenario
        rs = scenario.safety_radius
        # the length unit of the navigation layer: r_s (max_speed * dt without one), so a scene scaled
        # by any factor gets the same routes scaled by it
        unit = rs if rs > 0 else scenario.max_speed * scenario.dt
        self.clearance = unit if clearance is None else float(clearance)
        self.reach = max(scenario.max_speed * scenario.dt, scenario.goal_tolerance) if reach is None else float(reach)
        self.congestion = float(congestion)
        self.congestion_cell = 5 * unit if congestion_cell is None else float(congestion_cell)
        self.same_direction = float(same_direction)
        self.passes = int(passes)
        self.lane = float(lane)
        self.junction = float(junction)
        self.junction_routes = int(junction_routes)
        self.recover = bool(recover)
        self.detour_bound = bool(detour_bound)
        self.slowest_bound = bool(slowest_bound)
        self.detour_slack_rs = check_nonnegative(detour_slack_rs, "detour_slack_rs", finite=False)
        self.detour_ratio = check_number(detour_ratio, "detour_ratio", low=1.0, finite=False)
        key = (
            self.clearance,
            self.congestion,
            self.congestion_cell,
            self.same_direction,
            self.passes,
            self.lane,
            self.junction,
            self.junction_routes,
            self.detour_bound,
            self.slowest_bound,
            self.detour_slack_rs,
            self.detour_ratio,
        )
        cached = _PLANS.get(scenario) if ws is workspace_of(scenario) else None
        if cached is not None and cached[0] == key:
            # planned already (validation builds a router for every accepted scenario)
            _, self.clearance_used, self.roadmap, self.routes, self.leg_regions, _ = cached
        else:
            starts, goals = np.asarray(scenario.starts), np.asarray(scenario.goals)
            finest = None  # shortest route lengths on the narrowest roadmap, m
            slack = self.detour_slack_rs * unit
            built: dict[float, Roadmap] = {}  # each clearance's roadmap, built once (the narrowest twice before)
            for k in range(5):
                self.clearance_used = self.clearance / 4**k
                self.roadmap = self._roadmap(built, self.clearance_used)
                try:
                    lengths, turns = self._shortest_lengths(starts, goals)
                except NoRouteError:
                    if k == 4:
                        raise
                    continue
                if k < 4 and self.detour_slack_rs < np.inf:
                    if finest is None:
                        finest = self._narrowest_lengths(built, starts, goals)
                    # Rounding a corner of turn theta ``dc`` closer shortens a route by at most
                    # ``2 dc tan(theta / 2)``: that much per corner is the same way, only tighter (a maze's
                    # 260 m routes of 50 corners), more than that plus the slack is a gap this clearance closes.
                    tighter = (self.clearance_used - self.clearance / 4**4) * turns
                    if (lengths > finest + slack + tighter).any():
                        continue  # a gap too narrow for this clearance saves more than the slack
                self.routes, self.leg_regions = self._plan(starts, goals)
                break
            if ws is workspace_of(scenario):
                _PLANS[scenario] = (key, self.clearance_used, self.roadmap, self.routes, self.leg_regions, built)
        n = scenario.n_robots
        self.leg = np.zeros(n, dtype=np.int64)
        self._tables()
        self.region = self._reg[np.arange(n), 0].copy()

    def _shortest_lengths(self, starts: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each robot's shortest route on the current roadmap (NoRouteError: none).

        Returns
        -------
        lengths : (N,) array, m
        turns : (N,) array
            ``sum_k 2 tan(min(theta_k, 120 deg) / 2)`` over the route's corners of turn ``theta_k``: how much
            shorter (per m of clearance) the same route gets with its corner nodes closer to the walls.
        """
        routes, _ = self._plan(starts, goals, shortest=True)
        legs = [np.diff(np.vstack([s[None], r]), axis=0) for s, r in zip(starts, routes)]
        lengths = np.array([float(np.linalg.norm(d, axis=1).sum()) for d in legs])
        turns = np.zeros(len(legs))
        for i, d in enumerate(legs):
            d = d[np.linalg.norm(d, axis=1) > 0]
            if len(d) > 1:
                u = d / np.linalg.norm(d, axis=1, keepdims=True)
                theta = np.arccos(np.clip(np.einsum("ij,ij->i", u[:-1], u[1:]), -1.0, 1.0))
                turns[i] = float(2 * np.tan(np.minimum(theta, 2 * np.pi / 3) / 2).sum())
        return lengths, turns

    def _roadmap(self, built: dict, clearance: float) -> Roadmap:
        """The roadmap of ``clearance``, from ``built`` (clearance -> Roadmap, filled in) or new."""
        if clearance not in built:
            built[clearance] = build_roadmap(self.ws, clearance)
        return built[clearance]

    def _narrowest_lengths(self, built: dict, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Shortest route lengths on the roadmap of the smallest clearance tried, ``clearance / 256``, m."""
        keep = self.roadmap
        self.roadmap = self._roadmap(built, self.clearance / 4**4)
        try:
            return self._shortest_lengths(starts, goals)[0]
        finally:
            self.roadmap = keep

    def _tables(self) -> None:
        """Padded (N, m) tables of waypoints and regions for vectorised following."""
        m = max(len(r) for r in self.routes)
        self._wp = np.array([np.vstack([r, np.repeat(r[-1:], m - len(r), axis=0)]) for r in self.routes])
        self._reg = np.array([np.concatenate([g, np.repeat(g[-1:], m - len(g))]) for g in self.leg_regions])
        self._last = np.array([len(r) - 1 for r in self.routes], dtype=np.int64)

    def replan(self, rows: np.ndarray, positions: np.ndarray, goals: np.ndarray) -> None:
        """New routes for robots ``rows`` from where they are to new ``goals``; the others keep theirs.

        Parameters
        ----------
        rows : (K,) int array
        positions : (N, 2) array, m
            Every robot's current position.
        goals : (K, 2) array, m

        Raises
        ------
        NoRouteError
            A goal is not reachable through the free space (``robot`` is its index in ``rows``).
        """
        rows = np.asarray(rows, dtype=np.int64)
        p = np.asarray(positions, dtype=float)
        fixed = []
        if self.congestion > 0:  # the other robots' remaining routes load the grid
            for i in np.setdiff1d(np.arange(len(self.routes)), rows):
                q = np.vstack([p[i][None], self.routes[i][self.leg[i] :]])
                fixed.append((q[:-1], q[1:]))
        routes, regions = self._plan(p[rows], np.asarray(goals, dtype=float), fixed)
        self.routes, self.leg_regions = list(self.routes), list(self.leg_regions)  # plans may be shared
        for k, i in enumerate(rows):
            self.routes[i], self.leg_regions[i] = routes[k], regions[k]
        self._tables()
        self.leg[rows] = 0
        self.region[rows] = self._reg[rows, 0]

    # ------------------------------------------------------------ planning

    def _endpoint_legs(self, starts: np.ndarray, goals: np.ndarray, exact: bool):
        """Legs start -> node (N, M), node -> goal (M, N) and start -> goal (N,): weights and regions."""
        rm = self.roadmap
        return (
            rm.connect(starts, rm.nodes, exact=exact),
            rm.connect(rm.nodes, goals, exact=exact),
            rm.connect(starts, goals, exact=exact, pairwise=True),
        )

    def _plan(self, starts: np.ndarray, goals: np.ndarray, fixed=(), shortest: bool = False):
        rm = self.roadmap
        n = len(starts)
        dist = pred = None
        have_nodes = len(rm.nodes) > 0
        routes: list = [None] * n
        regions: list = [None] * n
        todo = np.arange(n)
        first = None  # (robots, legs) routed with the roadmap's clearance
        # First with the roadmap's clearance; then, for robots left without a route,
        # with legs from where they are that need only miss the obstacles grown by
        # the margin (a robot may stand closer to an obstacle than the clearance).
        for exact in (False, True):
            legs = self._endpoint_legs(starts[todo], goals[todo], exact)
            if have_nodes:  # shortest paths from the nodes some start sees (all a route can begin with)
                dist, pred = rm.shortest_paths(np.flatnonzero(np.isfinite(legs[0][0]).any(axis=0)))
            failed = []
            for k, i in enumerate(todo):
                found = self._route(k, goals[i], legs, dist, pred)
                if found is None:
                    failed.append(i)
                else:
                    routes[i], regions[i] = found
            if not exact:
                ok = np.setdiff1d(todo, failed)
                first = (ok, todo, legs)
            todo = np.array(failed, dtype=np.int64)
            if not len(todo):
                break
        if len(todo):
            raise NoRouteError(int(todo[0]))
        if shortest:
            return routes, regions
        if self.congestion > 0 and first is not None and len(rm.nodes):
            self._congested(starts, goals, routes, regions, first, fixed)
        if self.lane > 0:
            from .lanes import keep_right

            routes = [keep_right(r, starts[i], self.lane, rm) for i, r in enumerate(routes)]
        if self.junction > 0 and len(rm.nodes):
            from .junctions import roundabout_routes

            routes, regions = roundabout_routes(routes, regions, starts, rm, self.junction, self.junction_routes)
        return routes, regions

    def _congested(self, starts, goals, routes, regions, first, fixed) -> None:
        """Replace the shortest routes of robots ``first[0]`` by congestion-aware ones (in place)."""
        from .congestion import assign_routes

        rm = self.roadmap
        ok, todo, legs = first
        pos = np.searchsorted(todo, ok)  # rows of ``ok`` in the legs (todo is sorted)
        (w_sn, r_sn), (w_ng, r_ng), (direct, direct_reg) = legs
        sub = ((w_sn[pos], r_sn[pos]), (w_ng[:, pos], r_ng[:, pos]), (direct[pos], direct_reg[pos]))
        others = list(fixed)
        for i in np.setdiff1d(np.arange(len(starts)), ok):  # routed with exact legs: load only
            p = np.vstack([starts[i][None], routes[i]])
            others.append((p[:-1], p[1:]))
        rs = max(self.scenario.safety_radius, 1e-9)
        v = np.asarray(self.scenario.robot_speeds, dtype=float)  # replan() plans a subset: one speed then
        speed_of = v if len(v) == len(starts) else np.full(len(starts), float(self.scenario.max_speed))

        def length_of(s, r) -> float:
            return float(np.linalg.norm(np.diff(np.vstack([s[None], r]), axis=0), axis=1).sum())

        paths = assign_routes(
            rm.nodes,
            rm.weights,
            sub,
            starts[ok],
            goals[ok],
            ok,
            cell=self.congestion_cell,
            lanes=self.congestion_cell / (2 * rs),
            congestion=self.congestion,
            same_direction=self.same_direction,
            passes=self.passes,
            fixed=others,
            speeds=speed_of[ok] if self.slowest_bound else None,
            others_time=max(
                (length_of(starts[i], routes[i]) / speed_of[i] for i in np.setdiff1d(np.arange(len(starts)), ok)),
                default=0.0,
            ),
        )
        speeds = speed_of

        def length(i, r) -> float:  # of the route r of robot i from its start, m
            return float(np.linalg.norm(np.diff(np.vstack([starts[i][None], r]), axis=0), axis=1).sum())

        bound = max((length(i, routes[i]) / speeds[i] for i in range(len(starts))), default=np.inf)
        # without detour_bound a congestion detour may still not stretch the makespan's lower bound
        # along the roadmap by more than the factor detour_ratio (mirror-image detours round the ends
        # of a corridor's walls tie as the slowest, so congestion.py's unique-slowest bound keeps them)
        limit = bound if self.detour_bound else self.detour_ratio * bound
        for k, i in enumerate(ok):
            new = self._route_from_path(k, goals[i], sub, paths[int(i)])
            if length(i, new[0]) / speeds[i] <= limit:
                routes[i], regions[i] = new

    def _route(self, k: int, goal: np.ndarray, legs, dist, pred):
        """Shortest route of the k-th robot of ``legs`` (waypoints, leg regions), or None."""
        (w_sn, _), (w_ng, _), (direct, _) = legs
        q = self.roadmap.quantum  # costs in whole quanta, as the shortest-path table (exact ties)
        best = float(in_quanta(direct[k], q))
        path = None
        if dist is not None:
            # cost via nodes a -> ... -> b: start-a + D(a, b) + b-goal, over the nodes the start and
            # the goal see (the others cost inf); both index lists increase, so the first minimum in
            # row-major order is the full matrix's first minimum (the same route as over all nodes)
            ia = np.flatnonzero(np.isfinite(w_sn[k]))
            ib = np.flatnonzero(np.isfinite(w_ng[:, k]))
            if len(ia) and len(ib):
                first = in_quanta(w_sn[k][ia], q) + first_leg_tiebreak(w_sn[k][ia], q)  # ties: the nearest first
                total = first[:, None] + dist[np.ix_(ia, ib)] + in_quanta(w_ng[ib, k], q)[None, :]
                r, c = np.unravel_index(np.argmin(total), total.shape)
                a, b = ia[r], ib[c]
                cost = total[r, c]
            else:
                cost = np.inf
            if cost < best:
                best = cost
                path = [b]
                while path[-1] != a:
                    path.append(pred[a, path[-1]])
                path = path[::-1]
        if not np.isfinite(best):
            return None
        return self._route_from_path(k, goal, legs, path)

    def _route_from_path(self, k: int, goal: np.ndarray, legs, path):
        """Waypoints and leg regions of the k-th robot of ``legs`` along roadmap nodes ``path``."""
        rm = self.roadmap
        (_, r_sn), (_, r_ng), (_, direct_reg) = legs
        if not path:
            return goal[None].copy(), np.array([direct_reg[k]])
        pts = [rm.nodes[j] for j in path] + [goal]
        regs = [r_sn[k, path[0]]] + [rm.leg_region[path[j], path[j + 1]] for j in range(len(path) - 1)]
        regs.append(r_ng[path[-1], k])
        return np.array(pts), np.array(regs, dtype=np.int64)

    # ----------------------------------------------------------- following

    def targets(self, positions=None) -> np.ndarray:
        """(N, 2) current waypoint of each robot, m."""
        return self._wp[np.arange(len(self.leg)), self.leg]

    def carrot_targets(self, positions, targets, rows, reach: float) -> np.ndarray:
        """``targets`` with robots ``rows`` that see their waypoint aiming at most ``reach`` towards it.

        The geometric BVC step goes to the point of the robot's cell closest
        to its target (Zhou et al. 2017, Algorithm 1). For a waypoint metres
        away that point can lie far along the edge the cell shares with a
        neighbour (the bisector's foot from the waypoint), so the robot
        slides off its route, diagonally, wherever a neighbour is beside the
        line. A carrot ``reach`` ahead on the segment to the waypoint keeps
        the step on the route while the cell holds the carrot. Robots whose
        waypoint is hidden by an obstacle grown by the margin keep the far
        target: sliding along the obstacle's edge takes them round it.

        Parameters
        ----------
        positions, targets : (N, 2) arrays, m
        rows : (N,) bool array
            Robots heading for their route waypoint (``targets`` is it).
        reach : float, m

        Returns
        -------
        (N, 2) new array, m
        """
        from .flow import carrot_targets

        p = np.asarray(positions, dtype=float)
        t = np.asarray(targets, dtype=float)
        rows = np.asarray(rows, dtype=bool).copy()
        idx = np.flatnonzero(rows)
        if len(idx) and len(self.ws.obstacles):
            A, b = inflated_obstacles(self.ws, 0.0)
            rows[idx] = segments_clear(p[idx], t[idx], A, b, eps=2 * INSIDE_TOL)
        return carrot_targets(p, t, rows, reach)

    def remaining(self, positions) -> np.ndarray:
        """(N,) length of each robot's route from ``positions (N, 2)`` through its waypoints left, m."""
        p = np.asarray(positions, dtype=float)
        rows = np.arange(len(self.leg))
        seg = np.linalg.norm(np.diff(self._wp, axis=1), axis=2)  # (N, m - 1)
        after = np.concatenate([np.cumsum(seg[:, ::-1], axis=1)[:, ::-1], np.zeros((len(rows), 1))], axis=1)
        return np.linalg.norm(p - self._wp[rows, self.leg], axis=1) + after[rows, self.leg]

    def give_way_targets(
        self, positions, targets, rows, contact: float, reach: float, moves=None, moving: float = 0.0
    ) -> np.ndarray:
        """``targets`` with robots ``rows`` in locked contact giving way (:mod:`.give_way`).

        Side by side, the robot with the shorter remaining route (:meth:`remaining`) gives way;
        head on, both turn right unless the turn runs into an obstacle grown by the margin.

        Parameters
        ----------
        positions, targets : (N, 2) arrays, m
        rows : (N,) bool array
            Robots heading for their route waypoint.
        contact : float, m
            Centre distance of two robots in contact.
        reach : float, m
            Distance of the new targets.
        moves : (N, 2) array, m, optional
            Last step of each robot; side by side, robots give way only to one that moved at least
            ``moving`` ahead.
        moving : float, m

        Returns
        -------
        (N, 2) new array, m
        """
        from .give_way import give_way_targets

        obstacles = inflated_obstacles(self.ws, 0.0) if len(self.ws.obstacles) else None
        return give_way_targets(
            positions,
            targets,
            rows,
            self.remaining(positions),
            contact=contact,
            reach=reach,
            moves=moves,
            moving=moving,
            obstacles=obstacles,
        )

    def update(self, positions, hold=None, steady=None, sight: float = 0.0) -> np.ndarray:
        """Advance the legs of robots that may move on; returns the (N,) bool mask of switches.

        Parameters
        ----------
        positions : (N, 2) array, m (after the step)
        hold : (N,) bool array, optional
            Robots that keep their leg (and base region) this step: robots
            waiting for a one-lane passage must not be handed over to the
            passage's region, from where their parking slot is out of reach.
        steady : (N,) bool array, optional
            Robots that may move on but never go back a leg (robots a
            one-lane passage rule guides: its parking slots and staging
            points are beside the mouth, out of sight of the route on purpose).
        sight : float, m
            A robot moves on to a waypoint it has not reached when the segment to the next one misses
            the obstacles grown by ``margin + min(sight, clearance_used / 2)`` (0: by the margin, the
            least a robot's own disc needs). With more, a shortcut keeps some of the roadmap's
            clearance (``clearance / 2``): a robot pushed aside on a shortcut that grazes an
            obstacle's corner loses sight of its waypoint and presses against the corner.
        """
        p = np.asarray(positions, dtype=float)
        n = len(p)
        rows = np.arange(n)
        switched = np.zeros(n, dtype=bool)
        inside = self.ws.in_regions(p)
        A, b = inflated_obstacles(self.ws, 0.0)
        As, bs = (A, b) if sight <= 0 else inflated_obstacles(self.ws, min(float(sight), 0.5 * self.clearance_used))
        free = np.ones(n, dtype=bool) if hold is None else ~np.asarray(hold, dtype=bool)
        for _ in range(self._wp.shape[1]):
            can = (self.leg < self._last) & free
            if not can.any():
                break
            nxt = np.minimum(self.leg + 1, self._last)
            in_next = inside[rows, self._reg[rows, nxt]]
            near = np.linalg.norm(p - self._wp[rows, self.leg], axis=1) <= self.reach
            idx = np.flatnonzero(can & in_next & ~near)
            sees = np.zeros(n, dtype=bool)
            if len(idx):
                sees[idx] = segments_clear(p[idx], self._wp[idx, nxt[idx]], As, bs)
            move = can & in_next & (near | sees)
            if not move.any():
                break
            self.leg[move] += 1
            switched |= move
        if self.recover:
            back = free if steady is None else free & ~np.broadcast_to(np.asarray(steady, dtype=bool), free.shape)
            switched |= self._recover(p, inside, A, b, back)
        self.region = self._reg[rows, self.leg]
        return switched

    def _recover(self, p: np.ndarray, inside: np.ndarray, A: np.ndarray, b: np.ndarray, free: np.ndarray) -> np.ndarray:
        """Robots that lost sight of their waypoint before turning its corner go back a leg (in place).

        A buffered Voronoi cell moves a robot to its closest point to the
        target; a robot that switched to ``w_k`` on sight before reaching
        ``w_{k-1}`` (a door post) and was then pushed aside by its neighbours
        (a follower slides along the edge of the cell it shares with the robot
        ahead) can lose that sight behind the corner, and then presses against
        the obstacle: a local minimum. Such a robot, still before ``w_{k-1}``
        along the leg ``w_{k-1} -> w_k`` and inside the region of the leg
        before, aims at ``w_{k-1}`` again when it sees it (it moves on again
        by the usual switch). A robot already past ``w_{k-1}`` keeps its leg:
        it does not turn back. Sight is the margin test of the forward switch,
        with ``2 INSIDE_TOL`` of slack for robots on the margin.

        Returns
        -------
        (N,) bool
            The robots that went back.
        """
        back = np.zeros(len(p), dtype=bool)
        cand = np.flatnonzero((self.leg > 0) & free)
        if not len(cand) or not len(self.ws.obstacles):
            return back
        k = self.leg[cand]
        w0, w1 = self._wp[cand, k - 1], self._wp[cand, k]
        before = np.einsum("ij,ij->i", p[cand] - w0, w1 - w0) < 0
        cand, k, w0, w1 = cand[before], k[before], w0[before], w1[before]
        ok = inside[cand, self._reg[cand, k - 1]]
        cand, k, w0, w1 = cand[ok], k[ok], w0[ok], w1[ok]
        if not len(cand):
            return back
        eps = 2 * INSIDE_TOL
        ok = ~segments_clear(p[cand], w1, A, b, eps=eps) & segments_clear(p[cand], w0, A, b, eps=eps)
        self.leg[cand[ok]] -= 1
        back[cand[ok]] = True
        return back
