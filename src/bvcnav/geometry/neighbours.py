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

Mixed fleets (per-robot radii ``r_i``, weights ``w_i``): neighbour j's
half-plane for robot i is the bisector shifted by a pair-dependent amount
``e_ij`` (:mod:`bvcnav.cells`), so erosion no longer distributes over one
disc and a robot that is no Voronoi neighbour can cut the cell (a large robot
behind a small one). :func:`binding_candidates` completes any candidate set
exactly, from the cells it gives (derivation in its docstring and in
``docs/mixed.md``).

Backends: Shewchuk's Triangle (``pip install bvcnav[fast]``, the ``triangle``
package; robust predicates, divide and conquer, about 5x faster than Qhull at
N = 10,000 and unbothered by perfect circles) when installed, else
``scipy.spatial.Delaunay`` (Qhull). Both give the exact Delaunay graph. Note
Triangle's own licence: free for research and private use; commercial use
needs the author's permission.
"""

from __future__ import annotations

import itertools

import numpy as np
from numba import njit
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..validation import as_points

try:  # optional accelerator (extra "fast")
    import triangle as _triangle
except ImportError:  # pragma: no cover - depends on the environment
    _triangle = None

__all__ = ["voronoi_neighbours", "binding_candidates", "binding_radius", "SMALL_N", "BACKENDS", "default_backend"]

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


def binding_radius(vertex_distance, radii, weights, margin):
    """Radius of the ball around a cell vertex outside which no robot can cut the cell.

    Robot i's cell ``C`` (built from any subset of the other robots, so it
    holds the exact cell) has a vertex ``v`` (relative to ``p_i``, ``|v| = s``).
    Robot j's half-plane is ``n.x <= c_ij = d/2 - e_ij`` with ``q = p_j - p_i``,
    ``d = |q|``, ``n = q/d`` and the shift ``e_ij = (1/2 - a_ij) d + a_ij (r_i +
    r_j) + m`` (``a_ij = w_i / (w_i + w_j)``, 1/2 unweighted). It removes part
    of ``C`` only if some vertex has ``n.v > c_ij``, i.e. ``q.v > d^2/2 - d e_ij``,
    i.e. ``rho^2 = |q - v|^2 < s^2 + 2 d e_ij``. Bound ``e_ij <= k d + b`` with
    ``k = max(1/2 - a_min, 0)``, ``b = a_max (r_i + r_max) + m`` (``a_min``,
    ``a_max``: the smallest and largest share robot i can get), and ``d <= s +
    rho`` (triangle inequality); with ``alpha = 2 k < 1``::

        (1 - alpha) rho^2 - 2 (alpha s + b) rho - ((1 + alpha) s^2 + 2 b s) < 0

    so ``rho < (B + sqrt(B^2 + A C)) / A`` with ``A = 1 - alpha``, ``B = alpha s + b``,
    ``C = (1 + alpha) s^2 + 2 b s``. Unweighted (``alpha = 0``) it is
    ``s + 2 b = s + r_i + r_max + 2 m``: a thin annulus around the empty disc
    ``D(v, s)`` when ``v`` is a Voronoi vertex.

    Parameters
    ----------
    vertex_distance : (V,) array, m
        ``s = |v|`` per vertex.
    radii : (V,) array, m
        ``r_i`` of the vertex's robot.
    weights : tuple (a_min (V,), a_max (V,), r_max) or None
        Shares of the vertex's robot, and the largest radius; None: unweighted
        with ``r_max = radii.max()`` given as ``(None, None, r_max)``.
    margin : float, m

    Returns
    -------
    (V,) array, m, inflated by a relative 1e-9 (rounding of the kernel's tests).
    """
    a_min, a_max, r_max = weights
    s = np.asarray(vertex_distance, dtype=float)
    if a_min is None:
        rho = s + (radii + r_max) + 2.0 * margin
    else:
        alpha = np.maximum(1.0 - 2.0 * a_min, 0.0)
        b = a_max * (radii + r_max) + margin
        A = 1.0 - alpha
        B = alpha * s + b
        C = (1.0 + alpha) * s * s + 2.0 * b * s
        rho = (B + np.sqrt(B * B + A * C)) / A
    return rho * (1.0 + 1e-9) + 1e-12


def binding_candidates(points, vertices, offsets, nb_ptr, nb_idx, radii, weights, margin):
    """Candidate neighbours completed so that every robot that can cut a mixed-fleet cell is listed.

    Given cells built from candidates ``nb`` (any subset: each such cell holds
    the exact cell), robot j can cut robot i's exact cell only if it cuts the
    computed one, i.e. only if it lies within :func:`binding_radius` of one of
    the cell's vertices. One ball query per vertex (a k-d tree) finds them all;
    clipping once more by the union gives the exact cell. Starting from the
    Delaunay neighbours the balls are thin annuli around empty circles, so the
    queries return few robots: O(N log N) overall.

    Parameters
    ----------
    points : (N, 2) float64 array, m
    vertices : (>= V, 2) float64 array, m
        The cells built from ``nb``; cell i is ``vertices[offsets[i]:offsets[i+1]]``.
    offsets : (N + 1,) int64 array
    nb_ptr, nb_idx : CSR int64 arrays
        The candidates the cells were built from.
    radii : (N,) float64 array, m
    weights : (N,) float64 array
        Empty for the unweighted rule.
    margin : float, m

    Returns
    -------
    ptr, idx : CSR int64 arrays, a superset of ``nb`` (rows sorted)
    """
    n = len(points)
    counts = np.diff(offsets)
    owner = np.repeat(np.arange(n), counts)
    v = vertices[: offsets[-1]]
    if len(v) == 0:
        return nb_ptr, nb_idx
    s = np.hypot(v[:, 0] - points[owner, 0], v[:, 1] - points[owner, 1])
    r_max = float(radii.max())
    if len(weights):
        w_min, w_max = float(weights.min()), float(weights.max())
        wi = weights[owner]
        shares = (wi / (wi + w_max), wi / (wi + w_min), r_max)
    else:
        shares = (None, None, r_max)
    rho = binding_radius(s, radii[owner], shares, margin)
    found = cKDTree(points, balanced_tree=False, compact_nodes=False).query_ball_point(v, rho, return_sorted=False)
    lens = np.fromiter(map(len, found), dtype=np.int64, count=len(found))
    js = np.fromiter(itertools.chain.from_iterable(found), dtype=np.int64, count=int(lens.sum()))
    is_ = np.repeat(owner, lens)
    rows = np.concatenate([np.repeat(np.arange(n), np.diff(nb_ptr)), is_])
    cols = np.concatenate([nb_idx, js])
    keep = rows != cols
    key = np.unique(rows[keep] * n + cols[keep])
    r, c = np.divmod(key, n)
    ptr = np.zeros(n + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(np.bincount(r, minlength=n))
    return ptr, c.astype(np.int64)
