"""The batched dual active-set QP solver of :mod:`bvcnav.controllers.qp_batch` for rows in 3D.

The same family of least-distance QPs, one per robot::

    minimise   v'v / 2 + f_i' v
    subject to dir_j . (Y[c_j, t_j] v + off_i[c_j, t_j]) <= bound_ij

with row directions of length 3 (the speed polytope's
normals on the inputs, the cell's half-spaces on the positions), solved by
the same iteration (Goldfarb & Idnani 1983; DAQP, Arnström, Bemporad &
Axehill 2022): a working set with the ``LDL'`` factors of its Gram matrix,
rows never formed as a matrix (their inner products come from the channel
Gram matrix ``Y Y'``), a hot start from the previous step's working set
with cell rows matched by their normal. The 2D kernel keeps its own code
with two scalar components per direction (its results are pinned
bit for bit by the 2D references); this one loops over the ``DIM = 3``
components and shares the dimension-free parts (``LDL'`` solves, row
removal, channel evaluation, the row pattern, the threaded driver).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..controllers.qp_batch import (
    _FASTMATH,
    _MATCH_COS,
    _SINGULAR,
    INFEASIBLE,
    ITERATION_LIMIT,
    SKIPPED,
    SOLVED,
    BatchedQP,
    _back_solve,
    _channels,
    _drop,
    _ldl_solve,
    _save_prefix,
)

__all__ = ["BatchedQP3D", "DIM"]

#: Length of a row direction. A module constant, so numba compiles the loops over the
#: components with a known trip count (unrolled: measured 1.35x faster per robot than
#: the dimension read from the array shapes, 1,000-robot random crowd).
DIM = 3


# A row is (channel c, stage t, direction d (dim,)); with jb = dim (c T + t) its inner
# product with working-set row q is sum_e GV[q, jb + e] d_e (GV[q] = d_q' Gamma[jb_q]).


@njit(cache=True, fastmath=_FASTMATH)
def _self_inner_3d(G2, jb, d):
    s = 0.0
    for e in range(DIM):
        g = 0.0
        for h in range(DIM):
            g += G2[jb + e, jb + h] * d[h]
        s += d[e] * g
    return s


@njit(cache=True, fastmath=_FASTMATH)
def _store_row_3d(G2, GV, q, jb, d):
    for a in range(GV.shape[1]):
        s = 0.0
        for e in range(DIM):
            s += d[e] * G2[jb + e, a]
        GV[q, a] = s


@njit(cache=True, fastmath=_FASTMATH)
def _append_3d(G2, GV, L, D, nw, jb, d, z):
    """Pivot of appending row (jb, d) to the ``LDL'`` of the working set's Gram; fills ``L[nw, :nw]``, ``z``."""
    gjj = _self_inner_3d(G2, jb, d)
    for i in range(nw):
        g = 0.0
        for e in range(DIM):
            g += GV[i, jb + e] * d[e]
        for m in range(i):
            g -= L[i, m] * z[m]
        z[i] = g  # z = L^-1 g
    dnew = gjj
    for i in range(nw):
        L[nw, i] = z[i] / D[i]
        dnew -= L[nw, i] * z[i]
    return dnew, gjj


@njit(cache=True, fastmath=_FASTMATH)
def _row(j, nF, K, ch, st, dr, coef, lim_i, cell_ch, A_i, b_i, off_i, d):
    """Channel, stage and bound of row ``j`` (relative to the channel offset); its direction into ``d``."""
    dim = DIM
    if j < nF:
        c, t = ch[j], st[j]
        for e in range(dim):
            d[e] = dr[j, e]
        bound = coef[j] * lim_i[c]
    else:
        t = (j - nF) // K
        k = j - nF - t * K
        c = cell_ch
        for e in range(dim):
            d[e] = A_i[k, e]
        bound = b_i[k]
    for e in range(dim):
        bound -= d[e] * off_i[c, t, e]
    return c, t, bound


@njit(cache=True)
def _fixed_groups(ch, st, dr, coef):
    """Runs of consecutive fixed rows on one channel and stage with one bound coefficient.

    Returns ``grp (G + 1,)``, the first row of each run (and ``nF``), and ``ball (G,)``:
    the run's directions are unit vectors, so its polytope contains the ball of radius
    ``bound`` (a point inside that ball violates none of its rows: the check is skipped).
    """
    nF = ch.shape[0]
    starts = [0]
    for j in range(1, nF):
        if ch[j] != ch[j - 1] or st[j] != st[j - 1] or coef[j] != coef[j - 1]:
            starts.append(j)
    starts.append(nF)
    grp = np.array(starts, dtype=np.int64)
    ball = np.zeros(grp.shape[0] - 1, dtype=np.bool_)
    for gi in range(grp.shape[0] - 1):
        unit = True
        for j in range(grp[gi], grp[gi + 1]):
            nn = 0.0
            for e in range(dr.shape[1]):
                nn += dr[j, e] * dr[j, e]
            if abs(nn - 1.0) > 1e-12:
                unit = False
        ball[gi] = unit
    return grp, ball


@njit(cache=True, fastmath=_FASTMATH)
def _solve_one_3d(
    i,
    Y,
    lags,
    first,
    G2,
    ch,
    st,
    dr,
    coef,
    fnorm,
    n_eq,
    cell_ch,
    A,
    b,
    lim,
    off,
    f,
    ws,
    ws_dir,
    ws_n,
    pre_n,
    pre_rows,
    pre_L,
    pre_D,
    GVF,
    iter_limit,
    primal_tol,
    v_out,
    y_out,
    work,
):
    """Solve robot ``i``'s QP, hot-started from ``ws[i, :ws_n[i]]``; returns (flag, iterations)."""
    C, T, _, n = Y.shape
    dim = DIM
    nF = ch.shape[0]
    K = A.shape[1]
    A_i = A[i]
    b_i = b[i]
    lim_i = lim[i]
    off_i = off[i]
    f_i = f[i]
    L, D, z, widx, wc, wt, wd, lam, lstar, dW, rhs, y, yf, GV, inW, y0, pb, dj, grp, grp_ball = work
    Ki = 0  # rows past the last finite one are absent (the padding of the cells)
    for k in range(K):
        if np.isfinite(b_i[k]):
            Ki = k + 1
    maxw = D.shape[0] - 1
    v = v_out[i]
    _channels(Y, lags, first, f_i, off_i, False, yf)  # Y f, for M_W f
    n_ch = dim * C * T
    y_flat = y.reshape(n_ch)
    yf_flat = yf.reshape(n_ch)
    off_flat = off_i.reshape(n_ch)
    for a in range(n_ch):
        y0[a] = off_flat[a] - yf_flat[a]  # channels of v = -f
    for j in range(nF + T * K):
        inW[j] = False
    nw = 0
    # equalities, then the previous working set (fixed rows ascending, then cell rows), all
    # with lambda = 0 (dual feasible); the factor of an unchanged prefix of fixed rows is reused
    n_prev = ws_n[i]
    n_pre = pre_n[i]
    reuse = True
    saved = False
    for q in range(n_eq + n_prev):
        if q < n_eq:
            j = q
        else:
            j = ws[i, q - n_eq]
            if j < n_eq:
                continue
            if j >= nF:  # cell row of stage j - nF: the current face whose normal is closest to the stored one
                t = j - nF
                best = -1
                bc = _MATCH_COS
                for k in range(Ki):
                    if np.isfinite(b_i[k]):
                        cs = 0.0
                        for e in range(dim):
                            cs += A_i[k, e] * ws_dir[i, q - n_eq, e]
                        if cs >= bc:
                            bc = cs
                            best = k
                if best < 0:
                    continue
                j = nF + t * K + best
        if j >= nF and not saved:
            _save_prefix(i, nw, widx, L, D, pre_n, pre_rows, pre_L, pre_D)
            saved = True
        if inW[j] or nw >= maxw:
            continue
        c, t, d = _row(j, nF, K, ch, st, dr, coef, lim_i, cell_ch, A_i, b_i, off_i, dj)
        if not np.isfinite(d):
            continue
        jb = dim * (c * T + t)
        if reuse and j < nF and nw < n_pre and pre_rows[i, nw] == j:
            for m in range(nw):
                L[nw, m] = pre_L[i, nw, m]
            D[nw] = pre_D[i, nw]
        else:
            reuse = False
            dnew, gjj = _append_3d(G2, GV, L, D, nw, jb, dj, z)
            if dnew <= _SINGULAR * gjj:
                if q < n_eq:
                    return INFEASIBLE, 0
                continue
            D[nw] = dnew
        if j < nF:
            for a in range(GV.shape[1]):
                GV[nw, a] = GVF[j, a]
        else:
            _store_row_3d(G2, GV, nw, jb, dj)
        widx[nw], wc[nw], wt[nw] = j, c, t
        for e in range(dim):
            wd[nw, e] = dj[e]
        lam[nw] = 0.0
        dW[nw] = d
        inW[j] = True
        nw += 1
    if not saved:
        _save_prefix(i, nw, widx, L, D, pre_n, pre_rows, pre_L, pre_D)
    flag = ITERATION_LIMIT
    it = 0
    while it < iter_limit:
        it += 1
        # lambda* of the equality-constrained problem on W: G lambda* = -(d_W + M_W f)
        for q in range(nw):
            s = dW[q]
            for e in range(dim):
                s += wd[q, e] * yf[wc[q], wt[q], e]
            rhs[q] = -s
        _ldl_solve(L, D, nw, rhs, lstar)
        block = -1
        alpha = 1.0
        for q in range(n_eq, nw):
            if lstar[q] < 0.0:
                a_q = lam[q] / (lam[q] - lstar[q])
                if block < 0 or a_q < alpha or (a_q == alpha and lstar[q] < lstar[block]):
                    alpha = a_q
                    block = q
        if block >= 0 and lam[block] == 0.0:  # a zero step: drop every blocking row at once
            for q in range(nw - 1, n_eq - 1, -1):
                if lstar[q] < 0.0 and lam[q] == 0.0:
                    inW[widx[q]] = False
                    nw = _drop(q, nw, widx, wc, wt, wd, lam, dW, L, D, GV, z, pb)
            continue
        if block >= 0:  # step toward lambda* until a multiplier reaches 0, drop that row
            for q in range(nw):
                lam[q] += alpha * (lstar[q] - lam[q])
            inW[widx[block]] = False
            nw = _drop(block, nw, widx, wc, wt, wd, lam, dW, L, D, GV, z, pb)
            continue
        for q in range(nw):
            lam[q] = lstar[q]
        # channels of the primal point v = -f - M_W' lambda from the Gram vectors
        for a in range(n_ch):
            y_flat[a] = y0[a]
        for q in range(nw):
            lq = lam[q]
            for a in range(n_ch):
                y_flat[a] -= lq * GV[q, a]
        worst = 0.0
        jw = -1
        for gi in range(grp.shape[0] - 1):
            j0 = grp[gi]
            c = ch[j0]
            t = st[j0]
            if grp_ball[gi]:  # unit normals, one bound r: none is violated while ||y|| <= r
                r = coef[j0] * lim_i[c]
                yy = 0.0
                for e in range(dim):
                    yy += y[c, t, e] * y[c, t, e]
                if r >= 0.0 and yy <= r * r:
                    continue
            for j in range(j0, grp[gi + 1]):
                if not inW[j]:
                    g = -coef[j] * lim_i[c]
                    for e in range(dim):
                        g += dr[j, e] * y[c, t, e]
                    if g > primal_tol and g * fnorm[j] > worst:
                        worst = g * fnorm[j]
                        jw = j
        for t in range(T):
            jb = dim * (cell_ch * T + t)
            for k in range(Ki):
                j = nF + t * K + k
                if not inW[j]:
                    g = -b_i[k]
                    for e in range(dim):
                        g += A_i[k, e] * y[cell_ch, t, e]
                    if g > primal_tol:  # per unit row norm (computed only for violated rows)
                        g /= np.sqrt(_self_inner_3d(G2, jb, A_i[k]))
                        if g > worst:
                            worst = g
                            jw = j
        if jw < 0:
            flag = SOLVED
            for a in range(n):
                v[a] = -f_i[a]
            for q in range(nw):
                c, t, lq = wc[q], wt[q], lam[q]
                for e in range(dim):
                    le = lq * wd[q, e]
                    for a in range(n):
                        v[a] -= le * Y[c, t, e, a]
            for c in range(C):
                for t in range(T):
                    for e in range(dim):
                        y_out[i, c, t, e] = y[c, t, e]
            break
        c, t, d = _row(jw, nF, K, ch, st, dr, coef, lim_i, cell_ch, A_i, b_i, off_i, dj)
        jb = dim * (c * T + t)
        dnew, gjj = _append_3d(G2, GV, L, D, nw, jb, dj, z)
        lam_new = 0.0
        if dnew <= _SINGULAR * gjj or nw >= maxw:
            # m_j = M_W' x: move lambda along (-x, 1) until an inequality multiplier of W reaches 0
            for q in range(nw):
                lstar[q] = z[q] / D[q]
            _back_solve(L, nw, lstar)
            block = -1
            alpha = 0.0
            for q in range(n_eq, nw):
                if lstar[q] > 0.0:
                    a_q = lam[q] / lstar[q]
                    if block < 0 or a_q < alpha:
                        alpha = a_q
                        block = q
            if block < 0:
                flag = INFEASIBLE
                break
            for q in range(nw):
                lam[q] -= alpha * lstar[q]
            inW[widx[block]] = False
            nw = _drop(block, nw, widx, wc, wt, wd, lam, dW, L, D, GV, rhs, pb)
            lam_new = alpha
            dnew, gjj = _append_3d(G2, GV, L, D, nw, jb, dj, z)
            if dnew <= _SINGULAR * gjj:
                flag = INFEASIBLE
                break
        _store_row_3d(G2, GV, nw, jb, dj)
        D[nw] = dnew
        widx[nw], wc[nw], wt[nw] = jw, c, t
        for e in range(dim):
            wd[nw, e] = dj[e]
        lam[nw] = lam_new
        dW[nw] = d
        inW[jw] = True
        nw += 1
    # keep the working set (inequalities with lambda > 0) for the next step's hot start
    m = 0
    for q in range(n_eq, nw):
        j = widx[q]
        if lam[q] > 0.0 and j < nF:
            p = m
            while p > 0 and ws[i, p - 1] > j:
                ws[i, p] = ws[i, p - 1]
                p -= 1
            ws[i, p] = j
            m += 1
    for q in range(n_eq, nw):
        if lam[q] > 0.0 and widx[q] >= nF:  # stored as its stage and normal
            ws[i, m] = nF + wt[q]
            for e in range(dim):
                ws_dir[i, m, e] = wd[q, e]
            m += 1
    ws_n[i] = m
    return flag, it


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _solve_range_3d(
    lo,
    hi,
    Y,
    lags,
    first,
    G2,
    ch,
    st,
    dr,
    coef,
    fnorm,
    n_eq,
    cell_ch,
    A,
    b,
    lim,
    off,
    f,
    skip,
    ws,
    ws_dir,
    ws_n,
    pre_n,
    pre_rows,
    pre_L,
    pre_D,
    GVF,
    iter_limit,
    primal_tol,
    v_out,
    y_out,
    flags,
    iters,
):
    C, T, dim, n = Y.shape
    maxw = n
    K = A.shape[1]
    grp, grp_ball = _fixed_groups(ch, st, dr, coef)
    work = (
        np.zeros((maxw + 1, maxw + 1)),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty((maxw + 1, dim)),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty((C, T, dim)),
        np.empty((C, T, dim)),
        np.empty((maxw + 1, dim * C * T)),
        np.empty(ch.shape[0] + T * K, dtype=np.bool_),
        np.empty(dim * C * T),
        np.empty((2, maxw + 1)),
        np.empty(dim),
        grp,
        grp_ball,
    )
    for i in range(lo, hi):
        if skip[i]:
            flags[i] = SKIPPED
            iters[i] = 0
            ws_n[i] = 0
            continue
        fl, it = _solve_one_3d(
            i,
            Y,
            lags,
            first,
            G2,
            ch,
            st,
            dr,
            coef,
            fnorm,
            n_eq,
            cell_ch,
            A,
            b,
            lim,
            off,
            f,
            ws,
            ws_dir,
            ws_n,
            pre_n,
            pre_rows,
            pre_L,
            pre_D,
            GVF,
            iter_limit,
            primal_tol,
            v_out,
            y_out,
            work,
        )
        flags[i] = fl
        iters[i] = it


class BatchedQP3D(BatchedQP):
    """:class:`~bvcnav.controllers.qp_batch.BatchedQP` for rows of 3-vector directions.

    Same parameters, :meth:`solve` arguments and :class:`QPSolution` as the 2D
    workspace, with ``A (N, K, 3)`` cell half-spaces and channels ``(N, C, T, 3)``.
    """

    _kernel = staticmethod(_solve_range_3d)
    _dims = (DIM,)
