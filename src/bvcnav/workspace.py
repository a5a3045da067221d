"""Workspaces beyond one convex polygon: unions of convex regions and static obstacles.

Notation: ``r_s`` safety radius; ``m`` the *margin*, ``m = r_s`` when the
workspace is eroded (the whole robot disc must stay inside) and ``m = 0`` for
Guo & Zuo's centres-only constraint (eq. 2). ``R_1..R_L`` convex regions (CCW),
``O_1..O_K`` convex obstacles (CCW). Half-plane form of a convex polygon:
``A x <= b`` with outward unit normals ``A``.

Free space
----------
The robot centre must stay in ``F = (R_1' ∪ ... ∪ R_L') \\ (O_1^m ∪ ... ∪ O_K^m)``
where ``R' = {x : A x <= b - m}`` is the region eroded by ``m`` (exact for a
convex polygon: erosion by a disc moves every edge inwards by ``m``) and
``O^m = {x : dist(x, O) < m}`` the obstacle grown by the disc of radius ``m``.
The centres of robots in ``F`` have their whole disc inside ``R_1 ∪ ... ∪ R_L``
and outside every obstacle.

Per-robot base polygon
----------------------
Robot ``i``, assigned to region ``R_{k_i}`` (it must lie in ``R_{k_i}'``),
starts its buffered Voronoi cell from the convex polygon::

    B_i = R_{k_i}' ∩ H_i1 ∩ ... ∩ H_iK,
    H_ij = {x : n_ij . (x - q_ij) >= m},   q_ij = closest point of O_j to p_i,
                                           n_ij = (p_i - q_ij) / ||p_i - q_ij||.

``O_j`` is convex, so it lies in ``{n_ij . (x - q_ij) <= 0}`` and every point
of ``H_ij`` is at least ``m`` from ``O_j``: ``H_ij`` excludes the grown obstacle
``O_j^m``, and it contains ``p_i`` whenever ``||p_i - q_ij|| >= m``. ``H_ij`` is
the supporting line of ``O_j^m`` at its point closest to ``p_i`` (Zhou et
al.'s obstacle constraint for a disc robot). ``B_i ∩ BVC_i`` is convex and
contains ``p_i``, so a controller that moves robots inside their cells keeps
every centre in ``F`` and every pair ``>= 2 r_s`` apart.

All functions are vectorised over robots (padded ``(K, E, 2)`` obstacle
arrays); the clipping runs in one numba kernel over all robots.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numba import njit

from .geometry.clipping import clip_buffer
from .geometry.convex import erode_polygon, pad_halfplanes, pad_vertices
from .geometry.polygon import as_convex_polygon
from .tolerances import INSIDE_TOL

__all__ = ["Workspace", "workspace_of", "uses_workspace_model", "open_plane_region"]


# ------------------------------------------------------------- the kernel


@njit(cache=True)
def _base_kernel(regions, reg_start, reg_count, region_index, hp_n, hp_c, cap_ptr, out):
    """Robot i's base polygon: its region clipped by its K obstacle half-planes.

    ``hp_n (N, K, 2)``, ``hp_c (N, K)`` encode ``n . x <= c``; writes to
    ``out[cap_ptr[i]:]`` and returns the vertex counts.
    """
    n = region_index.shape[0]
    k_obs = hp_c.shape[1]
    size = 0
    for r in range(reg_count.shape[0]):
        if reg_count[r] > size:
            size = reg_count[r]
    size = 2 * (size + k_obs) + 2  # see cells._clip_cell: room for a non-convex overrun
    buf = np.empty((2, 3, size))
    counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        r = region_index[i]
        if r < 0:
            continue
        m = reg_count[r]
        s = reg_start[r]
        src = 0
        for k in range(m):
            buf[0, 0, k] = regions[s + k, 0]
            buf[0, 1, k] = regions[s + k, 1]
        for j in range(k_obs):
            nx = hp_n[i, j, 0]
            ny = hp_n[i, j, 1]
            c = hp_c[i, j]
            q = clip_buffer(buf, src, m, nx, ny, c)
            if q < 0:  # obstacle j is no constraint here
                continue
            m = q
            src = 1 - src
            if m == 0 or m > reg_count[r] + k_obs:  # empty, or rounding broke convexity
                m = 0
                break
        o = cap_ptr[i]
        for k in range(m):
            out[o + k, 0] = buf[src, 0, k]
            out[o + k, 1] = buf[src, 1, k]
        counts[i] = m
    return counts


@njit(cache=True)
def _obstacle_kernel(points, V, counts, A, b, dist, closest, normal):
    """Per robot i and obstacle j: signed distance, closest boundary point and the
    unit direction obstacle -> robot (outward normal of the nearest face when the
    robot is on or inside the obstacle)."""
    n = points.shape[0]
    k = V.shape[0]
    for i in range(n):
        px = points[i, 0]
        py = points[i, 1]
        for j in range(k):
            m = counts[j]
            best = np.inf
            qx = V[j, 0, 0]
            qy = V[j, 0, 1]
            depth = -np.inf
            face = 0
            for e in range(m):
                e2 = e + 1 if e + 1 < m else 0
                x1 = V[j, e, 0]
                y1 = V[j, e, 1]
                ex = V[j, e2, 0] - x1
                ey = V[j, e2, 1] - y1
                ll = ex * ex + ey * ey
                lam = 0.0
                if ll > 0.0:
                    lam = ((px - x1) * ex + (py - y1) * ey) / ll
                    lam = min(max(lam, 0.0), 1.0)
                cx = x1 + lam * ex
                cy = y1 + lam * ey
                d2 = (px - cx) * (px - cx) + (py - cy) * (py - cy)
                if d2 < best:
                    best = d2
                    qx = cx
                    qy = cy
                s = A[j, e, 0] * px + A[j, e, 1] * py - b[j, e]
                if s > depth:
                    depth = s
                    face = e
            closest[i, j, 0] = qx
            closest[i, j, 1] = qy
            d = np.sqrt(best)
            if depth <= 0.0:
                dist[i, j] = depth
            else:
                dist[i, j] = d
            if depth <= 0.0 or d <= 1e-12:
                normal[i, j, 0] = A[j, face, 0]
                normal[i, j, 1] = A[j, face, 1]
            else:
                normal[i, j, 0] = (px - qx) / d
                normal[i, j, 1] = (py - qy) / d


# ------------------------------------------------------------- Workspace


@dataclass(frozen=True, eq=False)
class Workspace:
    """A union of convex regions minus convex obstacles, for disc robots.

    Build with :meth:`Workspace.build` (or :func:`workspace_of` for a
    scenario); fields are derived arrays.

    Attributes
    ----------
    regions : tuple of (M_k, 2) CCW arrays, m
        The regions as given.
    obstacles : tuple of (E_j, 2) CCW arrays, m
    margin : float, m
        ``r_s`` when eroded, else 0.
    free_regions : tuple of (M_k', 2) CCW arrays, m
        The regions eroded by ``margin`` (where centres may be).
    """

    regions: tuple
    obstacles: tuple
    margin: float
    free_regions: tuple
    _reg_vertices: np.ndarray
    _reg_start: np.ndarray
    _reg_count: np.ndarray
    _reg_A: np.ndarray
    _reg_b: np.ndarray
    _obs_V: np.ndarray
    _obs_count: np.ndarray
    _obs_A: np.ndarray
    _obs_b: np.ndarray

    @classmethod
    def build(cls, regions, obstacles=(), margin: float = 0.0) -> Workspace:
        """Validate-free constructor from convex polygons (validation lives in Scenario).

        Parameters
        ----------
        regions : sequence of (M, 2) array_like convex polygons, m
        obstacles : sequence of (E, 2) array_like convex polygons, m
        margin : float, m
        """
        regs = tuple(np.asarray(as_convex_polygon(r, f"regions[{k}]"), float) for k, r in enumerate(regions))
        obs = tuple(np.asarray(as_convex_polygon(o, f"obstacles[{k}]"), float) for k, o in enumerate(obstacles))
        margin = float(margin)
        free = tuple(erode_polygon(r, margin) if margin > 0 else r for r in regs)
        counts = np.array([len(f) for f in free], dtype=np.int64)
        start = np.zeros(len(free), dtype=np.int64)
        start[1:] = np.cumsum(counts)[:-1]
        verts = np.concatenate([f for f in free] + [np.zeros((0, 2))])
        nonempty = [f for f in free if len(f)]
        rA, rb = pad_halfplanes(nonempty) if nonempty else (np.zeros((0, 1, 2)), np.zeros((0, 1)))
        # Empty eroded regions can hold nobody: an impossible constraint 0 . x <= -1.
        A = np.zeros((len(free), rA.shape[1], 2))
        B = np.full((len(free), rA.shape[1]), -1.0)
        idx = [k for k, f in enumerate(free) if len(f)]
        A[idx], B[idx] = rA, rb
        oV, oc = pad_vertices(obs)
        oA, ob = pad_halfplanes(obs)
        return cls(regs, obs, margin, free, np.ascontiguousarray(verts), start, counts, A, B, oV, oc, oA, ob)

    @property
    def n_regions(self) -> int:
        return len(self.regions)

    # ----------------------------------------------------------- queries

    def in_regions(self, points, tol: float = INSIDE_TOL) -> np.ndarray:
        """(N, L) bool: centre ``points[i]`` lies in eroded region ``k`` (within ``tol``)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        s = np.einsum("kej,nj->nke", self._reg_A, p) - self._reg_b[None]
        return np.all(s <= tol, axis=2)

    def _obstacle_geometry(self, points):
        p = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        k = len(self.obstacles)
        if k == 0:
            return p, np.zeros((len(p), 0)), np.zeros((len(p), 0, 2)), np.zeros((len(p), 0, 2))
        dist = np.empty((len(p), k))
        closest = np.empty((len(p), k, 2))
        normal = np.empty((len(p), k, 2))
        _obstacle_kernel(p, self._obs_V, self._obs_count, self._obs_A, self._obs_b, dist, closest, normal)
        return p, dist, closest, normal

    def obstacle_distances(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance from each point to each obstacle, and the closest points.

        Parameters
        ----------
        points : (N, 2) array, m

        Returns
        -------
        distance : (N, K) array, m; negative inside (minus the depth to the nearest edge)
        closest : (N, K, 2) array, m; closest boundary point of obstacle k
        """
        _, dist, closest, _ = self._obstacle_geometry(points)
        return dist, closest

    def obstacle_halfplanes(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Separating half-planes ``n . x <= c`` of every obstacle, per robot.

        Each excludes the obstacle grown by ``margin`` and contains the robot
        when it is at least ``margin`` from the obstacle (module docstring).

        Parameters
        ----------
        points : (N, 2) array, m

        Returns
        -------
        n : (N, K, 2) unit normals; c : (N, K) offsets, m
        """
        _, _, q, u = self._obstacle_geometry(points)
        # u is the unit direction from the obstacle to the robot (on or inside the
        # obstacle: the outward normal of the nearest face).
        # n_ij . (x - q_ij) >= m   <=>   (-n_ij) . x <= -n_ij . q_ij - m
        c = -np.einsum("nkj,nkj->nk", u, q) - self.margin
        return -u, c

    def assign_regions(self, points, preferred=None) -> np.ndarray:
        """(N,) int: a region holding each point (``preferred`` where it does), -1 if none."""
        inside = self.in_regions(points)
        first = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
        if preferred is None:
            return first
        pref = np.asarray(preferred, dtype=np.int64)
        ok = (pref >= 0) & inside[np.arange(len(pref)), np.clip(pref, 0, None)]
        return np.where(ok, pref, first)

    def regions_towards(self, points, targets, region) -> np.ndarray:
        """(N,) int: ``region``, except for a robot whose target lies outside its region: a region holding both.

        A robot in the overlap of two eroded regions whose target (a parking
        slot, a detour point) lies in the other one would otherwise have its
        cell clipped to a region that the target is not in. Any eroded region
        holding the robot is a valid base polygon (the cell stays in the free
        space), so the choice leaves the guarantee untouched.

        Parameters
        ----------
        points, targets : (N, 2) array, m
        region : (N,) int array
            Each robot's region (the router's leg region).
        """
        reg = np.asarray(region, dtype=np.int64)
        aim = self.in_regions(targets)
        keep = (reg >= 0) & aim[np.arange(len(reg)), np.clip(reg, 0, None)]
        if keep.all():
            return reg
        rows = np.flatnonzero(~keep)
        both = self.in_regions(np.asarray(points, dtype=float)[rows]) & aim[rows]
        moved = both.any(axis=1)
        out = reg.copy()
        out[rows[moved]] = np.argmax(both[moved], axis=1)
        return out

    def base_polygons(self, points, region_index=None) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot convex starting polygons for :func:`bvcnav.compute_cells`.

        Parameters
        ----------
        points : (N, 2) array, m
        region_index : (N,) int array, optional
            Region of each robot (default: the first eroded region holding it).
            A robot outside its region gets the first region that holds it.

        Returns
        -------
        vertices : (V, 2) array, m; offsets : (N + 1,) int64 (CSR; empty for a
        robot in no region)
        """
        p = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
        reg = self.assign_regions(p, region_index)
        hp_n, hp_c = self.obstacle_halfplanes(p)
        count = np.where(reg >= 0, self._reg_count[np.clip(reg, 0, None)], 0) + hp_c.shape[1]
        cap = np.zeros(len(p) + 1, dtype=np.int64)
        cap[1:] = np.cumsum(count)
        out = np.empty((int(cap[-1]), 2))
        counts = _base_kernel(
            self._reg_vertices,
            self._reg_start,
            self._reg_count,
            reg.astype(np.int64),
            np.ascontiguousarray(hp_n),
            np.ascontiguousarray(hp_c),
            cap,
            out,
        )
        offsets = np.zeros(len(p) + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(counts)
        starts = np.repeat(cap[:-1], counts)
        local = np.arange(int(offsets[-1])) - np.repeat(offsets[:-1], counts)
        return out[starts + local], offsets

    def violations(self, points, tol: float = INSIDE_TOL) -> np.ndarray:
        """(N,) bool: centre outside every eroded region or within ``margin`` of an obstacle.

        With ``margin = r_s`` this checks the whole robot disc.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        bad = ~self.in_regions(p, tol).any(axis=1)
        if self.obstacles:
            dist, _ = self.obstacle_distances(p)
            bad |= (dist < self.margin - tol).any(axis=1)
        return np.asarray(bad, dtype=bool)

    def count_violations(self, points, tol: float = INSIDE_TOL) -> int:
        """Number of robots violating the workspace (see :meth:`violations`)."""
        return int(self.violations(points, tol).sum())


def uses_workspace_model(scenario) -> bool:
    """Whether a scenario needs :class:`Workspace` (regions, obstacles or erosion)."""
    return bool(
        getattr(scenario, "regions", None)
        or getattr(scenario, "obstacles", None)
        or (getattr(scenario, "erode", False) and scenario.workspace is not None)
    )


def open_plane_region(scenario) -> np.ndarray:
    """The box that stands for the open plane around obstacles without a workspace, (4, 2) CCW, m.

    It holds every start, goal and obstacle vertex with a margin of
    ``max(extent, 10 r_s, 1 m)`` on each side (``extent``: the larger side of
    their bounding box): cells are clipped to it like the open plane's box of
    :func:`bvcnav.cells.open_plane_bounds`, and routes around the obstacles
    have room on every side.
    """
    pts = np.concatenate([np.asarray(scenario.starts), np.asarray(scenario.goals), *scenario.obstacles])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = max(float((hi - lo).max()), 10 * float(scenario.safety_radius), 1.0)
    lo, hi = lo - margin, hi + margin
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def workspace_of(scenario) -> Workspace | None:
    """The :class:`Workspace` of a scenario, or None for Guo & Zuo's convex / open workspace.

    Regions are ``scenario.regions`` or the convex ``scenario.workspace``;
    the margin is ``r_s`` when ``scenario.erode`` is set.
    """
    if not uses_workspace_model(scenario):
        return None
    if scenario in _MODELS:  # built once per scenario (validation, router, world, pictures)
        return _MODELS[scenario]
    if scenario.regions:
        regions = scenario.regions
    elif scenario.workspace is not None:
        regions = (scenario.workspace,)
    else:  # obstacles in the open plane
        regions = (open_plane_region(scenario),)
    margin = scenario.safety_radius if scenario.erode else 0.0
    ws = Workspace.build(regions, scenario.obstacles or (), margin)
    _MODELS[scenario] = ws
    return ws


#: The Workspace of each scenario (immutable, so shared by every user of the scenario).
_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
