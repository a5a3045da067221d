"""Voronoi neighbours of points in space, as a CSR adjacency.

Why this is exact: the buffered Voronoi cell is the Voronoi cell eroded by a
ball of radius ``r_s``, and erosion distributes over intersection in any
dimension, so only the half-spaces of Voronoi (Delaunay) neighbours can bound
a buffered cell. Any *superset* of the Voronoi neighbours gives the same
cell; this module never returns a subset.

Degenerate inputs:

* ``N <= SMALL_N_3D``: all pairs (cheap, and immune to Qhull's degeneracies
  for N < 5, where no tetrahedron exists).
* all robots in one plane (a flat flight layer): Qhull refuses a 3D
  triangulation. The Voronoi cells are then prisms over the planar Voronoi
  cells, so the planar Delaunay neighbours (:mod:`bvcnav.geometry.neighbours`,
  which also handles collinear and duplicate points) are exact.
* co-spherical robots (the sphere swap): any Delaunay tetrahedralisation of
  them is a superset of the needed neighbours; the CSR layout keeps memory
  linear even when Qhull returns high-degree vertices.
* duplicate or near-duplicate points, which Qhull drops ("coplanar" points):
  each inherits the neighbours of the vertex it was merged into, plus that
  vertex, so its cell is computed (and is empty: two robots at one spot are
  not collision-free).
* any other Qhull failure: a retry with Qhull's joggle (``QJ``: a tiny random
  perturbation; full-dimensional Voronoi facets survive it), then all pairs.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError

from ..geometry.neighbours import _add_coplanar, _all_pairs, _voronoi_neighbours

__all__ = ["voronoi_neighbours_3d", "SMALL_N_3D"]

#: Up to this many robots every pair is a candidate (no triangulation).
SMALL_N_3D = 24

#: Relative singular value below which the robots count as lying in a plane.
_FLAT = 1e-10


def voronoi_neighbours_3d(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Candidate neighbours bounding each robot's Voronoi cell in 3D.

    Parameters
    ----------
    points : (N, 3) float64 C-contiguous array, m
        Never modified.

    Returns
    -------
    indptr : (N + 1,) int64
        Robot ``i``'s neighbours are ``indices[indptr[i]:indptr[i + 1]]``.
    indices : (E,) int64
        A symmetric superset of the Voronoi neighbours of every robot.
    """
    n = len(points)
    if n <= SMALL_N_3D:
        return _all_pairs(n)
    centred = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    if sv[2] <= _FLAT * max(sv[0], 1e-300):
        # A flat layer: prisms over the planar Voronoi cells.
        planar = np.ascontiguousarray(centred @ vt[:2].T)
        return _voronoi_neighbours(planar, "qhull")
    for options in ("Qbb Qc Qz Q12", "QJ Qbb"):
        try:
            tri = Delaunay(points, qhull_options=options)
        except QhullError:
            continue
        indptr, indices = tri.vertex_neighbor_vertices
        indptr = indptr.astype(np.int64)
        indices = indices.astype(np.int64)
        if len(tri.coplanar):
            indptr, indices = _add_coplanar(n, indptr, indices, tri.coplanar)
        return indptr, indices
    return _all_pairs(n)  # slow but exact
