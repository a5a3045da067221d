"""Model-predictive BVC controller for differential-drive robots: sequential convex QPs over the unicycle.

Notation (per robot; all arrays carry a leading robot axis N)::

    x_t = (p_t, theta_t)     p in m, theta in rad, t = 0..T
    u_t = (v_t, omega_t)     m/s, rad/s, constant over step t (t = 0..T-1)
    p_{t+1} = p_t + v_t dt sinc(h_t) e(theta_t + h_t),   h_t = omega_t dt / 2,
    theta_{t+1} = theta_t + omega_t dt                   (the exact arc, bvcnav.unicycle)

    minimise   sum_{t=1}^{T-1} q ||p_t - g||^2 + qf ||p_T - g||^2 + r sum_t ||u_t / u_max||^2
    subject to A_cell p_t <= b_cell,  t = 1..T          (every planned position in the current cell)
               0 <= v_t <= v_cap,  |omega_t| <= omega_max
               |v_t - v_{t-1}| <= a dt,  |omega_t - omega_{t-1}| <= alpha dt   (t = 0: last executed command)

Positions are measured in steps ``l = max_speed dt`` from the robot and inputs in
units of their limits, so the weights and tolerances do not depend on the scene.

**Sequential convex programming.** The positions are linearised about a
nominal plan ``u_bar`` (``p_t ~ p_bar_t + J_t (u - u_bar)``, with the exact
Jacobians of the arc chords: :func:`plan_jacobians`), which turns the problem
into a QP with linear constraints (the acceleration limits are linear in the
inputs). All robots' QPs are one block-diagonal OSQP problem with a fixed
sparsity pattern (only values and bounds change from step to step), with a
trust region ``|u - u_bar| <= rho u_max``. The nominal is the better (exact
cost) of two plans that satisfy every constraint exactly: the previous plan
shifted by one step, and a rollout of the geometric unicycle law
(:mod:`bvcnav.controllers.diffdrive`) whose every arc is inside the cell. The
linearised QP is then feasible at ``u_bar``; a QP solution is accepted only if
its exact rollout keeps every planned position in the cell and lowers the
exact cost (a trust-region SCP step; ``iterations`` re-linearisations).

**Safety.** The executed first step must pass the exact arc-in-cell test
(:func:`bvcnav.unicycle.arc_cell_violation`: the whole swept arc, not only its
end); otherwise, and whenever OSQP returns no solution, the robot takes the
geometric diffdrive step (which shortens its arc until it is inside, down to
turning in place; counted in ``solver_failures``). A stop is always feasible
under the acceleration limits because the speed is capped at
``min(max_speed, max_accel dt)`` (:meth:`bvcnav.unicycle.UnicycleLimits.speed_cap`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..cells import closest_points
from ..geometry.halfplanes import HalfPlanes, cell_halfplanes, max_violation
from ..scenarios.model import Scenario
from ..unicycle import arc_cell_violation
from .base import StepInput, StepOutput
from .diffdrive import DiffDriveController

__all__ = ["DiffDriveMPCController", "plan_jacobians", "plan_rollout"]

#: OSQP's infinity.
_INF = 1e30
#: Targets farther than this many steps (times the horizon) are pulled in along their direction.
_TARGET_REACH = 2.0


def _sinc_and_derivative(h):
    """``sinc(h) = sin(h)/h`` and its derivative, with the series near 0."""
    small = np.abs(h) < 1e-4
    hs = np.where(small, 1.0, h)
    s = np.where(small, 1.0 - h * h / 6.0, np.sin(hs) / hs)
    ds = np.where(small, -h / 3.0, (hs * np.cos(hs) - np.sin(hs)) / (hs * hs))
    return s, ds


def plan_rollout(p0, theta0, u, dt: float):
    """Exact unicycle rollout of a plan.

    Parameters
    ----------
    p0 : (N, 2) array, m
    theta0 : (N,) array, rad
    u : (N, T, 2) array, (m/s, rad/s)
    dt : float, s

    Returns
    -------
    p : (N, T+1, 2) float array, m
    theta : (N, T+1) float array, rad (not wrapped)
    chords : (N, T, 2) float array, m (``p_{t+1} - p_t``)
    """
    u = np.asarray(u, dtype=float)
    w = u[..., 1]
    theta = np.concatenate([np.asarray(theta0, float)[:, None], theta0[:, None] + dt * np.cumsum(w, axis=1)], axis=1)
    h = 0.5 * w * dt
    s, _ = _sinc_and_derivative(h)
    length = u[..., 0] * dt * s
    phi = theta[:, :-1] + h
    chords = np.stack([length * np.cos(phi), length * np.sin(phi)], axis=-1)
    p = np.concatenate([np.asarray(p0, float)[:, None, :], p0[:, None, :] + np.cumsum(chords, axis=1)], axis=1)
    return p, theta, chords


def plan_jacobians(theta0, u, dt: float) -> np.ndarray:
    """Exact Jacobians of the planned positions with respect to the inputs.

    With ``c_s = L_s e(phi_s)`` the chord of step s (``L_s = v_s dt sinc(h_s)``,
    ``phi_s = theta_s + h_s``) and ``perp(x, y) = (-y, x)``::

        d p_{t+1} / d v_s     = dt sinc(h_s) e(phi_s)                               (s <= t)
        d p_{t+1} / d omega_s = v_s dt^2/2 sinc'(h_s) e(phi_s) + dt/2 perp(c_s)
                                + dt sum_{r=s+1}^{t} perp(c_r)                      (s <= t)

    (``omega_s`` turns every later chord by ``dt``).

    Parameters
    ----------
    theta0 : (N,) array, rad
    u : (N, T, 2) array, (m/s, rad/s)
    dt : float, s

    Returns
    -------
    (N, T, 2, 2T) float array: ``J[:, t]`` is ``d p_{t+1} / d (v_0, omega_0, v_1, ...)``.
    """
    u = np.asarray(u, dtype=float)
    n, T, _ = u.shape
    theta0 = np.asarray(theta0, dtype=float)
    _, theta, chords = plan_rollout(np.zeros((n, 2)), theta0, u, dt)
    h = 0.5 * u[..., 1] * dt
    s, ds = _sinc_and_derivative(h)
    phi = theta[:, :-1] + h
    e = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # (N, T, 2)
    perp = np.stack([-chords[..., 1], chords[..., 0]], axis=-1)
    dv = (dt * s)[..., None] * e  # (N, S, 2)
    dw_own = (u[..., 0] * dt * dt * 0.5 * ds)[..., None] * e + 0.5 * dt * perp
    cum = np.cumsum(perp, axis=1)  # C_t = sum_{r<=t} perp(c_r)
    later = dt * (cum[:, :, None, :] - cum[:, None, :, :])  # (N, t, s, 2): dt sum_{r=s+1}^{t}
    causal = (np.arange(T)[:, None] >= np.arange(T)[None, :])[None, :, :, None]  # s <= t
    J = np.zeros((n, T, 2, T, 2))
    J[..., 0] = np.where(causal, dv[:, None, :, :], 0.0).transpose(0, 1, 3, 2)
    J[..., 1] = np.where(causal, dw_own[:, None, :, :] + later, 0.0).transpose(0, 1, 3, 2)
    return J.reshape(n, T, 2, 2 * T)


class _Layout:
    """Fixed sparsity of the batched QP of N robots, horizon T, K half-planes per cell.

    Rows per robot: ``2T`` input bounds, ``2(T-1)`` input differences
    (acceleration limits), ``T K`` cell rows (stage t's row uses the inputs
    before it). Values are given per robot in that order; ``perm`` maps them
    to OSQP's CSC order.
    """

    def __init__(self, n: int, T: int, K: int):
        import scipy.sparse as sp

        nv = 2 * T
        rows, cols = [np.arange(nv)], [np.arange(nv)]
        d = np.arange(2, nv)
        rows += [nv + d - 2, nv + d - 2]
        cols += [d, d - 2]
        base = nv + 2 * (T - 1)
        t, k, j = np.meshgrid(np.arange(T), np.arange(K), np.arange(nv), indexing="ij")
        keep = j < 2 * (t + 1)
        self.cell_keep = keep  # (T, K, nv): structural entries of the cell rows
        rows.append((base + t * K + k)[keep])
        cols.append(j[keep])
        r1, c1 = np.concatenate(rows), np.concatenate(cols)
        self.n, self.T, self.K, self.nv, self.m = n, T, K, nv, base + T * K
        self.nnz = len(r1)
        self.fixed = np.concatenate([np.ones(nv), np.ones(nv - 2), -np.ones(nv - 2)])
        iu, ju = np.triu_indices(nv)
        self.P_rows, self.P_cols = iu, ju
        R = (r1[None, :] + self.m * np.arange(n)[:, None]).ravel()
        C = (c1[None, :] + nv * np.arange(n)[:, None]).ravel()
        A = sp.csc_matrix((np.arange(1, len(R) + 1, dtype=float), (R, C)), shape=(n * self.m, n * nv))
        self.A_perm = A.data.astype(np.int64) - 1
        PR = (iu[None, :] + nv * np.arange(n)[:, None]).ravel()
        PC = (ju[None, :] + nv * np.arange(n)[:, None]).ravel()
        P = sp.csc_matrix((np.arange(1, len(PR) + 1, dtype=float), (PR, PC)), shape=(n * nv, n * nv))
        self.P_perm = P.data.astype(np.int64) - 1
        self.A_pattern = A
        self.P_pattern = P


class DiffDriveMPCController(DiffDriveController):
    """MPC over the unicycle model for differential-drive robots (module docstring).

    Parameters
    ----------
    horizon : int
        T, planned steps (default 8).
    q, qf, r : float
        Stage, terminal and input weights (positions in steps ``max_speed dt``,
        inputs in units of their limits).
    trust : float
        Trust region ``|u - u_bar| <= trust * u_max`` per input (in (0, 1]).
    iterations : int
        SCP iterations (QP solves) per step.
    cell_margin : float
        Planned positions are kept this many steps inside the cell (absorbs the
        QP's tolerance).
    max_turn_rate, turn_angle, max_accel, max_turn_accel, turn_when_blocked
        As :class:`~bvcnav.controllers.diffdrive.DiffDriveController` (its
        geometric law gives the nominal plan and the fallback).
    eps, max_iter : float, int
        OSQP absolute/relative tolerance (in steps and input units) and iteration
        limit. A loose solve is safe: every QP plan is checked exactly and kept only
        if it is feasible and cheaper than the nominal (on circle(100), 1e-3 / 100
        iterations took 10 ms per solve versus 840 ms for 1e-5 / 4000, with the
        same number of accepted plans).
    """

    name = "diffdrive_mpc"

    def __init__(
        self,
        horizon: int = 8,
        q: float = 1.0,
        qf: float = 10.0,
        r: float = 0.01,
        trust: float = 0.5,
        iterations: int = 1,
        cell_margin: float = 1e-3,
        max_turn_rate: float | None = None,
        turn_angle: float = math.pi / 8,
        max_accel: float | None = None,
        max_turn_accel: float | None = None,
        turn_when_blocked: bool = True,
        eps: float = 1e-3,
        max_iter: int = 100,
    ):
        super().__init__(max_turn_rate, turn_angle, max_accel, max_turn_accel, turn_when_blocked)
        if not (isinstance(horizon, int) and 1 <= horizon <= 50):
            raise ValueError(f"horizon: expected an integer in [1, 50], got {horizon!r}")
        if not (isinstance(iterations, int) and iterations >= 1):
            raise ValueError(f"iterations: expected an integer >= 1, got {iterations!r}")
        for key, val in (("q", q), ("qf", qf), ("r", r), ("cell_margin", cell_margin)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise ValueError(f"{key}: expected a number >= 0, got {val!r}")
        if not (isinstance(trust, (int, float)) and 0 < trust <= 1):
            raise ValueError(f"trust: expected a number in (0, 1], got {trust!r}")
        self.horizon, self.q, self.qf, self.r = horizon, float(q), float(qf), float(r)
        self.trust, self.iterations, self.cell_margin = float(trust), iterations, float(cell_margin)
        self.eps, self.max_iter = float(eps), int(max_iter)

    def reset(self, scenario: Scenario) -> None:
        super().reset(scenario)
        self._plan: np.ndarray | None = None  # (N, T, 2) last accepted plan
        self._layout: _Layout | None = None
        self._solver = None
        d = self.diagnostics
        d.fallbacks = 0  # type: ignore[attr-defined]
        d.accepted = 0  # type: ignore[attr-defined]

    # ---------------------------------------------------------------- pieces
    def _scales(self, n: int):
        """(N, 2) input units (v_max, omega_max) and (N,) step length l (m)."""
        vmax = np.broadcast_to(np.asarray(self.limits.speed_cap(self.scenario.dt), dtype=float), (n,))
        scale = np.stack([vmax, np.full(n, self.limits.max_turn_rate)], axis=1)
        return scale, np.broadcast_to(np.asarray(self.limits.max_speed, float), (n,)) * self.scenario.dt

    def _bounds(self, n: int):
        """Hard input bounds (N, T, 2) lo/hi and per-step difference bounds (2,) (inf: none), m/s and rad/s."""
        dt, T = self.scenario.dt, self.horizon
        scale, _ = self._scales(n)
        lo = np.zeros((n, T, 2))
        lo[..., 1] = -scale[:, None, 1]
        hi = np.broadcast_to(scale[:, None, :], (n, T, 2)).copy()
        lim = self.limits
        dmax = np.array(
            [
                lim.max_accel * dt if lim.max_accel is not None else np.inf,
                lim.max_turn_accel * dt if lim.max_turn_accel is not None else np.inf,
            ]
        )
        prev = np.stack([self.v, self.omega], axis=1)
        lo[:, 0] = np.maximum(lo[:, 0], prev - dmax)
        hi[:, 0] = np.minimum(hi[:, 0], prev + dmax)
        return lo, hi, dmax

    def _feasible(self, hp: HalfPlanes, p, th, u, lo, hi, dmax):
        """(N,) whether plan ``u (N, T, 2)`` meets every constraint exactly; and its positions."""
        pos, _, _ = plan_rollout(p, th, u, self.scenario.dt)
        tol = 1e-12 * (1.0 + np.abs(hi))
        ok = ((u >= lo - tol) & (u <= hi + tol)).all(axis=(1, 2))
        ok &= (np.abs(np.diff(u, axis=1)) <= dmax + 1e-12).all(axis=(1, 2))
        allowed = np.maximum(0.0, max_violation(hp, p))[:, None]  # never worse than the robot already is
        ok &= (max_violation(hp, pos[:, 1:]) <= allowed + 1e-12).all(axis=1)
        return ok, pos

    def _cost(self, pos, u, goal, ell, scale):
        """(N,) exact cost of plans with positions ``pos (N, T+1, 2)``."""
        e = (pos[:, 1:] - goal[:, None, :]) / ell[:, None, None]
        w = np.full(self.horizon, self.q)
        w[-1] = self.qf
        return np.einsum("t,nt->n", w, (e * e).sum(-1)) + self.r * ((u / scale[:, None, :]) ** 2).sum(axis=(1, 2))

    def _nominal(self, cells, hp, p, goal, aims, lo, hi, dmax):
        """The nominal plan (N, T, 2): geometric rollout or the shifted previous plan, whichever costs less."""
        T, n = self.horizon, len(p)
        u = np.zeros((n, T, 2))
        q, th, vp, wp = p, self.headings, self.v, self.omega
        for t in range(T):  # the geometric law with the cell held fixed: every arc inside it
            q, th, vp, wp, _ = self.geometric_arcs(cells, q, th, aims, vp, wp)
            u[:, t, 0], u[:, t, 1] = vp, wp
        scale, ell = self._scales(n)
        ok, pos = self._feasible(hp, p, self.headings, u, lo, hi, dmax)
        cost = np.where(ok, self._cost(pos, u, goal, ell, scale), np.inf)
        if self._plan is not None and len(self._plan) == n:
            shifted = np.concatenate([self._plan[:, 1:], self._plan[:, -1:]], axis=1)
            ok2, pos2 = self._feasible(hp, p, self.headings, shifted, lo, hi, dmax)
            c2 = np.where(ok2, self._cost(pos2, shifted, goal, ell, scale), np.inf)
            better = c2 < cost
            u[better], cost[better] = shifted[better], c2[better]
        return u, cost

    def _build(self, n: int, K: int) -> None:
        import osqp

        L = _Layout(n, self.horizon, K)
        self._layout = L
        s = osqp.OSQP()
        P0 = L.P_pattern.copy()  # same pattern, a convex placeholder (the identity; explicit zeros kept)
        P0.data = (L.P_rows == L.P_cols).astype(float)[None, :].repeat(n, 0).ravel()[L.P_perm]
        A0 = L.A_pattern.copy()
        A0.data = np.ones_like(A0.data)
        s.setup(
            P0,
            np.zeros(n * L.nv),
            A0,
            np.full(n * L.m, -_INF),
            np.full(n * L.m, _INF),
            verbose=False,
            eps_abs=self.eps,
            eps_rel=self.eps,
            max_iter=self.max_iter,
            polishing=False,
            warm_starting=True,
        )
        self._solver = s

    def _qp_step(self, hp: HalfPlanes, p, goal, ubar, lo, hi, dmax):
        """Solve the linearised QP about ``ubar``; returns its plans (N, T, 2) (NaN: no solution)."""
        n, T, K = len(p), self.horizon, hp.n_rows
        L = self._layout
        if L is None or L.n != n or L.K < K:
            self._build(n, max(K + 2, 8))
            L = self._layout
        assert L is not None and self._solver is not None
        if K < L.K:  # pad to the layout's rows: (1, 0) . p <= inf
            pad = L.K - K
            hp = HalfPlanes(
                np.concatenate([hp.A, np.broadcast_to([1.0, 0.0], (n, pad, 2))], axis=1),
                np.concatenate([hp.b, np.full((n, pad), np.inf)], axis=1),
                np.concatenate([hp.mask, np.zeros((n, pad), bool)], axis=1),
                hp.empty,
                hp.origin,
                None if hp.b_local is None else np.concatenate([hp.b_local, np.full((n, pad), np.inf)], axis=1),
            )
        dt = self.scenario.dt
        scale, ell = self._scales(n)
        sc2 = np.tile(scale, (1, T))  # (N, 2T): u = sc2 * x
        xbar = (ubar.reshape(n, -1)) / sc2
        pos, _, _ = plan_rollout(p, self.headings, ubar, dt)
        pb = (pos[:, 1:] - p[:, None, :]) / ell[:, None, None]  # (N, T, 2) in steps, relative to p
        J = plan_jacobians(self.headings, ubar, dt) * sc2[:, None, None, :] / ell[:, None, None, None]
        g = (goal - p) / ell[:, None]
        reach = _TARGET_REACH * T
        dist = np.linalg.norm(g, axis=1, keepdims=True)
        g = np.where(dist > reach, g * reach / np.maximum(dist, 1e-300), g)
        wq = np.full(T, self.q)
        wq[-1] = self.qf
        # cost: sum_t w_t ||pb_t + J_t (x - xbar) - g||^2 + r ||x||^2
        c = pb - np.einsum("ntdj,nj->ntd", J, xbar) - g[:, None, :]
        P = 2.0 * (np.einsum("t,ntdi,ntdj->nij", wq, J, J) + self.r * np.eye(2 * T)[None])
        qv = 2.0 * np.einsum("t,ntdi,ntd->ni", wq, J, c)
        # bounds: hard limits within the trust region around xbar
        xlo = np.maximum(lo.reshape(n, -1) / sc2, xbar - self.trust)
        xhi = np.minimum(hi.reshape(n, -1) / sc2, xbar + self.trust)
        dl = np.tile(dmax, T - 1)[None, :] / sc2[:, 2:]
        # cell rows: a_k . (pb_t + J_t (x - xbar)) <= b_k (relative, in steps), kept feasible at xbar
        if hp.b_local is not None and hp.origin is not None:
            brel = hp.b_local - np.einsum("nkd,nd->nk", hp.A, p - hp.origin)
        else:
            brel = hp.b - np.einsum("nkd,nd->nk", hp.A, p)
        brel = brel / ell[:, None]
        AJ = np.einsum("nkd,ntdj->ntkj", hp.A, J)  # (N, T, K, 2T)
        slack = brel[:, None, :] - np.einsum("nkd,ntd->ntk", hp.A, pb)
        ub_cell = np.einsum("ntkj,nj->ntk", AJ, xbar) + np.maximum(slack - self.cell_margin, 0.0)
        ub_cell = np.where(hp.mask[:, None, :] & np.isfinite(ub_cell), ub_cell, _INF)
        lo_all = np.concatenate([xlo, -np.minimum(dl, _INF), np.full((n, T * L.K), -_INF)], axis=1)
        hi_all = np.concatenate([xhi, np.minimum(dl, _INF), ub_cell.reshape(n, -1)], axis=1)
        empty = hp.empty
        lo_all[empty], hi_all[empty] = -_INF, _INF
        lo_all[empty, : 2 * T] = xbar[empty]
        hi_all[empty, : 2 * T] = xbar[empty]
        Avals = np.concatenate([np.broadcast_to(L.fixed, (n, len(L.fixed))), AJ[:, L.cell_keep]], axis=1).ravel()
        Pvals = P[:, L.P_rows, L.P_cols].ravel()
        s = self._solver
        s.update(q=qv.ravel(), l=lo_all.ravel(), u=hi_all.ravel(), Px=Pvals[L.P_perm], Ax=Avals[L.A_perm])
        s.warm_start(x=xbar.ravel().copy())
        t0 = time.perf_counter()
        res = s.solve(raise_error=False)
        self.diagnostics.solve_times.append(time.perf_counter() - t0)
        x = res.x
        if x is None or not np.all(np.isfinite(x)):
            return np.full_like(ubar, np.nan)
        return (np.asarray(x).reshape(n, -1) * sc2).reshape(n, T, 2)

    # ------------------------------------------------------------------ step
    def step(self, inp: StepInput) -> StepOutput:
        cells = self.cells_of(inp)
        assert self.headings is not None
        sc = self.scenario
        p = np.asarray(inp.positions, dtype=float)
        goal = np.asarray(inp.targets, dtype=float)
        n = len(p)
        hp = cell_halfplanes(cells)
        aims, _ = closest_points(cells, goal)
        aims = np.where(np.isfinite(aims), aims, p)
        lo, hi, dmax = self._bounds(n)
        u, cost = self._nominal(cells, hp, p, goal, aims, lo, hi, dmax)
        scale, ell = self._scales(n)
        for _ in range(self.iterations):
            cand = self._qp_step(hp, p, goal, u, lo, hi, dmax)
            cand = np.clip(np.nan_to_num(cand, nan=0.0), lo, hi)  # OSQP tolerance: back onto the hard box
            ok, pos = self._feasible(hp, p, self.headings, cand, lo, hi, dmax)
            c = np.where(ok, self._cost(pos, cand, goal, ell, scale), np.inf)
            better = c < cost
            u[better], cost[better] = cand[better], c[better]
            self.diagnostics.accepted += int(better.sum())  # type: ignore[attr-defined]
        v0, w0 = u[:, 0, 0].copy(), u[:, 0, 1].copy()
        allowed = np.maximum(0.0, arc_cell_violation(cells, p, self.headings, 0.0, 0.0, sc.dt))
        arc_ok = arc_cell_violation(cells, p, self.headings, v0, w0, sc.dt) <= allowed
        arc_ok &= np.isfinite(cost) & ~hp.empty
        nxt, th, v1, w1, _ = self.geometric_arcs(cells, p, self.headings, aims, self.v, self.omega)
        from ..unicycle import integrate

        p_mpc, th_mpc = integrate(p, self.headings, np.where(arc_ok, v0, 0.0), np.where(arc_ok, w0, 0.0), sc.dt)
        nxt = np.where(arc_ok[:, None], p_mpc, nxt)
        th = np.where(arc_ok, th_mpc, th)
        v1, w1 = np.where(arc_ok, v0, v1), np.where(arc_ok, w0, w1)
        failed = int(np.count_nonzero(~arc_ok & ~hp.empty))
        self.diagnostics.fallbacks += failed  # type: ignore[attr-defined]
        u[~arc_ok] = np.nan
        self._plan = np.where(np.isnan(u), 0.0, u) if np.isnan(u).any() else u
        self.diagnostics.last_plan = plan_rollout(p, self.headings, np.nan_to_num(u), sc.dt)[0][:, 1:]
        self.headings, self.v, self.omega = th, v1, w1
        self._last = (nxt, th)
        return StepOutput(nxt, solver_failures=failed, headings=th.copy())
