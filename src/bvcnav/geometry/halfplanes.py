"""Batched half-plane form of packed buffered Voronoi cells.

Cell ``i`` with CCW vertices ``v_0..v_{m-1}`` is ``{p : A[i,k] . p <= b[i,k]}``
over its edges ``k < m``, with ``A[i,k]`` the outward unit normal of edge
``v_k -> v_{k+1}`` and ``b[i,k] = A[i,k] . v_k``. All robots share one padded
shape ``(N, K)``; ``mask[i,k]`` says whether row ``k`` is a real edge. Padded
rows hold ``A = (1, 0)`` and ``b = +inf`` (always satisfied, never zero, so a
solver's sparsity pattern does not change when the cell changes shape).

Everything here is vectorised over robots (no per-robot Python loop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cells import Cells, checked_cells
from ..tolerances import INSIDE_TOL
from ..validation import check_nonnegative, max_abs

__all__ = ["HalfPlanes", "cell_halfplanes", "inside_cells", "max_violation"]

#: Edges shorter than this (m) are dropped: their normal is meaningless and
#: the neighbouring edges already bound the cell there.
_MIN_EDGE = 1e-12


@dataclass(frozen=True, eq=False)
class HalfPlanes:
    """Padded half-planes ``A[i,k] . p <= b[i,k]`` of N cells.

    Attributes
    ----------
    A : (N, K, 2) float array
        Outward unit normals; padded rows are ``(1, 0)``.
    b : (N, K) float array, m
        Offsets; padded rows are ``+inf``.
    mask : (N, K) bool array
        Real rows.
    empty : (N,) bool array
        Cells with no usable half-plane (empty cells: the robot stays put).
    origin : (N, 2) float array, m, optional
        A reference point per cell (its first vertex) for :func:`max_violation`.
    b_local : (N, K) float array, m, optional
        ``b`` relative to ``origin``: ``A[i,k] . (p - origin[i]) <= b_local[i,k]``.
        Far from the coordinate origin (1e9 m) ``A . p - b`` loses digits to
        cancellation; the local form is accurate to the cell's own size.
    """

    A: np.ndarray
    b: np.ndarray
    mask: np.ndarray
    empty: np.ndarray
    origin: np.ndarray | None = None
    b_local: np.ndarray | None = None

    @property
    def n_rows(self) -> int:
        """K, the padded number of rows per cell."""
        return self.A.shape[1]


def cell_halfplanes(cells: Cells, k_max: int | None = None) -> HalfPlanes:
    """Half-plane form of every cell, padded to ``k_max`` rows.

    Parameters
    ----------
    cells : Cells
    k_max : int, optional
        Rows per cell; default the largest vertex count. Must be at least the
        largest vertex count.

    Returns
    -------
    HalfPlanes

    Examples
    --------
    >>> import numpy as np
    >>> from bvcnav import compute_cells
    >>> cells = compute_cells(np.array([[0.0, 0.0], [2.0, 0.0]]), 0.2)
    >>> hp = cell_halfplanes(cells)
    >>> bool(inside_cells(hp, np.array([[0.0, 0.0], [2.0, 0.0]])).all())
    True
    """
    vertices, offsets = checked_cells(cells)
    counts = np.diff(offsets)
    n = len(counts)
    kmax_needed = int(counts.max()) if n else 0
    if k_max is not None and (isinstance(k_max, bool) or not isinstance(k_max, int | np.integer)):
        raise ValueError(f"k_max: expected an integer, got {k_max!r}")
    k = kmax_needed if k_max is None else int(k_max)
    if k < kmax_needed:
        raise ValueError(f"k_max: expected at least the largest cell vertex count {kmax_needed}, got {k}")
    k = max(k, 1)
    A = np.zeros((n, k, 2))
    A[..., 0] = 1.0
    b = np.full((n, k), np.inf)
    mask = np.zeros((n, k), dtype=bool)
    b_local = np.full((n, k), np.inf)
    origin = np.zeros((n, 2))
    nv = int(offsets[-1])
    if nv:
        v = vertices[:nv]
        row = np.repeat(np.arange(n), counts)  # cell of each vertex
        local = np.arange(nv) - offsets[row]  # index within its cell
        origin[counts > 0] = v[offsets[:-1][counts > 0]]  # first vertex of each cell
        nxt = np.where(local + 1 < counts[row], np.arange(nv) + 1, offsets[row])
        e = v[nxt] - v
        length = np.hypot(e[:, 0], e[:, 1])
        ok = length > _MIN_EDGE
        # outward normal of a CCW edge (ex, ey) is (ey, -ex)
        nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.where(ok, length, 1.0)[:, None]
        r, c = row[ok], local[ok]
        A[r, c] = nrm[ok]
        b[r, c] = np.einsum("ij,ij->i", nrm[ok], v[ok])
        b_local[r, c] = np.einsum("ij,ij->i", nrm[ok], v[ok] - origin[r])
        mask[r, c] = True
    empty = (counts < 3) | ~mask.any(axis=1)
    return HalfPlanes(A, b, mask, empty, origin, b_local)


def _as_points_per_robot(points, n: int) -> np.ndarray:
    """``(N, 2)`` or ``(N, T, 2)`` finite real coordinates as float64."""
    p = np.asarray(points)
    if p.dtype.kind not in "iuf":
        raise ValueError(f"points: expected real numbers, got dtype {p.dtype}")
    if p.ndim not in (2, 3) or p.shape[0] != n or p.shape[-1] != 2:
        raise ValueError(f"points: expected shape ({n}, 2) or ({n}, T, 2), got {p.shape}")
    p = np.asarray(p, dtype=float)
    if p.size and not np.isfinite(max_abs(p)):
        raise ValueError("points: expected finite numbers, got NaN or inf")
    return p


def max_violation(hp: HalfPlanes, points: np.ndarray) -> np.ndarray:
    """Largest ``A[i,k] . p_i - b[i,k]`` over real rows, per robot.

    Parameters
    ----------
    hp : HalfPlanes
    points : (N, 2) or (N, T, 2) array, m
        One point, or T points, per robot.

    Returns
    -------
    (N,) or (N, T) float array, m; ``+inf`` for empty cells, ``<= 0`` inside.
    """
    p = _as_points_per_robot(points, len(hp.empty))
    origin, b_local = hp.origin, hp.b_local
    if p.ndim == 2:
        if origin is not None and b_local is not None:
            s = np.einsum("nkd,nd->nk", hp.A, p - origin) - b_local
        else:
            s = np.einsum("nkd,nd->nk", hp.A, p) - hp.b
        s = np.where(hp.mask, s, -np.inf).max(axis=1)
        return np.where(hp.empty, np.inf, s)
    if origin is not None and b_local is not None:
        s = np.einsum("nkd,ntd->ntk", hp.A, p - origin[:, None, :]) - b_local[:, None, :]
    else:
        s = np.einsum("nkd,ntd->ntk", hp.A, p) - hp.b[:, None, :]
    s = np.where(hp.mask[:, None, :], s, -np.inf).max(axis=2)
    return np.where(hp.empty[:, None], np.inf, s)


def inside_cells(hp: HalfPlanes, points: np.ndarray, tol: float = INSIDE_TOL) -> np.ndarray:
    """Whether each robot's point lies in its cell (within ``tol`` m).

    Parameters
    ----------
    hp : HalfPlanes
    points : (N, 2) array, m
    tol : float, m

    Returns
    -------
    (N,) bool array (False for empty cells)
    """
    tol = check_nonnegative(tol, "tol")
    return max_violation(hp, points) <= tol
