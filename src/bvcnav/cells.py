"""Buffered Voronoi cells for all robots at once.

For positions ``p_1..p_N`` and safety radius ``r_s`` the buffered Voronoi cell
of robot ``i`` is (spec eq. 6, Zhou et al. 2017)::

    BVC_i = P ∩ { p : (p - (p_i + p_j)/2)^T (p_j - p_i) + r_s ||p_j - p_i|| <= 0, all j != i }

In coordinates relative to ``p_i`` with ``n_ij = (p_j - p_i)/||p_j - p_i||``
each constraint is ``n_ij . x <= ||p_j - p_i||/2 - r_s``. Only Voronoi
neighbours can bound the cell (see :mod:`bvcnav.geometry.neighbours`), so the
kernel clips the workspace polygon ``P`` by the half-planes of those neighbours
only: O(N log N) per step instead of the spec's O(N^2).

Numerical guard: cells are built with ``r_s + numerical_margin`` (default
1e-9 m). Rounding then can never let two robots drift below ``2 r_s`` over
thousands of steps (the background note measured this failure without it).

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

from .geometry.neighbours import voronoi_neighbours
from .geometry.polygon import as_convex_polygon, clip_buffer, closest_point
from .threads import n_chunks

__all__ = [
    "Cells",
    "compute_cells",
    "buffered_voronoi_cells",
    "closest_points",
    "open_plane_bounds",
    "NUMERICAL_MARGIN",
]

#: Extra buffer (m) added to r_s when building cells; see the module docstring.
NUMERICAL_MARGIN = 1e-9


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
    points : (N, 2) array, m
    targets : (N, 2) array, m, optional

    Returns
    -------
    (4, 2) CCW box polygon, m
    """
    p = np.ascontiguousarray(points, dtype=float)
    t = p if targets is None else np.ascontiguousarray(targets, dtype=float)
    lo, hi = _extent_kernel(p, t)
    margin = max(float((hi - lo).max()), 1.0)
    lo = lo - margin
    hi = hi + margin
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


@njit(cache=True, inline="always")  # inlined: a call would pay reference counting per robot
def _clip_cell(i, points, nb_ptr, nb_idx, base, base_start, base_count, radius, o, out, buf):
    """Clip robot i's base polygon by every neighbour's buffered half-plane.

    Robot i starts from ``base[base_start[i]:base_start[i] + base_count[i]]``
    (CCW, convex; robots may share one polygon), in coordinates relative to
    ``p_i``. Writes the cell to ``out[o:]`` and returns its vertex
    count (0 = empty). ``buf`` is a scratch parity buffer (2, 3, >= 2 (degree + base) + 2).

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
    room = m + nb_ptr[i + 1] - nb_ptr[i]
    for e in range(nb_ptr[i], nb_ptr[i + 1]):
        j = nb_idx[e]
        dx = points[j, 0] - px
        dy = points[j, 1] - py
        dist = np.sqrt(dx * dx + dy * dy)
        if dist == 0.0:  # coincident robots: no separating half-plane
            m = 0
            break
        nx = dx / dist
        ny = dy / dist
        c = 0.5 * dist - radius
        q = clip_buffer(buf, src, m, nx, ny, c)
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
def _cells_kernel(points, nb_ptr, nb_idx, base, base_start, base_count, radius, out):
    """All cells, one thread, written densely into ``out``; returns the (N + 1,) offsets."""
    n = points.shape[0]
    buf = np.empty((2, 3, _scratch_size(nb_ptr, base_count)))
    offsets = np.zeros(n + 1, dtype=np.int64)
    o = 0
    for i in range(n):
        o += _clip_cell(i, points, nb_ptr, nb_idx, base, base_start, base_count, radius, o, out, buf)
        offsets[i + 1] = o
    return offsets


@njit(cache=True, parallel=True)
def _cells_kernel_threaded(points, nb_ptr, nb_idx, base, base_start, base_count, radius, out, cap_ptr, chunks):
    """:func:`_cells_kernel` over ``chunks`` contiguous blocks of robots, one per thread.

    Each block is written densely from its capacity start ``cap_ptr[first robot]``;
    the blocks are then moved down into one dense array (forward, in place).
    """
    n = points.shape[0]
    size = _scratch_size(nb_ptr, base_count)
    counts = np.zeros(n, dtype=np.int64)
    for c in prange(chunks):
        buf = np.empty((2, 3, size))
        o = cap_ptr[c * n // chunks]
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            counts[i] = _clip_cell(i, points, nb_ptr, nb_idx, base, base_start, base_count, radius, o, out, buf)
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


def _as_positions(positions) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions: expected an (N, 2) array, got shape {p.shape}")
    if len(p) == 0:
        raise ValueError("positions: need at least one robot")
    if not np.all(np.isfinite(p)):
        raise ValueError("positions: must be finite (got NaN or inf)")
    return p


def compute_cells(
    positions,
    safety_radius: float,
    workspace=None,
    *,
    bounds: np.ndarray | None = None,
    numerical_margin: float = NUMERICAL_MARGIN,
    neighbours: str = "auto",
    base_polygons: tuple[np.ndarray, np.ndarray] | None = None,
    neighbour_graph: tuple[np.ndarray, np.ndarray] | None = None,
) -> Cells:
    """Buffered Voronoi cells of all robots, packed for the batched kernels.

    Parameters
    ----------
    positions : (N, 2) array_like, m
    safety_radius : float, m
        ``r_s``; robots in their own cells stay ``>= 2 r_s`` apart.
    workspace : (M, 2) array_like, optional
        Convex polygon ``P`` (CCW or CW). ``None`` means the open plane.
    bounds : (M, 2) array, optional
        Clipping polygon (CCW, convex) used when ``workspace`` is None; default
        :func:`open_plane_bounds` of the positions.
    numerical_margin : float, m
        Added to ``r_s`` when building the cells.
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
        ``neighbours``.

    Returns
    -------
    Cells
    """
    p = _as_positions(positions)
    if not np.isfinite(safety_radius) or safety_radius < 0:
        raise ValueError(f"safety_radius: expected a finite number >= 0, got {safety_radius}")
    n = len(p)
    if base_polygons is not None:
        base = np.ascontiguousarray(base_polygons[0], dtype=float)
        base_ptr = np.asarray(base_polygons[1], dtype=np.int64)
        if base_ptr.shape != (n + 1,):
            raise ValueError(f"base_polygons: expected offsets of shape ({n + 1},), got {base_ptr.shape}")
        base_start = np.ascontiguousarray(base_ptr[:-1])
        base_count = np.diff(base_ptr)
    else:
        if workspace is not None:
            base = np.asarray(as_convex_polygon(workspace, "workspace"), dtype=float)
        elif bounds is not None:
            base = np.asarray(bounds, dtype=float)
        else:
            base = open_plane_bounds(p)
        base = np.ascontiguousarray(base)
        base_start = np.zeros(n, dtype=np.int64)  # every robot shares one polygon
        base_count = np.full(n, len(base), dtype=np.int64)
    if neighbour_graph is None:
        nb_ptr, nb_idx = voronoi_neighbours(p, neighbours)
    else:
        nb_ptr, nb_idx = (np.asarray(a, dtype=np.int64) for a in neighbour_graph)
    cap_ptr = np.zeros(n + 1, dtype=np.int64)  # room for every robot's worst case
    cap_ptr[1:] = np.cumsum(base_count + np.diff(nb_ptr))
    out = np.empty((int(cap_ptr[-1]), 2))
    args = (p, nb_ptr, nb_idx, base, base_start, base_count, float(safety_radius + numerical_margin), out)
    chunks = n_chunks(n)
    offsets = _cells_kernel(*args) if chunks == 1 else _cells_kernel_threaded(*args, cap_ptr, chunks)
    out.resize((int(offsets[-1]), 2), refcheck=False)  # shrink in place: no copy, no views exist
    return Cells(out, offsets, nb_ptr, nb_idx)


def buffered_voronoi_cells(
    positions,
    safety_radius: float,
    workspace=None,
    *,
    numerical_margin: float = NUMERICAL_MARGIN,
) -> list[np.ndarray]:
    """Buffered Voronoi cells (spec eq. 6) of all robots.

    Parameters
    ----------
    positions : (N, 2) array_like, m
        Robot positions; should be collision-free (pairwise >= 2 r_s).
    safety_radius : float, m
        ``r_s`` >= 0.
    workspace : (M, 2) array_like, optional
        Convex polygon, CCW or CW. ``None`` means the open plane; the cells
        are then clipped to :func:`open_plane_bounds` (the robots' bounding box
        grown by ``max(extent, 1 m)`` on every side).
    numerical_margin : float, m
        Cells are built with ``r_s + numerical_margin`` (default 1e-9 m).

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
    return compute_cells(positions, safety_radius, workspace, numerical_margin=numerical_margin).as_list()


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
    targets : (N, 2) array, m

    Returns
    -------
    points : (N, 2) array, m; NaN rows for empty cells
    inside : (N,) bool, whether the target already lies in the cell
    """
    t = np.ascontiguousarray(targets, dtype=float)
    out = np.empty_like(t)
    inside = _closest_points_kernel(cells.vertices, cells.offsets, t, out)
    return out, inside
