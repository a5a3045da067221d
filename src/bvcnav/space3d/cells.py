"""Buffered Voronoi cells in 3D as half-space sets, for all robots at once.

For positions ``p_1..p_N`` in R^3, safety radius ``r_s`` and downwash factor
``c`` (robots are axis-aligned ellipsoids: radius ``r_s`` horizontally,
``c r_s`` vertically, as in Crazyswarm's planners), let ``S = diag(1, 1, 1/c)``
map the robots to balls of radius ``r_s``: ``q_i = S p_i``. Two ellipsoids
are disjoint exactly when ``||q_i - q_j|| >= 2 r_s``, so the buffered cells are
Zhou et al.'s (RA-L 2017, eq. 4) in ``q``-space::

    BVC_i = { q : n_ij . (q - q_i) <= ||q_j - q_i|| / 2 - r_s,  all j != i },
    n_ij  = (q_j - q_i) / ||q_j - q_i||

and Lemma 1 (points of cells i and j are >= 2 r_s apart in q-space) holds as
in 2D. Pulled back to real coordinates ``x = S^{-1} q`` each constraint stays a
half-space, ``(S n_ij) . (x - p_i) <= ||q_j - q_i|| / 2 - r_s``; it is stored
with a unit normal in real coordinates, relative to ``p_i`` (no cancellation
at large coordinates), so controllers work in real space with the Euclidean
metric. The workspace (a convex polyhedron ``W x <= w``, the robot *centres*
stay inside) adds its half-spaces to every cell.

Only Voronoi (Delaunay) neighbours in q-space bound the cell (erosion
distributes over intersection; :mod:`bvcnav.space3d.neighbours`).

Numerical guard (as in :mod:`bvcnav.cells`): the cells use ``r_s + m`` with
``m = max(1e-9 m, 16 ulp(max |x|)) * max(1, 1/c)`` in q-space, so rounding of
positions by ``m / max(1, 1/c)`` in real space cannot bring two robots below
``2 r_s`` in q-space. A cell that is empty (only in a configuration that is not
collision-free) keeps its robot in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cells import effective_margin
from ..tolerances import NUMERICAL_MARGIN
from .closest import SOLVED, closest_points_csr
from .neighbours import voronoi_neighbours_3d

__all__ = ["Cells3D", "buffered_cells_3d", "as_points_3d", "scale_z", "box_halfspaces"]


def as_points_3d(x, name: str, n: int | None = None) -> np.ndarray:
    """An ``(N, 3)`` array of finite real coordinates as a fresh C-contiguous float64 array.

    Raises
    ------
    ValueError
        Naming ``name``: non-real data, a wrong shape, NaN or inf.
    """
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected an array of real numbers ({exc})") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {a.dtype}")
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"{name}: expected an array of shape {want}, got shape {a.shape}")
    a = np.array(a, dtype=np.float64, order="C")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    return a


def scale_z(points: np.ndarray, downwash: float) -> np.ndarray:
    """``S p = (x, y, z / c)``: ellipsoids of vertical radius ``c r`` become balls of radius ``r``.

    Parameters
    ----------
    points : (..., 3) array, m
    downwash : float
        ``c > 0``.
    """
    q = np.array(points, dtype=float)
    q[..., 2] /= downwash
    return q


def box_halfspaces(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The box ``lo <= x <= hi`` as ``(A (6, 3), b (6,))`` with ``A x <= b``, unit normals."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    eye = np.eye(3)
    return np.vstack([eye, -eye]), np.concatenate([hi, -lo])


@dataclass(frozen=True, eq=False)
class Cells3D:
    """Buffered Voronoi cells of all robots in 3D, as CSR-packed half-spaces.

    Robot ``i``'s cell is ``{x : normals[e] . (x - positions[i]) <= offsets[e]}``
    for ``e`` in ``ptr[i]:ptr[i + 1]``.

    Attributes
    ----------
    positions : (N, 3) float array, m
    ptr : (N + 1,) int64 array
    normals : (M, 3) float array
        Unit normals in real coordinates.
    offsets : (M,) float array, m
        Distance from the robot to each bounding plane (negative: the robot is
        outside it, only in a configuration that is not collision-free).
    source : (M,) int64 array
        The neighbour robot of each half-space, -1 for a workspace face.
    neighbour_ptr, neighbour_idx : int64 arrays
        The candidate-neighbour CSR (a superset of the Voronoi neighbours in
        q-space); also used for O(N) separation checks.
    downwash : float
        ``c``: vertical radius factor.
    """

    positions: np.ndarray
    ptr: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    source: np.ndarray
    neighbour_ptr: np.ndarray
    neighbour_idx: np.ndarray
    downwash: float = 1.0

    @property
    def n_robots(self) -> int:
        return len(self.ptr) - 1

    def halfspaces(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot ``i``'s cell in global coordinates: ``(A (K, 3), b (K,))`` with ``A x <= b``."""
        lo, hi = self.ptr[i], self.ptr[i + 1]
        a = self.normals[lo:hi]
        return a.copy(), self.offsets[lo:hi] + a @ self.positions[i]

    def violation(self, points) -> np.ndarray:
        """(N,) largest ``a . (x_i - p_i) - h`` over robot ``i``'s half-spaces, m (<= 0: inside)."""
        x = as_points_3d(points, "points", self.n_robots) - self.positions
        rows = np.repeat(np.arange(self.n_robots), np.diff(self.ptr))
        v = np.einsum("ed,ed->e", self.normals, x[rows]) - self.offsets
        out = np.full(self.n_robots, -np.inf)
        np.maximum.at(out, rows, v)
        return out

    def closest_points(self, targets) -> tuple[np.ndarray, np.ndarray]:
        """Closest point of each cell to each target (exact QP, :mod:`bvcnav.space3d.closest`).

        Parameters
        ----------
        targets : (N, 3) array_like, m

        Returns
        -------
        points : (N, 3) float array, m
            The closest points (the robot's own position where ``ok`` is False).
        ok : (N,) bool array
            False for an empty cell.
        """
        g = as_points_3d(targets, "targets", self.n_robots) - self.positions
        out = np.zeros_like(g)
        status = np.zeros(self.n_robots, dtype=np.int64)
        closest_points_csr(self.ptr, self.normals, self.offsets, g, out, status)
        return self.positions + out, status == SOLVED

    def vertices(self, i: int, bounds=None) -> np.ndarray:
        """Vertices ``(V, 3)`` of robot ``i``'s cell (clipped to ``bounds``), for pictures and tests.

        Parameters
        ----------
        bounds : ((3,), (3,)) array_like, optional
            A box the cell is clipped to (needed when the cell is unbounded:
            no workspace); default the robot's position +- 1e3 m.

        Returns
        -------
        (V, 3) float array, m; empty when the cell is empty.
        """
        from scipy.spatial import HalfspaceIntersection, QhullError

        p = self.positions[i]
        lo, hi = (p - 1e3, p + 1e3) if bounds is None else (np.asarray(bounds[0]), np.asarray(bounds[1]))
        a, b = self.halfspaces(i)
        ba, bb = box_halfspaces(lo - p, hi - p)
        A = np.vstack([a, ba])
        h = np.concatenate([b - a @ p, bb])
        x, ok = _interior_point(A, h)
        if not ok:
            return np.zeros((0, 3))
        try:
            hs = HalfspaceIntersection(np.column_stack([A, -h]), x)
        except QhullError:
            return np.zeros((0, 3))
        return hs.intersections + p


def _interior_point(A: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, bool]:
    """Chebyshev centre of ``{x : A x <= h}`` (unit rows) by an LP; ok if its radius is > 1e-12."""
    from scipy.optimize import linprog

    norm = np.linalg.norm(A, axis=1)
    res = linprog(
        np.array([0.0, 0.0, 0.0, -1.0]),
        A_ub=np.column_stack([A, norm]),
        b_ub=h,
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    if res.status != 0 or res.x[3] <= 1e-12:
        return np.zeros(3), False
    return res.x[:3], True


def _pairs(ptr: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows = np.repeat(np.arange(len(ptr) - 1), np.diff(ptr))
    return rows, idx


def buffered_cells_3d(
    positions,
    safety_radius: float,
    *,
    downwash: float = 1.0,
    workspace: tuple | None = None,
    numerical_margin: float = NUMERICAL_MARGIN,
    neighbour_graph: tuple[np.ndarray, np.ndarray] | None = None,
) -> Cells3D:
    """Buffered Voronoi cells of every robot in 3D (half-space form).

    Parameters
    ----------
    positions : (N, 3) array_like, m
        Any real dtype or layout; never modified.
    safety_radius : float, m
        ``r_s``: horizontal radius of each robot.
    downwash : float
        ``c > 0``: vertical radius ``c r_s`` (1: spheres).
    workspace : (A (W, 3), b (W,)), optional
        Convex polyhedron ``A x <= b`` holding the robot centres; None: open space.
    numerical_margin : float, m
        Added to ``r_s`` (see the module docstring).
    neighbour_graph : (ptr, idx), optional
        A precomputed superset of the q-space Voronoi neighbours.

    Returns
    -------
    Cells3D

    Examples
    --------
    >>> import numpy as np
    >>> cells = buffered_cells_3d([[0.0, 0, 0], [1.0, 0, 0]], 0.2)
    >>> p, ok = cells.closest_points([[2.0, 0, 0], [-2.0, 0, 0]])
    >>> np.round(p[:, 0], 6).tolist(), ok.tolist()
    ([0.3, 0.7], [True, True])
    """
    p = as_points_3d(positions, "positions")
    r = float(safety_radius)
    if not (np.isfinite(r) and r >= 0):
        raise ValueError(f"safety_radius: expected a finite number >= 0, got {safety_radius!r}")
    c = float(downwash)
    if not (np.isfinite(c) and c > 0):
        raise ValueError(f"downwash: expected a finite number > 0, got {downwash!r}")
    n = len(p)
    big = float(np.abs(p).max()) if n else 0.0
    margin = effective_margin(big, numerical_margin) * max(1.0, 1.0 / c)
    q = scale_z(p, c)
    ptr, idx = voronoi_neighbours_3d(q) if neighbour_graph is None else neighbour_graph
    rows, cols = _pairs(ptr, idx)
    diff = q[cols] - q[rows]  # q_j - q_i
    d = np.sqrt(np.einsum("ed,ed->e", diff, diff))
    with np.errstate(invalid="ignore", divide="ignore"):
        n_q = diff / d[:, None]
    h_q = d / 2 - r - margin
    # Pull back to real coordinates: (S n) . (x - p_i) <= h_q, then normalise.
    a = n_q.copy()
    a[:, 2] /= c
    norm = np.linalg.norm(a, axis=1)
    dup = ~(d > 0)
    norm[dup] = 1.0
    normals = a / norm[:, None]
    offsets = h_q / norm
    normals[dup] = 0.0
    offsets[dup] = -1.0  # two robots at one spot: an infeasible row, the cell is empty
    source = cols.astype(np.int64)
    if workspace is not None:
        wa = np.asarray(workspace[0], dtype=float)
        wb = np.asarray(workspace[1], dtype=float)
        wn = np.linalg.norm(wa, axis=1)
        wa, wb = wa / wn[:, None], wb / wn
        k = len(wb)
        counts = np.diff(ptr)
        new_ptr = ptr + np.arange(n + 1, dtype=np.int64) * k
        # neighbour rows first, then the workspace faces, per robot
        pos_nb = np.arange(len(cols)) - np.repeat(ptr[:-1], counts) + np.repeat(new_ptr[:-1], counts)
        pos_ws = (new_ptr[:-1] + counts)[:, None] + np.arange(k)
        m = int(new_ptr[-1])
        all_n = np.empty((m, 3))
        all_h = np.empty(m)
        all_s = np.empty(m, dtype=np.int64)
        all_n[pos_nb], all_h[pos_nb], all_s[pos_nb] = normals, offsets, source
        all_n[pos_ws.ravel()] = np.tile(wa, (n, 1))
        all_h[pos_ws.ravel()] = (wb[None, :] - p @ wa.T).ravel()
        all_s[pos_ws.ravel()] = -1
        normals, offsets, source, cell_ptr = all_n, all_h, all_s, new_ptr
    else:
        cell_ptr = np.asarray(ptr, dtype=np.int64)
    p.setflags(write=False)
    return Cells3D(
        positions=p,
        ptr=cell_ptr,
        normals=np.ascontiguousarray(normals),
        offsets=np.ascontiguousarray(offsets),
        source=source,
        neighbour_ptr=np.asarray(ptr, dtype=np.int64),
        neighbour_idx=np.asarray(idx, dtype=np.int64),
        downwash=c,
    )
