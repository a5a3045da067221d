"""Batched dense dual active-set QP solver (numba) for condensed BVC MPC problems.

Every robot ``i`` solves one small strictly convex QP in least-distance form
(Goldfarb & Idnani 1983; the dual active-set method of DAQP, Arnström,
Bemporad & Axehill 2022)::

    minimise   v'v / 2 + f_i' v                      v in R^n (n = 2T)
    subject to dir_j . (Y[c_j, t_j] v + off_i[c_j, t_j]) <= bound_ij   (equality for j < n_eq)

A row is a 2-vector direction applied to one *channel* ``c`` (a quantity of
the plan that is linear in ``v``: the inputs ``u_t``, the positions ``p_t``,
the velocities ``v_t``) at one stage ``t``; ``Y (C, T, 2, n)`` maps ``v`` to
all channels and is the same for every robot, ``off (N, C, T, 2)`` adds the
robot's initial-state terms. Rows come in two kinds:

* fixed rows, the same for every robot (speed and acceleration octagons,
  ``v_T = 0``): channel, stage, direction, and a bound
  ``bound_coef_j * limits[i, c_j]`` (per-robot limits, e.g. speeds);
* cell rows: the robot's cell half-planes ``A_i[k] . p_t <= b_i[k]`` on the
  position channel for every stage (``K`` per stage; ``b = +inf`` rows are
  absent).

Rows are never formed as a matrix: evaluating all of them at a point costs
``C T`` small mat-vecs, and only the working set's rows are built.

The dual active-set iteration keeps a working set ``W`` of independent rows
with multipliers ``lambda_W`` (``>= 0`` for inequalities) and the ``LDL'``
factors of ``G = M_W M_W'``. With ``H = I`` the primal point is
``v = -f - M_W' lambda``; each iteration either

1. solves ``G lambda* = -(d_W + M_W f)``; if ``lambda*`` is dual feasible, takes
   it and adds the most violated row (optimal when none is violated by more
   than ``primal_tol``), or
2. steps from ``lambda`` toward ``lambda*`` until a multiplier reaches 0 and
   drops that row (a zero step, where the blocking rows have ``lambda = 0``,
   drops every such row with ``lambda* < 0`` at once);

a row linearly dependent on ``W`` is added by moving ``lambda`` along the
null direction of ``[M_W; m_j]'`` until a multiplier of ``W`` reaches 0 (none:
the QP is infeasible). A hot start re-adds the previous step's working set
(cell rows matched by their normal, since a cell's edges are renumbered from
step to step) with ``lambda = 0``, which is dual feasible.

Exit flags: :data:`SOLVED`, :data:`INFEASIBLE`, :data:`ITERATION_LIMIT`,
:data:`SKIPPED` (robot not solved: empty cell).
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass

import numpy as np
from numba import njit

from .. import threads

__all__ = [
    "SOLVED",
    "INFEASIBLE",
    "ITERATION_LIMIT",
    "SKIPPED",
    "PARALLEL_MIN_N",
    "RowPattern",
    "BatchedQP",
    "QPSolution",
    "run_chunked",
]

SOLVED = 1
INFEASIBLE = -1
ITERATION_LIMIT = -4
SKIPPED = 0

#: Fewest robots for which the solve runs multi-threaded (a QP costs ~100x a cell clip;
#: below this the threads' start and spin cost more than they save on a loaded machine).
PARALLEL_MIN_N = 512
#: A new row is dependent on the working set if its pivot is below this fraction of its squared norm.
_SINGULAR = 1e-10
#: Floating-point licence of the kernels: reassociation lets LLVM vectorise the dot
#: products and triangular solves (latency-bound otherwise); no "nnan"/"ninf", since
#: absent rows carry infinite bounds.
_FASTMATH = {"reassoc", "contract", "nsz", "arcp"}
#: Hot start: a stored cell row is matched to the current edge of most similar normal, if cos >= this.
_MATCH_COS = 0.9


class RowPattern:
    """The robot-independent part of the QP family (see the module docstring).

    Parameters
    ----------
    Y : (C, T, dim, n) float array
        Channel maps: channel ``c`` at stage ``t`` is ``Y[c, t] @ v + off[c, t]``;
        ``dim`` is 2 (the plane; :class:`BatchedQP`) or 3 (space;
        :class:`bvcnav.space3d.qp_batch3d.BatchedQP3D`).
    channel, stage : (F,) int arrays
        Channel and stage of each fixed row.
    direction : (F, dim) float array
        Direction of each fixed row.
    bound_coef : (F,) float array
        Fixed row ``j`` has the bound ``bound_coef[j] * limits[i, channel[j]]``.
    n_eq : int
        The first ``n_eq`` fixed rows are equalities.
    cell_channel : int
        Channel the cell half-planes apply to (the positions), at every stage.
    lags : (C, T) float array
        Channel 0 is the inputs ``u_t`` (no offset); every other channel is a
        causal convolution of them, ``y_c[t] = off_c[t] + sum_{s<=t} lags[c, t-s] u_s``
        (``p_{t+1}``: ``dt``, or ``dt^2 (j + 1/2)`` for the double integrator),
        which is how the kernel evaluates it (``O(T^2)``, not ``O(T n)``).
        Checked against ``Y``.
    """

    def __init__(self, Y, channel, stage, direction, bound_coef, n_eq: int, cell_channel: int, lags):
        self.Y = np.ascontiguousarray(Y, dtype=float)
        self.channel = np.ascontiguousarray(channel, dtype=np.int64)
        self.stage = np.ascontiguousarray(stage, dtype=np.int64)
        self.direction = np.ascontiguousarray(direction, dtype=float)
        self.bound_coef = np.ascontiguousarray(bound_coef, dtype=float)
        self.n_eq = int(n_eq)
        self.cell_channel = int(cell_channel)
        C, T, dim, n = self.Y.shape
        if dim not in (2, 3) or not (0 <= self.cell_channel < C):
            raise ValueError(f"Y: expected shape (C, T, 2 or 3, n) with cell_channel < C, got {self.Y.shape}")
        self.n_channels, self.horizon, self.n = C, T, n
        #: length of a row direction (2 in the plane, 3 in space)
        self.dim = dim
        self.lags = np.ascontiguousarray(lags, dtype=float)
        conv = np.zeros_like(self.Y)
        for c in range(1, C):
            for t in range(T):
                conv[c, t] = np.tensordot(self.lags[c, t::-1], self.Y[0, : t + 1], axes=1)
        if self.lags.shape != (C, T) or not np.allclose(conv[1:], self.Y[1:], rtol=1e-12, atol=1e-12):
            raise ValueError("lags: the channels are not the stated convolutions of the inputs")
        nz = np.abs(self.Y[0]) > 0.0
        #: first nonzero column of each input row (R^-1 is upper triangular)
        self.first = np.ascontiguousarray(np.where(nz.any(-1), nz.argmax(-1), n), dtype=np.int64)
        #: channel Gram matrix Y Y' (C, T, dim, C, T, dim): inner products of rows
        self.gram = np.einsum("ctea,sufa->ctesuf", self.Y, self.Y)
        self.gram2 = np.ascontiguousarray(self.gram.reshape(dim * C * T, dim * C * T))
        g = self.gram[self.channel, self.stage, :, self.channel, self.stage, :]  # (F, dim, dim)
        jb = dim * (self.channel * T + self.stage)
        #: d_j' Gamma[jb_j] of each fixed row (F, dim C T): its inner products with every row
        gv = self.direction[:, 0:1] * self.gram2[jb]
        for e in range(1, dim):
            gv = gv + self.direction[:, e : e + 1] * self.gram2[jb + e]
        self.fixed_gv = np.ascontiguousarray(gv)
        #: 1 / norm of each fixed row in v-space
        self.fixed_inv_norm = 1.0 / np.sqrt(np.einsum("fe,feg,fg->f", self.direction, g, self.direction))


# --------------------------------------------------------------------------- kernel
# A row is (channel c, stage t, direction d): its v-space vector is d' Y[c, t]. With the
# channel Gram matrix Gamma = Y Y' flattened to (C T 2, C T 2) (precomputed, G2) and
# jb = 2 (c T + t), the working set keeps for each row q the vector GV[q] = d_q' Gamma[jb_q],
# so the inner product of row q with a new row (jb, d) is GV[q, jb] d0 + GV[q, jb + 1] d1.


@njit(cache=True, fastmath=_FASTMATH)
def _self_inner(G2, jb, d0, d1):
    return d0 * (G2[jb, jb] * d0 + G2[jb, jb + 1] * d1) + d1 * (G2[jb + 1, jb] * d0 + G2[jb + 1, jb + 1] * d1)


@njit(cache=True, fastmath=_FASTMATH)
def _store_row(G2, GV, q, jb, d0, d1):
    for a in range(GV.shape[1]):
        GV[q, a] = d0 * G2[jb, a] + d1 * G2[jb + 1, a]


@njit(cache=True, fastmath=_FASTMATH)
def _channels(Y, lags, first, x, off_i, use_off, y):
    """All channels ``y (C, T, dim)`` of the point ``x (n,)``: inputs ``Y[0] x``, the rest by convolution."""
    C, T, dim, n = Y.shape
    for t in range(T):
        for e in range(dim):
            s = 0.0
            for a in range(first[t, e], n):
                s += Y[0, t, e, a] * x[a]
            y[0, t, e] = s
    for c in range(1, C):
        for t in range(T):
            for e in range(dim):
                s = off_i[c, t, e] if use_off else 0.0
                for q in range(t + 1):
                    s += lags[c, t - q] * y[0, q, e]
                y[c, t, e] = s


@njit(cache=True, fastmath=_FASTMATH)
def _append(G2, GV, L, D, nw, jb, d0, d1, z):
    """Pivot of appending row (jb, d) to the ``LDL'`` of the working set's Gram; fills ``L[nw, :nw]``, ``z``."""
    gjj = _self_inner(G2, jb, d0, d1)
    for i in range(nw):
        g = GV[i, jb] * d0 + GV[i, jb + 1] * d1
        for m in range(i):
            g -= L[i, m] * z[m]
        z[i] = g  # z = L^-1 g
    dnew = gjj
    for i in range(nw):
        L[nw, i] = z[i] / D[i]
        dnew -= L[nw, i] * z[i]
    return dnew, gjj


@njit(cache=True, fastmath=_FASTMATH)
def _save_prefix(i, nw, widx, L, D, pre_n, pre_rows, pre_L, pre_D):
    """Keep the ``LDL'`` rows of the first ``nw`` working-set rows (all fixed) of robot ``i``."""
    nw = min(nw, pre_L.shape[1])
    for q in range(nw):
        pre_rows[i, q] = widx[q]
        pre_D[i, q] = D[q]
        for m in range(q):
            pre_L[i, q, m] = L[q, m]
    pre_n[i] = nw


@njit(cache=True, fastmath=_FASTMATH)
def _ldl_solve(L, D, nw, rhs, out):
    for i in range(nw):
        s = rhs[i]
        for m in range(i):
            s -= L[i, m] * out[m]
        out[i] = s
    for i in range(nw):
        out[i] /= D[i]
    _back_solve(L, nw, out)


@njit(cache=True, fastmath=_FASTMATH)
def _back_solve(L, nw, x):
    """``x <- L'^-1 x`` (unit lower ``L``), by rows of ``L`` (contiguous axpys, not strided columns)."""
    for i in range(nw - 1, 0, -1):
        xi = x[i]
        for m in range(i):
            x[m] -= L[i, m] * xi


@njit(cache=True, fastmath=_FASTMATH)
def _drop(q, nw, widx, wc, wt, wd, lam, dW, L, D, GV, w, pb):
    """Remove working-set entry ``q`` (delete its row and column of ``LDL'``, rank-1 update the rest)."""
    alpha = D[q]
    for r in range(q + 1, nw):
        w[r - 1] = L[r, q]
    for r in range(q + 1, nw):
        widx[r - 1] = widx[r]
        wc[r - 1] = wc[r]
        wt[r - 1] = wt[r]
        for e in range(wd.shape[1]):
            wd[r - 1, e] = wd[r, e]
        lam[r - 1] = lam[r]
        dW[r - 1] = dW[r]
        D[r - 1] = D[r]
        for a in range(GV.shape[1]):
            GV[r - 1, a] = GV[r, a]
        for m in range(q):
            L[r - 1, m] = L[r, m]
        for m in range(q + 1, r):
            L[r - 1, m - 1] = L[r, m]
    nw -= 1
    # trailing block: L22 D2 L22' + D_q l l' (Gill, Golub, Murray & Saunders 1974, method C1),
    # row by row (contiguous rows of L; column j's p_j = w_j and beta_j are known once row j is done)
    for r in range(q, nw):
        wr = w[r]
        for j in range(q, r):
            wr -= pb[0, j] * L[r, j]
            L[r, j] += pb[1, j] * wr
        dr_ = D[r] + alpha * wr * wr
        pb[0, r] = wr
        pb[1, r] = wr * alpha / dr_
        alpha = D[r] * alpha / dr_
        D[r] = dr_
    return nw


@njit(cache=True, fastmath=_FASTMATH)
def _solve_one(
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
    nF = ch.shape[0]
    K = A.shape[1]
    A_i = A[i]
    b_i = b[i]
    lim_i = lim[i]
    off_i = off[i]
    f_i = f[i]
    L, D, z, widx, wc, wt, wd, lam, lstar, dW, rhs, y, yf, GV, inW, y0, pb = work
    maxw = D.shape[0] - 1
    v = v_out[i]
    _channels(Y, lags, first, f_i, off_i, False, yf)  # Y f, for M_W f
    n_ch = 2 * C * T
    y_flat = y.reshape(n_ch)
    yf_flat = yf.reshape(n_ch)
    off_flat = off_i.reshape(n_ch)
    for a in range(n_ch):
        y0[a] = off_flat[a] - yf_flat[a]  # channels of v = -f
    for j in range(nF + T * K):
        inW[j] = False
    nw = 0
    # equalities first, then the previous working set (hot start), all with lambda = 0 (dual feasible)
    # Stored working sets list their fixed rows first, ascending, then their cell rows. The
    # LDL' rows of a prefix of fixed rows equal to the previous step's prefix are reused
    # (fixed rows do not change between steps; a steady working set costs no factorisation).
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
            if j >= nF:  # cell row of stage j - nF: the current edge whose normal is closest to the stored one
                t = j - nF
                best = -1
                bc = _MATCH_COS
                for k in range(K):
                    if np.isfinite(b_i[k]):
                        cs = A_i[k, 0] * ws_dir[i, q - n_eq, 0] + A_i[k, 1] * ws_dir[i, q - n_eq, 1]
                        if cs >= bc:
                            bc = cs
                            best = k
                if best < 0:
                    continue
                j = nF + t * K + best
        if j >= nF and not saved:  # end of the fixed rows: keep their factor for the next step
            _save_prefix(i, nw, widx, L, D, pre_n, pre_rows, pre_L, pre_D)
            saved = True
        if inW[j] or nw >= maxw:
            continue
        if j < nF:
            c, t, d0, d1 = ch[j], st[j], dr[j, 0], dr[j, 1]
            d = coef[j] * lim_i[c]
        else:
            t = (j - nF) // K
            k = j - nF - t * K
            c, d0, d1 = cell_ch, A_i[k, 0], A_i[k, 1]
            d = b_i[k]
        d -= d0 * off_i[c, t, 0] + d1 * off_i[c, t, 1]
        if not np.isfinite(d):
            continue
        jb = 2 * (c * T + t)
        if reuse and j < nF and nw < n_pre and pre_rows[i, nw] == j:
            for m in range(nw):
                L[nw, m] = pre_L[i, nw, m]
            D[nw] = pre_D[i, nw]
        else:
            reuse = False
            dnew, gjj = _append(G2, GV, L, D, nw, jb, d0, d1, z)
            if dnew <= _SINGULAR * gjj:
                if q < n_eq:
                    return INFEASIBLE, 0  # dependent equalities (not produced by the builders)
                continue
            D[nw] = dnew
        if j < nF:
            for a in range(GV.shape[1]):
                GV[nw, a] = GVF[j, a]
        else:
            _store_row(G2, GV, nw, jb, d0, d1)
        widx[nw], wc[nw], wt[nw], wd[nw, 0], wd[nw, 1] = j, c, t, d0, d1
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
            rhs[q] = -(dW[q] + wd[q, 0] * yf[wc[q], wt[q], 0] + wd[q, 1] * yf[wc[q], wt[q], 1])
        _ldl_solve(L, D, nw, rhs, lstar)
        block = -1
        alpha = 1.0
        for q in range(n_eq, nw):
            if lstar[q] < 0.0:
                a_q = lam[q] / (lam[q] - lstar[q])
                # ties (all at 0 after a hot start, where lambda_W = 0): the most negative lambda*
                # first (measured: 5 % fewer iterations, 8 % less time than the first-index rule)
                if block < 0 or a_q < alpha or (a_q == alpha and lstar[q] < lstar[block]):
                    alpha = a_q
                    block = q
        if block >= 0 and lam[block] == 0.0:
            # a zero step (every hot-started row has lambda = 0): all rows with lambda = 0 and
            # lambda* < 0 block at once; dropping them together keeps lambda (dual feasible)
            # and saves the lambda* solves between single drops, after which most of them
            # would go anyway (measured at N = 100: 24 % fewer iterations, 3 % less kernel time)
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
        # channels of the primal point v = -f - M_W' lambda: y = off - Y f - sum_q lambda_q Y m_q',
        # with Y m_q' = GV[q] (the row's Gram vector), so v itself is formed only at the optimum
        for a in range(n_ch):
            y_flat[a] = y0[a]
        for q in range(nw):
            lq = lam[q]
            for a in range(n_ch):
                y_flat[a] -= lq * GV[q, a]
        worst = 0.0
        jw = -1
        for j in range(nF):
            if not inW[j]:
                c = ch[j]
                t = st[j]
                g = dr[j, 0] * y[c, t, 0] + dr[j, 1] * y[c, t, 1] - coef[j] * lim_i[c]
                if g > primal_tol and g * fnorm[j] > worst:
                    worst = g * fnorm[j]
                    jw = j
        for t in range(T):
            jb = 2 * (cell_ch * T + t)
            for k in range(K):
                j = nF + t * K + k
                if not inW[j]:
                    g = A_i[k, 0] * y[cell_ch, t, 0] + A_i[k, 1] * y[cell_ch, t, 1] - b_i[k]
                    if g > primal_tol:  # per unit row norm (computed only for violated rows)
                        g /= np.sqrt(_self_inner(G2, jb, A_i[k, 0], A_i[k, 1]))
                        if g > worst:
                            worst = g
                            jw = j
        if jw < 0:
            flag = SOLVED
            for a in range(n):
                v[a] = -f_i[a]
            for q in range(nw):
                c, t, d0, d1, lq = wc[q], wt[q], wd[q, 0], wd[q, 1], lam[q]
                for a in range(n):
                    v[a] -= lq * (d0 * Y[c, t, 0, a] + d1 * Y[c, t, 1, a])
            for c in range(C):
                for t in range(T):
                    y_out[i, c, t, 0] = y[c, t, 0]
                    y_out[i, c, t, 1] = y[c, t, 1]
            break
        if jw < nF:
            c, t, d0, d1 = ch[jw], st[jw], dr[jw, 0], dr[jw, 1]
            d = coef[jw] * lim_i[c]
        else:
            t = (jw - nF) // K
            k = jw - nF - t * K
            c, d0, d1 = cell_ch, A_i[k, 0], A_i[k, 1]
            d = b_i[k]
        d -= d0 * off_i[c, t, 0] + d1 * off_i[c, t, 1]
        jb = 2 * (c * T + t)
        dnew, gjj = _append(G2, GV, L, D, nw, jb, d0, d1, z)
        lam_new = 0.0
        if dnew <= _SINGULAR * gjj or nw >= maxw:
            # m_j = M_W' x: move lambda along (-x, 1) until an inequality multiplier of W reaches 0
            for q in range(nw):
                lstar[q] = z[q] / D[q]
            _back_solve(L, nw, lstar)  # x = G^-1 g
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
            dnew, gjj = _append(G2, GV, L, D, nw, jb, d0, d1, z)
            if dnew <= _SINGULAR * gjj:
                flag = INFEASIBLE
                break
        _store_row(G2, GV, nw, jb, d0, d1)
        D[nw] = dnew
        widx[nw], wc[nw], wt[nw], wd[nw, 0], wd[nw, 1] = jw, c, t, d0, d1
        lam[nw] = lam_new
        dW[nw] = d
        inW[jw] = True
        nw += 1
    # keep the working set (inequalities with lambda > 0) for the next step's hot start:
    # fixed rows first, ascending (insertion sort; the order is usually unchanged), then cell rows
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
        if lam[q] > 0.0 and widx[q] >= nF:  # stored as its stage and normal: the next cell has other edges
            ws[i, m] = nF + wt[q]
            ws_dir[i, m, 0] = wd[q, 0]
            ws_dir[i, m, 1] = wd[q, 1]
            m += 1
    ws_n[i] = m
    return flag, it


@njit(cache=True, fastmath=_FASTMATH, nogil=True)
def _solve_range(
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
    C, T, _, n = Y.shape
    maxw = n
    K = A.shape[1]
    work = (
        np.zeros((maxw + 1, maxw + 1)),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty(maxw + 1, dtype=np.int64),
        np.empty((maxw + 1, 2)),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty(maxw + 1),
        np.empty((C, T, 2)),
        np.empty((C, T, 2)),
        np.empty((maxw + 1, 2 * C * T)),
        np.empty(ch.shape[0] + T * K, dtype=np.bool_),
        np.empty(2 * C * T),
        np.empty((2, maxw + 1)),
    )
    for i in range(lo, hi):
        if skip[i]:
            flags[i] = SKIPPED
            iters[i] = 0
            ws_n[i] = 0
            continue
        fl, it = _solve_one(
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


def run_chunked(kernel, n_items: int, n_threads: int, args: tuple, grain: int = 4) -> None:
    """Call ``kernel(lo, hi, *args)`` over ``[0, n_items)`` in ``n_threads`` threads.

    The range is cut into ``grain * n_threads`` contiguous chunks that the
    threads take in turn, so a thread whose core is busy with another process
    does fewer of them (a fixed split waits for the slowest). ``kernel`` must
    release the GIL (``nogil=True``) and write disjoint rows per chunk.
    """
    if n_threads <= 1 or n_items <= 1:
        kernel(0, n_items, *args)
        return
    n_chunks = min(n_items, grain * n_threads)
    counter = itertools.count()  # next() is atomic under the GIL

    def work():
        while (c := next(counter)) < n_chunks:
            kernel(c * n_items // n_chunks, (c + 1) * n_items // n_chunks, *args)

    workers = [threading.Thread(target=work) for _ in range(n_threads - 1)]
    for w in workers:
        w.start()
    work()
    for w in workers:
        w.join()


def _chunks(n_robots: int) -> int:
    """Threads for a solve over ``n_robots`` (the policy of :mod:`bvcnav.threads`, lower threshold)."""
    if n_robots < PARALLEL_MIN_N or threading.current_thread() is not threading.main_thread():
        return 1
    return min(threads.n_chunks(threads.PARALLEL_MIN_N), n_robots)


@dataclass(frozen=True, eq=False)
class QPSolution:
    """Solutions of :meth:`BatchedQP.solve` (NaN rows where a robot's flag is not :data:`SOLVED`).

    Attributes
    ----------
    v : (N, n) float array
        Optimal point in least-distance coordinates.
    channels : (N, C, T, dim) float array
        The channels at the optimum (``Y v + off``: inputs, positions, ...).
    flags, iterations : (N,) int arrays
        Exit flag and active-set iterations of each robot.
    """

    v: np.ndarray
    channels: np.ndarray
    flags: np.ndarray
    iterations: np.ndarray


class BatchedQP:
    """Solver workspace of N robots' QPs of one :class:`RowPattern`, with per-robot hot starts.

    Parameters
    ----------
    pattern : RowPattern
    iter_limit : int
        Active-set iterations per robot; reaching it is :data:`ITERATION_LIMIT`.
    primal_tol : float
        Largest accepted row violation at the optimum (units of the row: m, m/s).
    hot_start : bool
        Start each robot from its previous working set.
    """

    #: the compiled solve over a range of robots, and the row dimensions it handles
    _kernel = staticmethod(_solve_range)
    _dims: tuple[int, ...] = (2,)

    def __init__(self, pattern: RowPattern, iter_limit: int = 1000, primal_tol: float = 1e-9, hot_start: bool = True):
        if pattern.dim not in self._dims:
            raise ValueError(
                f"pattern: expected rows of dimension {self._dims}, got {pattern.dim}"
                " (3D rows: bvcnav.space3d.qp_batch3d.BatchedQP3D)"
            )
        self.pattern = pattern
        self.iter_limit = int(iter_limit)
        self.primal_tol = float(primal_tol)
        self.hot_start = bool(hot_start)
        self._ws = np.zeros((0, pattern.n), dtype=np.int64)
        self._ws_dir = np.zeros((0, pattern.n, pattern.dim))
        self._ws_n = np.zeros(0, dtype=np.int64)
        self.reset_warm_start(0)
        #: exit flag and active-set iterations of each robot's last solve
        self.flags = np.zeros(0, dtype=np.int64)
        self.iterations = np.zeros(0, dtype=np.int64)

    def reset_warm_start(self, n_robots: int) -> None:
        """Forget every working set (and size the workspace for ``n_robots``)."""
        n = self.pattern.n
        self._ws = np.zeros((n_robots, n), dtype=np.int64)
        self._ws_dir = np.zeros((n_robots, n, self.pattern.dim))
        self._ws_n = np.zeros(n_robots, dtype=np.int64)
        # factor of each robot's leading fixed rows (n x n floats per robot: 12.8 kB at T = 20)
        self._pre_n = np.zeros(n_robots, dtype=np.int64)
        self._pre_rows = np.zeros((n_robots, n), dtype=np.int64)
        self._pre_L = np.zeros((n_robots, n, n))
        self._pre_D = np.zeros((n_robots, n))

    def solve(self, f, A, b, limits, offsets, skip):
        """Solve every robot's QP.

        Parameters
        ----------
        f : (N, n) float array
            Linear cost in ``v``.
        A : (N, K, dim), b : (N, K) float arrays
            Cell half-planes (half-spaces in 3D) on the position channel (``b = inf``: absent row).
        limits : (N, C) float array
            Per-robot channel limits (fixed rows' bounds are ``bound_coef * limits``).
        offsets : (N, C, T, dim) float array
            Initial-state terms of the channels.
        skip : (N,) bool array
            Robots not to solve (flag :data:`SKIPPED`, ``v`` NaN).

        Returns
        -------
        QPSolution
        """
        P = self.pattern
        N = len(f)
        if len(self._ws_n) != N or not self.hot_start:
            self.reset_warm_start(N)
        # written by the kernel for solved robots; the rest are set to NaN below
        v = np.empty((N, P.n))
        y = np.empty((N, P.n_channels, P.horizon, P.dim))
        flags = np.zeros(N, dtype=np.int64)
        iters = np.zeros(N, dtype=np.int64)
        args = (
            P.Y,
            P.lags,
            P.first,
            P.gram2,
            P.channel,
            P.stage,
            P.direction,
            P.bound_coef,
            P.fixed_inv_norm,
            P.n_eq,
            P.cell_channel,
            np.ascontiguousarray(A, dtype=float),
            np.ascontiguousarray(b, dtype=float),
            np.ascontiguousarray(limits, dtype=float),
            np.ascontiguousarray(offsets, dtype=float),
            np.ascontiguousarray(f, dtype=float),
            np.ascontiguousarray(skip, dtype=np.bool_),
            self._ws,
            self._ws_dir,
            self._ws_n,
            self._pre_n,
            self._pre_rows,
            self._pre_L,
            self._pre_D,
            P.fixed_gv,
            self.iter_limit,
            self.primal_tol,
            v,
            y,
            flags,
            iters,
        )
        # threads over chunks of robots (the kernel releases the GIL); a numba prange
        # version measured 1.5x slower per robot (its parfor body is compiled for arrays
        # of unknown layout)
        run_chunked(self._kernel, N, _chunks(N), args)
        bad = flags != SOLVED
        v[bad] = np.nan
        y[bad] = np.nan
        self.flags = flags
        self.iterations = iters
        return QPSolution(v, y, flags, iters)
