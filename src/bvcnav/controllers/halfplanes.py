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

from ..cells import Cells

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
    """

    A: np.ndarray
    b: np.ndarray
    mask: np.ndarray
    empty: np.ndarray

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
    counts = np.diff(cells.offsets)
    n = len(counts)
    kmax_needed = int(counts.max()) if n else 0
    k = kmax_needed if k_max is None else int(k_max)
    if k < kmax_needed:
        raise ValueError(f"k_max: expected at least the largest cell vertex count {kmax_needed}, got {k}")
    k = max(k, 1)
    A = np.zeros((n, k, 2))
    A[..., 0] = 1.0
    b = np.full((n, k), np.inf)
    mask = np.zeros((n, k), dtype=bool)
    nv = int(cells.offsets[-1])
    if nv:
        v = cells.vertices[:nv]
        row = np.repeat(np.arange(n), counts)  # cell of each vertex
        local = np.arange(nv) - cells.offsets[row]  # index within its cell
        nxt = np.where(local + 1 < counts[row], np.arange(nv) + 1, cells.offsets[row])
        e = v[nxt] - v
        length = np.hypot(e[:, 0], e[:, 1])
        ok = length > _MIN_EDGE
        # outward normal of a CCW edge (ex, ey) is (ey, -ex)
        nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.where(ok, length, 1.0)[:, None]
        r, c = row[ok], local[ok]
        A[r, c] = nrm[ok]
        b[r, c] = np.einsum("ij,ij->i", nrm[ok], v[ok])
        mask[r, c] = True
    empty = (counts < 3) | ~mask.any(axis=1)
    return HalfPlanes(A, b, mask, empty)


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
    p = np.asarray(points, dtype=float)
    if p.ndim == 2:
        s = np.einsum("nkd,nd->nk", hp.A, p) - hp.b
        s = np.where(hp.mask, s, -np.inf).max(axis=1)
        return np.where(hp.empty, np.inf, s)
    s = np.einsum("nkd,ntd->ntk", hp.A, p) - hp.b[:, None, :]
    s = np.where(hp.mask[:, None, :], s, -np.inf).max(axis=2)
    return np.where(hp.empty[:, None], np.inf, s)


def inside_cells(hp: HalfPlanes, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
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
    return max_violation(hp, points) <= tol
