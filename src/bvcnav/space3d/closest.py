"""Closest point of a convex polyhedron given by half-spaces, for all robots at once.

For one robot the problem is the small strictly convex QP::

    minimise 1/2 ||x - g||^2   subject to   a_k . x <= h_k,  k = 1..K,   x in R^3

(``x`` and ``g`` relative to the robot's position, so the robot itself is
``x = 0``). It is solved exactly, in finitely many steps, by the dual
active-set method of Goldfarb & Idnani ("A numerically stable dual method for
solving strictly convex quadratic programs", Math. Programming 27, 1983) with
Hessian ``I``: start at the unconstrained minimum ``x = g``, repeatedly add
the most violated constraint ``k``, moving along ``z = a_k - N^T r`` (the part
of ``a_k`` orthogonal to the active normals ``N``, ``r = (N N^T)^{-1} N a_k``)
while the active multipliers ``u`` decrease by ``t r``; a multiplier reaching
zero drops its constraint (partial step), otherwise ``k`` becomes active
(full step). In 3D at most three linearly independent constraints are ever
active, so each iteration solves at most a 3x3 system. If ``a_k`` depends on
the active normals and no multiplier can decrease, the polyhedron is empty.

Statuses: :data:`SOLVED`, :data:`EMPTY` (infeasible: only in a configuration
that is not collision-free), :data:`MAX_ITER` (never observed; callers treat
it as "stay put").
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["SOLVED", "EMPTY", "MAX_ITER", "closest_points_csr", "project_polyhedron"]

SOLVED = 0
EMPTY = 1
MAX_ITER = 2

#: A constraint counts as violated when ``a . x - h`` exceeds this (m).
_VIOLATION_TOL = 1e-12
#: ``a_k`` is linearly dependent on the active normals when ``|z|^2 <= this * |a_k|^2``.
_DEPENDENT = 1e-14


@njit(cache=True)
def _solve_small(G, rhs, m):
    """Solve the m x m (m <= 3) symmetric positive definite system ``G r = rhs`` (Cholesky)."""
    L = np.zeros((3, 3))
    for i in range(m):
        for j in range(i + 1):
            s = G[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(max(s, 1e-300))
            else:
                L[i, j] = s / L[j, j]
    y = np.zeros(3)
    for i in range(m):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    r = np.zeros(3)
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= L[k, i] * r[k]
        r[i] = s / L[i, i]
    return r


@njit(cache=True)
def project_polyhedron(A, h, g, x):
    """Closest point ``x`` of ``{x : A x <= h}`` to ``g`` (Goldfarb-Idnani, Hessian I).

    Parameters
    ----------
    A : (K, 3) float array
        Constraint normals (any length; unit length keeps tolerances in m).
    h : (K,) float array, m
    g : (3,) float array, m
    x : (3,) float array, output, m

    Returns
    -------
    int
        :data:`SOLVED`, :data:`EMPTY` or :data:`MAX_ITER`.
    """
    K = A.shape[0]
    for d in range(3):
        x[d] = g[d]
    active = np.empty(3, dtype=np.int64)
    u = np.zeros(3)
    m = 0
    G = np.zeros((3, 3))
    rhs = np.zeros(3)
    z = np.zeros(3)
    for _ in range(20 * K + 20):
        # Most violated inactive constraint.
        k = -1
        worst = _VIOLATION_TOL
        for j in range(K):
            v = A[j, 0] * x[0] + A[j, 1] * x[1] + A[j, 2] * x[2] - h[j]
            if v > worst:
                is_active = False
                for a in range(m):
                    if active[a] == j:
                        is_active = True
                if not is_active:
                    worst = v
                    k = j
        if k < 0:
            return SOLVED
        uk = 0.0
        ak2 = A[k, 0] ** 2 + A[k, 1] ** 2 + A[k, 2] ** 2
        while True:
            # z = a_k - N^T r with r = (N N^T)^{-1} N a_k
            for a in range(m):
                ra = active[a]
                rhs[a] = A[ra, 0] * A[k, 0] + A[ra, 1] * A[k, 1] + A[ra, 2] * A[k, 2]
                for b in range(m):
                    rb = active[b]
                    G[a, b] = A[ra, 0] * A[rb, 0] + A[ra, 1] * A[rb, 1] + A[ra, 2] * A[rb, 2]
            r = _solve_small(G, rhs, m)
            for d in range(3):
                s = A[k, d]
                for a in range(m):
                    s -= r[a] * A[active[a], d]
                z[d] = s
            zz = z[0] * z[0] + z[1] * z[1] + z[2] * z[2]
            # partial step: the first active multiplier to reach zero
            t2 = np.inf
            drop = -1
            for a in range(m):
                if r[a] > 0.0:
                    ta = u[a] / r[a]
                    if ta < t2:
                        t2 = ta
                        drop = a
            t1 = np.inf
            if zz > _DEPENDENT * ak2:
                viol = A[k, 0] * x[0] + A[k, 1] * x[1] + A[k, 2] * x[2] - h[k]
                t1 = max(viol, 0.0) / zz
            if t1 == np.inf and t2 == np.inf:
                return EMPTY
            t = min(t1, t2)
            if t1 < np.inf:
                for d in range(3):
                    x[d] -= t * z[d]
            for a in range(m):
                u[a] -= t * r[a]
            uk += t
            if t1 <= t2:
                active[m] = k
                u[m] = uk
                m += 1
                break
            # drop the active constraint whose multiplier reached zero
            for a in range(drop, m - 1):
                active[a] = active[a + 1]
                u[a] = u[a + 1]
            m -= 1
    return MAX_ITER


@njit(cache=True)
def closest_points_csr(ptr, normals, offsets, targets, out, status):
    """:func:`project_polyhedron` for every robot of a CSR-packed set of cells.

    Parameters
    ----------
    ptr : (N + 1,) int64
        Robot ``i``'s half-spaces are rows ``ptr[i]:ptr[i + 1]``.
    normals : (M, 3) float array
    offsets : (M,) float array, m
        ``normals[e] . x <= offsets[e]`` with ``x`` relative to the robot.
    targets : (N, 3) float array, m
        Targets relative to each robot.
    out : (N, 3) float array, output, m
        Closest points relative to each robot (0 where not solved).
    status : (N,) int64 array, output
    """
    n = ptr.shape[0] - 1
    x = np.zeros(3)
    for i in range(n):
        lo = ptr[i]
        hi = ptr[i + 1]
        s = project_polyhedron(normals[lo:hi], offsets[lo:hi], targets[i], x)
        status[i] = s
        for d in range(3):
            out[i, d] = x[d] if s == SOLVED else 0.0
