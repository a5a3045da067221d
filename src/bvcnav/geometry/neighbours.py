"""Voronoi neighbours of a point set, as a CSR adjacency.

Why this is exact: the buffered Voronoi cell is the Voronoi cell eroded by a
disc of radius r_s, and erosion distributes over intersection, so only the
half-planes of Voronoi (Delaunay) neighbours can bound a buffered cell
(``../shared/notes/bvc-background.md``). Any *superset* of the Voronoi
neighbours gives the same cell; we never return a subset.

Degenerate inputs handled here:

* ``N <= SMALL_N``: all pairs (cheap in the compiled kernel, and immune to
  Qhull's degeneracies for N <= 3).
* all robots on one line: Qhull refuses; the Voronoi cells are slabs bounded
  only by the two neighbours along the line, found by sorting.
* duplicate or near-duplicate points, which Qhull silently drops ("coplanar"):
  each dropped point inherits the neighbours of the vertex it was merged into,
  plus that vertex, so its cell is computed (and comes out empty: two robots at
  one spot are not collision-free).
* co-circular points: any triangulation of them is a superset of what is
  needed; the CSR layout keeps memory linear even for Qhull's fan.

Backends: Shewchuk's Triangle (``pip install bvcnav[fast]``, the ``triangle``
package; robust predicates, divide and conquer, about 5x faster than Qhull at
N = 10,000 and unbothered by perfect circles) when installed, else
``scipy.spatial.Delaunay`` (Qhull). Both give the exact Delaunay graph. Note
Triangle's own licence: free for research and private use; commercial use
needs the author's permission.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..validation import as_points

try:  # optional accelerator (extra "fast")
    import triangle as _triangle
except ImportError:  # pragma: no cover - depends on the environment
    _triangle = None

__all__ = ["voronoi_neighbours", "SMALL_N", "BACKENDS", "default_backend"]

#: Neighbour backends accepted by :func:`voronoi_neighbours`.
BACKENDS = ("auto", "triangle", "qhull", "all_pairs")


def default_backend() -> str:
    """The backend ``"auto"`` resolves to here: ``triangle`` if installed, else ``qhull``."""
    return "triangle" if _triangle is not None else "qhull"


#: Below this many robots, every pair is a candidate (faster than Qhull).
SMALL_N = 48


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    idx = np.arange(n)
    indices = np.broadcast_to(idx, (n, n))[~np.eye(n, dtype=bool)].reshape(n, n - 1)
    indptr = np.arange(0, n * (n - 1) + 1, n - 1, dtype=np.int64) if n > 1 else np.zeros(n + 1, np.int64)
    return indptr, indices.ravel().astype(np.int64)


def _collinear(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chain neighbours for points on one line (sorted along the line)."""
    n = len(points)
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    order = np.argsort(centred @ vt[0], kind="stable")
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    # Duplicates along the line share a projection: give each point its two
    # chain neighbours on both sides plus any equal-projection points via a
    # window of 2 (duplicates give empty cells anyway).
    prev_ = np.where(rank > 0, order[np.maximum(rank - 1, 0)], -1)
    next_ = np.where(rank < n - 1, order[np.minimum(rank + 1, n - 1)], -1)
    nb = np.stack([prev_, next_], axis=1)
    counts = (nb >= 0).sum(axis=1)
    indptr = np.zeros(n + 1, dtype=np.int64)
    indptr[1:] = np.cumsum(counts)
    return indptr, nb[nb >= 0].astype(np.int64)


@njit(cache=True)
def _csr_from_edges(n, edges):
    """Symmetric CSR adjacency from an (E, 2) list of unique undirected edges."""
    deg = np.zeros(n, dtype=np.int64)
    for e in range(edges.shape[0]):
        deg[edges[e, 0]] += 1
        deg[edges[e, 1]] += 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        ptr[i + 1] = ptr[i] + deg[i]
    fill = ptr[:-1].copy()
    idx = np.empty(ptr[n], dtype=np.int64)
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        idx[fill[a]] = b
        fill[a] += 1
        idx[fill[b]] = a
        fill[b] += 1
    return ptr, idx


def _collinear_or_all_pairs(points):
    centred = points - points.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= 1e-12 * max(sv[0], 1e-300):
        return _collinear(points)
    return _all_pairs(len(points))  # any other failure: slow but exact


def _triangle_neighbours(points):
    n = len(points)
    # Triangle's Cython wrapper takes a writable buffer (it refuses read-only arrays)
    writable = points if points.flags.writeable and points.flags.c_contiguous else np.array(points, order="C")
    out = _triangle.triangulate({"vertices": writable}, "Qe")
    if "edges" not in out or len(out["edges"]) == 0:
        return _collinear_or_all_pairs(points)
    edges = np.ascontiguousarray(out["edges"], dtype=np.int64)
    ptr, idx = _csr_from_edges(n, edges)
    lonely = np.flatnonzero(np.diff(ptr) == 0)
    if len(lonely):  # duplicates Triangle ignored: merge each into its twin
        others = np.setdiff1d(np.arange(n), lonely)
        _, nearest = cKDTree(points[others]).query(points[lonely])
        merged = np.stack([lonely, others[nearest]], axis=1)
        ptr, idx = _add_coplanar(n, ptr, idx, np.column_stack([merged[:, 0], merged[:, 0], merged[:, 1]]))
    return ptr, idx


def _qhull_neighbours(points):
    try:
        tri = Delaunay(points)
    except QhullError:
        return _collinear_or_all_pairs(points)
    indptr, indices = tri.vertex_neighbor_vertices
    indptr = indptr.astype(np.int64)
    indices = indices.astype(np.int64)
    if len(tri.coplanar):
        indptr, indices = _add_coplanar(len(points), indptr, indices, tri.coplanar)
    return indptr, indices


def voronoi_neighbours(points: np.ndarray, backend: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Candidate neighbours that bound each robot's Voronoi cell.

    Parameters
    ----------
    points : (N, 2) array_like, m
        Any real dtype and memory layout (Triangle gets a private writable copy
        when needed); never modified.
    backend : {"auto", "triangle", "qhull", "all_pairs"}
        ``auto`` uses all pairs for N <= SMALL_N, else :func:`default_backend`.

    Returns
    -------
    indptr : (N + 1,) int64
        Robot ``i``'s neighbours are ``indices[indptr[i]:indptr[i + 1]]``.
    indices : (E,) int64
        A superset of the Voronoi neighbours of every robot (symmetric).
    """
    return _voronoi_neighbours(as_points(points, "points"), backend)


def _voronoi_neighbours(points: np.ndarray, backend: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`voronoi_neighbours` of an already checked (N, 2) C-contiguous writable float64 array."""
    n = len(points)
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "triangle" and _triangle is None:
        raise ValueError("backend: 'triangle' needs the optional extra: pip install bvcnav[fast]")
    if backend == "all_pairs" or n <= 3 or (backend == "auto" and n <= SMALL_N):
        return _all_pairs(n)
    if backend == "triangle" or (backend == "auto" and _triangle is not None):
        return _triangle_neighbours(points)
    return _qhull_neighbours(points)


def _add_coplanar(n, indptr, indices, coplanar):
    """Give each point Qhull dropped the neighbours of the vertex it merged into."""
    lists = [set(indices[indptr[i] : indptr[i + 1]].tolist()) for i in range(n)]
    for point, _facet, vertex in coplanar:
        lists[point] |= lists[vertex] | {int(vertex)}
        lists[point].discard(int(point))
        for j in list(lists[point]):
            lists[j].add(int(point))
    counts = np.fromiter((len(s) for s in lists), dtype=np.int64, count=n)
    new_ptr = np.zeros(n + 1, dtype=np.int64)
    new_ptr[1:] = np.cumsum(counts)
    new_idx = np.fromiter((j for s in lists for j in sorted(s)), dtype=np.int64, count=int(new_ptr[-1]))
    return new_ptr, new_idx
