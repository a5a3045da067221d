"""Buffered Voronoi cells for all robots at once.

For positions ``p_1..p_N`` and safety radius ``r_s`` the buffered Voronoi cell
of robot ``i`` is (Guo & Zuo eq. 6; Zhou et al. 2017)::

    BVC_i = P ∩ { p : (p - (p_i + p_j)/2)^T (p_j - p_i) + r_s ||p_j - p_i|| <= 0, all j != i }

In coordinates relative to ``p_i`` with ``n_ij = (p_j - p_i)/||p_j - p_i||``
each constraint is ``n_ij . x <= ||p_j - p_i||/2 - r_s``. Only Voronoi
neighbours can bound the cell (see :mod:`bvcnav.geometry.neighbours`), so the
kernel clips the workspace polygon ``P`` by the half-planes of those neighbours
only: O(N log N) per step instead of Guo & Zuo's O(N^2).

Numerical guard: cells are built with ``r_s + m`` where the margin ``m`` is
``numerical_margin`` (default 1e-9 m) or, for large coordinates, a rounding
floor (:func:`effective_margin`). Rounding then can never let two robots drift
below ``2 r_s`` over thousands of steps (the background note measured this
failure without it).

Large coordinates. The kernel works in a local frame: the reference point
``c`` (the centre of the clipping region, rounded to an integer, so that
``p - c`` is exact for a cluster far from the origin) is subtracted from the
positions and the clipping polygons, and the cell vertices are translated back
at the end. Lemma 1 holds for the cells of *any* configuration, in particular
the local one, so only the roundings that put a point into global float64
coordinates can move it out of its exact cell. Let ``M`` be the largest
``|coordinate|`` of the positions and clipping polygons and ``u = ulp(M)``
(``np.spacing``); a rounded result of magnitude ``<= 2 M`` is off by
``<= u`` (``<= u/2`` below ``M``). A robot's next position goes through at most
three such roundings per coordinate: the vertex translated back (``v + c``),
the closest point on an edge (``v_k + lambda e_k``) or the capped step
(``p + s d``), and a caller's own ``p + v dt`` after
:func:`bvcnav.safe_velocities`: ``<= 1.5 u`` per coordinate, ``<= 2.2 u`` in
norm. The arithmetic inside the local frame is relative to each robot (offsets
to ``p_i``) and adds a few ulps of the cell's size, ``<= 4 u`` more. Two
robots each off by ``e`` from cells ``2 (r_s + m)`` apart stay ``>= 2 r_s``
apart when ``m >= e``; so ``m >= 6.2 u`` suffices and the floor is
``ROUNDING_ULPS = 16`` ulps, 2.5 times that. Coordinates are refused
(``ValueError`` naming ``positions``) when the floor exceeds
``MAX_MARGIN_FRACTION = 1e-3`` of ``r_s``: at ``r_s = 0.2`` m anything below
``2^36`` m (6.9e10 m) is accepted, e.g. 1e9 m with a 1.9e-6 m margin, and
1e12 m (ulp 1.2e-4 m) is refused. UTM coordinates (1e7 m) get a 3e-8 m margin.

Empty cells: a cell is empty only when the configuration is not
collision-free (two robots closer than ``2 (r_s + margin)``, or one robot
outside ``P`` by more than its clearance). A cell with fewer than 3 vertices or
no area is reported as empty (``counts[i] == 0``); controllers keep such a robot
where it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from .geometry.clipping import clip_buffer, closest_point
from .geometry.neighbours import _voronoi_neighbours, binding_candidates
from .geometry.polygon import as_convex_polygon
from .threads import n_chunks
from .tolerances import NUMERICAL_MARGIN
from .validation import as_points, as_polygon, check_csr, check_nonnegative, check_offsets, max_abs

__all__ = [
    "Cells",
    "compute_cells",
    "buffered_voronoi_cells",
    "closest_points",
    "open_plane_bounds",
    "effective_margin",
    "max_safe_coordinate",
    "checked_cells",
    "as_radii",
    "NUMERICAL_MARGIN",
    "ROUNDING_ULPS",
    "MAX_MARGIN_FRACTION",
]

#: Rounding floor of the margin, in ulps of the largest coordinate (derived in the module docstring).
ROUNDING_ULPS = 16
#: Coordinates whose rounding floor would exceed this fraction of r_s are refused.
MAX_MARGIN_FRACTION = 1e-3


@dataclass(frozen=True, eq=False)
class Cells:
    """Buffered Voronoi cells of all robots, packed (CSR layout).

    Attributes
    ----------
    vertices : (V, 2) float array, m
        All cells' vertices, CCW within each cell.
    offsets : (N + 1,) int64 array
        Cell ``i`` is ``vertices[offsets[i]:offsets[i + 1]]``.
    neighbour_ptr, neighbour_idx : int64 arrays
        The candidate-neighbour CSR used to build the cells (a superset of the
        Voronoi neighbours); also used for O(N) separation checks.
    """

    vertices: np.ndarray
    offsets: np.ndarray
    neighbour_ptr: np.ndarray
    neighbour_idx: np.ndarray

    @property
    def n_robots(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> np.ndarray:
        """(N,) number of vertices per cell (0 means empty)."""
        return np.diff(self.offsets)

    def cell(self, i: int) -> np.ndarray:
        """Vertices ``(K_i, 2)`` of robot ``i``'s cell, CCW."""
        return self.vertices[self.offsets[i] : self.offsets[i + 1]]

    def as_list(self) -> list[np.ndarray]:
        """All cells as a list of ``(K_i, 2)`` arrays."""
        return np.split(self.vertices, self.offsets[1:-1])


@njit(cache=True)
def _extent_kernel(points, targets):
    """Bounding box of the points and of every disc D(target_i, |target_i - p_i|)."""
    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for i in range(points.shape[0]):
        dx = targets[i, 0] - points[i, 0]
        dy = targets[i, 1] - points[i, 1]
        r = np.sqrt(dx * dx + dy * dy)
        for a in range(2):
            lo[a] = min(lo[a], points[i, a], targets[i, a] - r)
            hi[a] = max(hi[a], points[i, a], targets[i, a] + r)
    return lo, hi


def open_plane_bounds(points: np.ndarray, targets: np.ndarray | None = None) -> np.ndarray:
    """The clipping box used when there is no workspace.

    The box holds every robot with a margin of ``max(extent, 1 m)`` on each
    side, where ``extent`` is the larger side of the robots' bounding box. When
    ``targets`` are given it also holds every disc
    ``D(target_i, ||target_i - p_i||)``: the closest point of cell ``i`` to its
    target lies in that disc, so controller results do not depend on the box.

    Parameters
    ----------
    points : (N, 2) array_like, m
    targets : (N, 2) array_like, m, optional

    Returns
    -------
    (4, 2) CCW box polygon, m
    """
    p = as_points(points, "points", min_rows=1)
    t = p if targets is None else as_points(targets, "targets", len(p))
    lo, hi = _extent_kernel(p, t)
    margin = max(float((hi - lo).max()), 1.0)
    lo = lo - margin
    hi = hi + margin
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


@njit(cache=True, inline="always")  # inlined: a call would pay reference counting per robot
def _clip_cell(i, points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, o, out, buf, planes):
    """Clip robot i's base polygon by every neighbour's buffered half-plane.

    Robot i starts from ``base[base_start[i]:base_start[i] + base_count[i]]``
    (CCW, convex; robots may share one polygon), in coordinates relative to
    ``p_i``. Writes the cell to ``out[o:]`` and returns its vertex
    count (0 = empty). ``buf`` is a scratch parity buffer (2, 3, >= 2 (degree + base) + 2),
    ``planes`` a scratch (4, >= degree) for the neighbours' half-planes ``(n_x, n_y, c, d)``.

    Neighbour j's half-plane is ``n_ij . x <= d/2 - ((r_i + r_j)/2 + margin)
    + t_ij (d - r_i - r_j)`` (module docstring); ``tilt`` holds the per-robot
    weights, or is empty for the unweighted rule (``t_ij = 0``).

    A convex polygon gains at most one vertex per clip, so a cell has at most
    base + degree vertices (its room in ``out``). A polygon that rounding made a
    hair non-convex could gain more; such a cell is reported empty (the robot
    stays put, which is always safe) instead of overrunning the buffers.
    """
    px = points[i, 0]
    py = points[i, 1]
    b0 = base_start[i]
    m = base_count[i]
    src = 0
    for k in range(m):
        buf[0, 0, k] = base[b0 + k, 0] - px
        buf[0, 1, k] = base[b0 + k, 1] - py
    e0 = nb_ptr[i]
    deg = nb_ptr[i + 1] - e0
    room = m + deg
    # Every neighbour's half-plane first, in a loop without unpredictable branches: the square
    # roots and divisions of successive neighbours then overlap instead of waiting behind the
    # clipping's mispredicted branches (the same arithmetic, so the same cells bit for bit).
    ri = radii[i]
    for e in range(deg):
        j = nb_idx[e0 + e]
        dx = points[j, 0] - px
        dy = points[j, 1] - py
        dist = np.sqrt(dx * dx + dy * dy)
        div = dist if dist != 0.0 else 1.0  # coincident robots are refused below
        rj = radii[j]
        # equal radii: 0.5 * (r + r) == r exactly, so this is bit for bit the classic 0.5 d - (r_s + m)
        c = 0.5 * dist - (0.5 * (ri + rj) + margin)
        if tilt.shape[0] != 0:  # weighted split (a_ij - 1/2) * slack; t_ji == -t_ij exactly
            wi = tilt[i]
            wj = tilt[j]
            c += (wi - wj) / (2.0 * (wi + wj)) * (dist - (ri + rj))
        planes[0, e] = dx / div
        planes[1, e] = dy / div
        planes[2, e] = c
        planes[3, e] = dist
    for e in range(deg):
        if planes[3, e] == 0.0:  # coincident robots: no separating half-plane
            m = 0
            break
        q = clip_buffer(buf, src, m, planes[0, e], planes[1, e], planes[2, e])
        if q < 0:  # neighbour j does not bound the polygon
            continue
        m = q
        src = 1 - src
        if m == 0 or m > room:  # empty, or not convex any more (see above)
            m = 0
            break
    # Drop repeated vertices produced by clipping through a vertex (in place,
    # relative to p_i, where the buffer is hot), then check the area.
    scale = 0.0
    for k in range(m):
        s = abs(buf[src, 0, k]) + abs(buf[src, 1, k])
        if s > scale:
            scale = s
    tol = 1e-12 * (1.0 + scale)
    q = 0
    for k in range(m):
        x = buf[src, 0, k]
        y = buf[src, 1, k]
        if q > 0 and abs(x - buf[src, 0, q - 1]) <= tol and abs(y - buf[src, 1, q - 1]) <= tol:
            continue
        buf[src, 0, q] = x
        buf[src, 1, q] = y
        q += 1
    if q > 1 and abs(buf[src, 0, 0] - buf[src, 0, q - 1]) <= tol and abs(buf[src, 1, 0] - buf[src, 1, q - 1]) <= tol:
        q -= 1
    area = 0.0  # twice the signed area
    for k in range(q):
        k2 = k + 1 if k + 1 < q else 0
        area += buf[src, 0, k] * buf[src, 1, k2] - buf[src, 0, k2] * buf[src, 1, k]
    if q < 3 or area <= 1e-24 * (1.0 + scale * scale):
        return 0
    for k in range(q):
        out[o + k, 0] = buf[src, 0, k] + px
        out[o + k, 1] = buf[src, 1, k] + py
    return q


@njit(cache=True)
def _scratch_size(nb_ptr, base_count):
    """Vertex slots of the clip buffer: twice the largest base + degree (see :func:`_clip_cell`), + 2."""
    maxdeg = 0
    for i in range(base_count.shape[0]):
        d = nb_ptr[i + 1] - nb_ptr[i] + base_count[i]
        if d > maxdeg:
            maxdeg = d
    return 2 * maxdeg + 2


@njit(cache=True)
def _cells_kernel(points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, out):
    """All cells, one thread, written densely into ``out``; returns the (N + 1,) offsets."""
    n = points.shape[0]
    size = _scratch_size(nb_ptr, base_count)
    buf = np.empty((2, 3, size))
    planes = np.empty((4, size))
    offsets = np.zeros(n + 1, dtype=np.int64)
    o = 0
    for i in range(n):
        o += _clip_cell(
            i, points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, o, out, buf, planes
        )
        offsets[i + 1] = o
    return offsets


@njit(cache=True, parallel=True)
def _cells_kernel_threaded(
    points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, out, cap_ptr, chunks
):
    """:func:`_cells_kernel` over ``chunks`` contiguous blocks of robots, one per thread.

    Each block is written densely from its capacity start ``cap_ptr[first robot]``;
    the blocks are then moved down into one dense array (forward, in place).
    """
    n = points.shape[0]
    size = _scratch_size(nb_ptr, base_count)
    counts = np.zeros(n, dtype=np.int64)
    for c in prange(chunks):
        buf = np.empty((2, 3, size))
        planes = np.empty((4, size))
        o = cap_ptr[c * n // chunks]
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            counts[i] = _clip_cell(
                i, points, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, o, out, buf, planes
            )
            o += counts[i]
    offsets = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        offsets[i + 1] = offsets[i] + counts[i]
    for c in range(chunks):  # offsets <= capacity starts, so a forward copy is safe
        lo = c * n // chunks
        src = cap_ptr[lo]
        dst = offsets[lo]
        for k in range(offsets[(c + 1) * n // chunks] - dst):
            out[dst + k, 0] = out[src + k, 0]
            out[dst + k, 1] = out[src + k, 1]
    return offsets


def effective_margin(max_coordinate: float, numerical_margin: float = NUMERICAL_MARGIN) -> float:
    """The margin (m) cells are actually built with: ``numerical_margin`` or the rounding floor.

    ``max(numerical_margin, ROUNDING_ULPS * ulp(max_coordinate))``; see the
    module docstring for the derivation of :data:`ROUNDING_ULPS`.

    Parameters
    ----------
    max_coordinate : float, m
        Largest ``|coordinate|`` of the positions and the clipping polygon(s).
    numerical_margin : float, m

    Returns
    -------
    float, m
    """
    return max(float(numerical_margin), ROUNDING_ULPS * float(np.spacing(abs(float(max_coordinate)))))


def max_safe_coordinate(safety_radius: float) -> float:
    """Largest ``|coordinate|`` (m) :func:`compute_cells` accepts for ``safety_radius`` (inf for r_s = 0).

    The rounding floor ``ROUNDING_ULPS * ulp(x)`` must stay within
    ``MAX_MARGIN_FRACTION * r_s``; ``ulp`` is constant on ``[2^e, 2^(e+1))``,
    so the bound is a power of two. At r_s = 0.2 m it is 2^36 m (6.9e10 m).
    """
    if safety_radius <= 0:
        return np.inf
    ulp = MAX_MARGIN_FRACTION * safety_radius / ROUNDING_ULPS  # largest admissible spacing
    e = int(np.floor(np.log2(ulp)))  # spacing(x) = 2^(exponent(x) - 52) <= 2^e
    return float(2.0 ** (e + 53))


def _check_scale(m: float, safety_radius: float, name: str) -> None:
    """Refuse coordinates whose float64 rounding could eat a noticeable part of the buffer."""
    limit = max_safe_coordinate(safety_radius)
    if m >= limit:
        raise ValueError(
            f"{name}: coordinates up to {m:.3g} m are too large for safety radius {safety_radius:g} m in float64 "
            f"(rounding {np.spacing(m):.2g} m); expected |coordinates| < {limit:.3g} m: translate the scene nearer "
            "the origin"
        )


@njit(cache=True)
def _bad_polygon(vertices, offsets):
    """First polygon of a CSR set with >= 3 vertices and non-positive signed area (-1: none)."""
    for i in range(offsets.shape[0] - 1):
        a = offsets[i]
        k = offsets[i + 1] - a
        if k < 3:
            continue
        area = 0.0
        x0 = vertices[a, 0]
        y0 = vertices[a, 1]
        for q in range(1, k - 1):  # fan from the first vertex, relative to it (no cancellation)
            area += (vertices[a + q, 0] - x0) * (vertices[a + q + 1, 1] - y0) - (vertices[a + q + 1, 0] - x0) * (
                vertices[a + q, 1] - y0
            )
        if not area > 0.0:
            return i
    return -1


def _clipping_polygons(p, n, workspace, bounds, base_polygons):
    """(base vertices, base_start, base_count, name): the polygon each robot's cell is clipped from."""
    if base_polygons is not None:
        if not isinstance(base_polygons, tuple | list) or len(base_polygons) != 2:
            raise ValueError("base_polygons: expected a pair (vertices (V, 2), offsets (N + 1,))")
        if len(base_polygons[0]) == 0:
            base = np.zeros((0, 2))
        else:
            base = as_points(base_polygons[0], "base_polygons: vertices")
        base_ptr = check_offsets(base_polygons[1], n, len(base), "base_polygons")
        bad = _bad_polygon(base, base_ptr)
        if bad >= 0:
            raise ValueError(
                f"base_polygons: expected convex counter-clockwise polygons, polygon {bad} is clockwise or degenerate"
            )
        return base, np.ascontiguousarray(base_ptr[:-1]), np.diff(base_ptr), "base_polygons"
    if workspace is not None:
        as_points(workspace, "workspace")  # refuses complex input before as_convex_polygon would truncate it
        base, name = np.ascontiguousarray(as_convex_polygon(workspace, "workspace"), dtype=float), "workspace"
    elif bounds is not None:
        base, name = as_polygon(bounds, "bounds"), "bounds"
    else:
        base, name = open_plane_bounds(p), "positions"
    # every robot shares one polygon
    return base, np.zeros(n, dtype=np.int64), np.full(n, len(base), dtype=np.int64), name


def compute_cells(
    positions,
    safety_radius: float | np.ndarray,
    workspace=None,
    *,
    bounds: np.ndarray | None = None,
    numerical_margin: float = NUMERICAL_MARGIN,
    neighbours: str = "auto",
    base_polygons: tuple[np.ndarray, np.ndarray] | None = None,
    neighbour_graph: tuple[np.ndarray, np.ndarray] | None = None,
    weights=None,
) -> Cells:
    """Buffered Voronoi cells of all robots, packed for the batched kernels.

    Parameters
    ----------
    positions : (N, 2) array_like, m
        Any real dtype and memory layout; never modified.
    safety_radius : float or (N,) array_like, m
        ``r_s``, or one radius ``r_i`` per robot (a mixed fleet): robots in
        their own cells stay ``>= r_i + r_j`` apart (``2 r_s`` for one radius).
    workspace : (M, 2) array_like, optional
        Convex polygon ``P`` (CCW or CW). ``None`` means the open plane.
    bounds : (M, 2) array_like, optional
        Clipping polygon (convex, CCW; clockwise is refused) used when
        ``workspace`` is None; default :func:`open_plane_bounds` of the positions.
    numerical_margin : float, m
        Added to ``r_s`` when building the cells (finite, >= 0); raised to the
        rounding floor :func:`effective_margin` for large coordinates.
    neighbours : {"auto", "triangle", "qhull", "all_pairs"}
        Neighbour backend (:func:`bvcnav.geometry.voronoi_neighbours`); all
        give the same cells.
    base_polygons : (vertices (V, 2), offsets (N + 1,)), optional
        A convex CCW starting polygon per robot (CSR), replacing ``workspace``
        and ``bounds``: robot i's cell is clipped from
        ``vertices[offsets[i]:offsets[i + 1]]``. Used for non-convex
        workspaces (the convex region holding each robot) and obstacles.
    neighbour_graph : (ptr (N + 1,), idx (E,)), optional
        Precomputed candidate neighbours (CSR), e.g. from
        :class:`bvcnav.geometry.kinetic.KineticDelaunay`; must hold every Voronoi
        neighbour that can bound a cell inside the clipping region. Replaces
        ``neighbours``. With unequal radii or weights the candidates are
        completed (:func:`bvcnav.geometry.neighbours.binding_candidates`).
    weights : (N,) array_like, optional
        Positive per-robot weights (Pierson et al. 2020, weighted buffered
        Voronoi cells): robot i gets the share ``w_i / (w_i + w_j)`` of the
        pair's free gap ``d_ij - r_i - r_j`` instead of half. None or equal
        weights: the unweighted cells.

    Returns
    -------
    Cells

    Raises
    ------
    ValueError
        A malformed argument (the message names it), or coordinates beyond
        :func:`max_safe_coordinate` (``positions``).
    """
    args = (workspace, bounds, numerical_margin, neighbours, base_polygons, neighbour_graph, weights)
    prep = _prepared(positions, safety_radius, *args)
    p, radii, tilt, m, nb_ptr, nb_idx = prep.points, prep.radii, prep.tilt, prep.margin, prep.nb_ptr, prep.nb_idx
    n = len(p)
    clip = (p, prep.base, prep.base_start, prep.base_count, radii, m, tilt)
    out, offsets = _clip_all(nb_ptr, nb_idx, *clip)
    if (radii.min() != radii.max() or len(tilt)) and len(nb_idx) < n * (n - 1):
        # Pair-dependent shifts: a robot that is no Voronoi neighbour may still cut the cell
        # (bvcnav.geometry.neighbours.binding_candidates); one pass completes the candidates.
        ptr2, idx2 = binding_candidates(p, out, offsets, nb_ptr, nb_idx, radii, tilt, m)
        if len(idx2) > len(nb_idx):
            nb_ptr, nb_idx = ptr2, idx2
            out, offsets = _clip_all(nb_ptr, nb_idx, *clip)
    out.resize((int(offsets[-1]), 2), refcheck=False)  # shrink in place: no copy, no views exist
    if prep.centre is not None:
        out += prep.centre  # back to global coordinates: one rounding, <= ulp/2 per coordinate
    return Cells(out, offsets, nb_ptr, nb_idx)


@dataclass(frozen=True, eq=False)
class CellInputs:
    """Validated arguments of the cell kernels, in the local frame (module docstring).

    Attributes
    ----------
    points : (N, 2) float64, m
        Positions minus ``centre``.
    base, base_start, base_count
        Base polygons (local frame) and each robot's slice of them.
    radii : (N,) float64, m
    tilt : (N,) or (0,) float64
        Weights of the weighted rule, empty for the unweighted one.
    margin : float, m
        The effective margin (:func:`effective_margin`).
    nb_ptr, nb_idx : int64 arrays
        Candidate neighbours (CSR).
    centre : (2,) float64 or None
        The reference point subtracted, None when it is the origin.
    """

    points: np.ndarray
    base: np.ndarray
    base_start: np.ndarray
    base_count: np.ndarray
    radii: np.ndarray
    tilt: np.ndarray
    margin: float
    nb_ptr: np.ndarray
    nb_idx: np.ndarray
    centre: np.ndarray | None

    @property
    def pair_dependent(self) -> bool:
        """Unequal radii or weights: candidates beyond the Voronoi neighbours may cut a cell."""
        return bool(self.radii.min() != self.radii.max() or len(self.tilt))


def _prepared(
    positions, safety_radius, workspace, bounds, numerical_margin, neighbours, base_polygons, neighbour_graph, weights
) -> CellInputs:
    """Validate :func:`compute_cells`' arguments and move them into the local frame."""
    p = as_points(positions, "positions", min_rows=1)
    n = len(p)
    radii = as_radii(safety_radius, "safety_radius", n)
    tilt = _tilt(weights, n)
    margin = check_nonnegative(numerical_margin, "numerical_margin")
    r_min = float(radii.min())
    mp = max_abs(p)
    _check_scale(mp, r_min, "positions")
    base, base_start, base_count, base_name = _clipping_polygons(p, n, workspace, bounds, base_polygons)
    if neighbour_graph is not None:
        if not isinstance(neighbour_graph, tuple | list) or len(neighbour_graph) != 2:
            raise ValueError("neighbour_graph: expected a pair (ptr (N + 1,), idx (E,))")
        # (a robot listing itself is not refused: it gets an empty cell and stays put, which is safe;
        # finding it costs ~5x the range check)
        nb_ptr, nb_idx = check_csr(neighbour_graph[0], neighbour_graph[1], n, "neighbour_graph")
    # Local frame: subtract a reference point (the centre of the clipping region, rounded
    # to an integer so that p - c is exact for clustered scenes far from the origin).
    mb = max_abs(base) if len(base) else 0.0
    _check_scale(mb, r_min, base_name)
    m = effective_margin(max(mp, mb), margin)
    src = base if len(base) else p
    lo, hi = _extent_kernel(src, src)
    centre = np.round(0.5 * (lo + hi))
    shifted = bool(centre.any())
    if shifted:
        p = p - centre
        base = base - centre
    if neighbour_graph is None:
        nb_ptr, nb_idx = _voronoi_neighbours(p, neighbours)
    return CellInputs(p, base, base_start, base_count, radii, tilt, m, nb_ptr, nb_idx, centre if shifted else None)


def _clip_all(nb_ptr, nb_idx, p, base, base_start, base_count, radii, margin, tilt):
    """(out with room for every robot's worst case, offsets): every cell clipped by its candidates."""
    n = len(p)
    cap_ptr = np.zeros(n + 1, dtype=np.int64)
    cap_ptr[1:] = np.cumsum(base_count + np.diff(nb_ptr))
    out = np.empty((int(cap_ptr[-1]), 2))
    args = (p, nb_ptr, nb_idx, base, base_start, base_count, radii, margin, tilt, out)
    chunks = n_chunks(n)
    offsets = _cells_kernel(*args) if chunks == 1 else _cells_kernel_threaded(*args, cap_ptr, chunks)
    return out, offsets


def as_radii(safety_radius, name: str, n: int) -> np.ndarray:
    """Per-robot radii ``(n,)`` float64 from a scalar or an ``(n,)`` array_like (m, finite, >= 0).

    A scalar is broadcast; an array is copied only when it is not C-contiguous
    float64 already (never modified).
    """
    if np.ndim(safety_radius) == 0:
        return np.full(n, check_nonnegative(safety_radius, name))
    try:
        r = np.asarray(safety_radius)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number or an array of {n} numbers ({exc})") from None
    if r.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {r.dtype}")
    if r.shape != (n,):
        raise ValueError(f"{name}: expected a number or shape ({n},) (one per robot), got shape {r.shape}")
    r = np.ascontiguousarray(r, dtype=np.float64)
    bad = ~(np.isfinite(r) & (r >= 0))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{k}]: expected a finite number >= 0, got {r[k]}")
    return r


def _tilt(weights, n: int) -> np.ndarray:
    """Weights for the kernel: ``(n,)`` float64, or empty when absent or all equal (the unweighted rule)."""
    if weights is None:
        return np.zeros(0)
    w = as_radii(weights, "weights", n)
    if not (w > 0).all():
        k = int(np.flatnonzero(~(w > 0))[0])
        raise ValueError(f"weights[{k}]: expected a number > 0, got {w[k]}")
    return np.zeros(0) if w.min() == w.max() else w


def checked_cells(cells, name: str = "cells", n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validate a :class:`Cells` (for the kernels, which do not check bounds).

    Parameters
    ----------
    cells : Cells
    name : str
        Argument name used in error messages.
    n : int, optional
        Required number of robots.

    Returns
    -------
    vertices : (V, 2) float64 C-contiguous array; offsets : (N + 1,) int64
    """
    if not isinstance(cells, Cells):
        raise ValueError(f"{name}: expected a Cells (from compute_cells), got {type(cells).__name__}")
    nv = len(cells.vertices) if hasattr(cells.vertices, "__len__") else -1
    if nv == 0:
        vertices = np.zeros((0, 2))
    else:
        vertices = as_points(cells.vertices, f"{name}.vertices")
    m = len(cells.offsets) - 1 if np.ndim(cells.offsets) == 1 else -1
    if n is not None and m != n:
        raise ValueError(f"{name}: expected cells of {n} robots (one per row of positions), got {max(m, 0)}")
    offsets = check_offsets(cells.offsets, max(m, 0), len(vertices), f"{name}.offsets")
    return vertices, offsets


def buffered_voronoi_cells(
    positions,
    safety_radius: float | np.ndarray,
    workspace=None,
    *,
    numerical_margin: float = NUMERICAL_MARGIN,
    weights=None,
) -> list[np.ndarray]:
    """Buffered Voronoi cells (Guo & Zuo eq. 6) of all robots.

    Parameters
    ----------
    positions : (N, 2) array_like, m
        Robot positions; should be collision-free (pairwise >= 2 r_s, or
        ``>= r_i + r_j`` for per-robot radii).
    safety_radius : float or (N,) array_like, m
        ``r_s`` >= 0, or one radius per robot (:func:`compute_cells`).
    workspace : (M, 2) array_like, optional
        Convex polygon, CCW or CW. ``None`` means the open plane; the cells
        are then clipped to :func:`open_plane_bounds` (the robots' bounding box
        grown by ``max(extent, 1 m)`` on every side).
    numerical_margin : float, m
        Cells are built with ``r_s + numerical_margin`` (default 1e-9 m), or
        more for large coordinates (:func:`effective_margin`).
    weights : (N,) array_like, optional
        Per-robot weights (:func:`compute_cells`).

    Returns
    -------
    list of N arrays, each ``(K_i, 2)``, vertices in CCW order, m. An empty
    ``(0, 2)`` array means the cell is empty, which happens only if the
    configuration is not collision-free.

    Examples
    --------
    >>> import numpy as np
    >>> cells = buffered_voronoi_cells(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.5)
    >>> round(float(cells[0][:, 0].max()), 6)  # the bisector x = 1, moved back by r_s
    0.5
    """
    return compute_cells(
        positions, safety_radius, workspace, numerical_margin=numerical_margin, weights=weights
    ).as_list()


@njit(cache=True)
def _closest_points_kernel(vertices, offsets, targets, out):
    n = offsets.shape[0] - 1
    inside = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        a = offsets[i]
        k = offsets[i + 1] - a
        if k == 0:
            out[i, 0] = np.nan
            out[i, 1] = np.nan
            continue
        x, y, ins = closest_point(vertices, a, k, targets[i, 0], targets[i, 1])
        out[i, 0] = x
        out[i, 1] = y
        inside[i] = ins
    return inside


def closest_points(cells: Cells, targets) -> tuple[np.ndarray, np.ndarray]:
    """Point of each robot's cell closest to its target.

    Parameters
    ----------
    cells : Cells
    targets : (N, 2) array_like, m
        One row per cell.

    Returns
    -------
    points : (N, 2) float64 array, m; NaN rows for empty cells
    inside : (N,) bool, whether the target already lies in the cell
    """
    vertices, offsets = checked_cells(cells)
    t = as_points(targets, "targets", len(offsets) - 1)
    out = np.empty_like(t)
    inside = _closest_points_kernel(vertices, offsets, t, out)
    return out, inside
