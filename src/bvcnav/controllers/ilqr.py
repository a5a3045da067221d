"""iLQR BVC controller with a log barrier (Guo & Zuo, section II-C), batched over robots.

Notation (per robot; all arrays carry a leading robot axis N)::

    x_t  (2,)  position, t = 0..T      u_t (2,) velocity, t = 0..T-1
    x_{t+1} = x_t + dt u_t             (f_x = I, f_u = dt I)
    s_{t,k} = b_k - a_k . x_t          slack of cell half-plane k
    w_t     = 1 - ||u_t||^2 / v^2      slack of the speed disc ||u_t|| < v

    J = sum_{t=0}^{T-1} [ q ||x_t - g||^2 + r ||u_t||^2 - mu log w_t ]
        + sum_{t=1}^{T-1} -mu sum_k log s_{t,k}
        + qf ||x_T - g||^2 - mu sum_k log s_{T,k}

This is Guo & Zuo eq. (9) with the cell and speed constraints turned into log
barriers (plain iLQR has no inequality constraints). Each iLQR iteration runs
a backward pass for the gains ``K_t, k_t`` and a forward pass with a line
search on ``alpha`` (per robot, all candidate ``alpha`` rolled out at once);
only strictly feasible trajectories are accepted, so every iterate stays in
the open cell. ``mu`` is decreased over a short schedule (a barrier method).
The dynamics are linear and the barrier cost is convex, so iLQR is Newton's
method here. :func:`ilqr_solve` runs each iteration for all robots in one
compiled (numba) call, over chunks of robots in threads above
:data:`PARALLEL_MIN_N` robots; per robot it is the scalar
form of the batched numpy reference :func:`ilqr_solve_numpy` (same iterates:
the line search visits ``alpha = 1, 1/2, ..`` in order and stops at the first
accepted one, which is the one the batched search picks). The stopping test
(every robot's expected decrease below ``tol``) stays global, as in the
reference.

Units: :class:`ILQRController` solves the problem in coordinates relative to
each robot's position, with lengths in units of one full-speed step
``ell = max_speed * dt``. Every term of J but the barriers scales as ``ell^2``
under a scaling of all lengths and the barriers change by a constant, so with
``mu`` (and the stopping tolerance) in units of ``ell^2`` the minimiser is the
same in units of ``ell`` at every scale: a scene scaled by any factor (or
shifted by any offset) gets the same plans, up to rounding. The solver
functions (:func:`ilqr_solve`, :func:`ilqr_solve_numpy`) take the problem as
given.

Safety: the executed position is checked against the cell (tolerance
1e-9 m) and projected into it if needed (``projections``); a robot without a
strictly feasible starting trajectory takes the geometric step
(``solver_failures``); an empty cell means stay put.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from .. import threads
from ..geometry.halfplanes import HalfPlanes, cell_halfplanes
from .base import Controller, StepInput, StepOutput
from .geometric import geometric_step
from .mpc import input_weight
from .qp_batch import run_chunked
from .safety import finish_step

__all__ = [
    "ILQRController",
    "BarrierProblem",
    "stage_derivatives",
    "trajectory_cost",
    "ilqr_solve",
    "ilqr_solve_numpy",
    "ILQRResult",
]

#: Fewest robots for which an iteration runs multi-threaded.
PARALLEL_MIN_N = 1024
#: The warm start is the previous plan, shifted one stage and scaled by this toward ``x_0``
#: (the cell is convex and holds ``x_0``, so the scaled plan stays strictly feasible). The
#: previous plan lies on the central path of the last (smallest) ``mu``, against the speed
#: disc (``w_t ~ 0``); restarted at ``mu = 0.1`` from there, Newton's steps are damped by the
#: barrier's curvature and 6 iterations per ``mu`` did not leave it: on ``menge_swap`` seed 1
#: both robots kept sliding sideways at full speed for 1.7 m after their contact (1.43x the
#: geometric makespan). At 0.8 the speed slack starts at ``w >= 0.36`` (4.9 s, as cold starts;
#: 0.5-0.9 measured the same).
WARM_SHRINK = 0.8
#: Landing: a robot closer than this many steps (max_speed * dt) to its target takes the geometric
#: step. The barrier stops a plan about mu T sum(1 / s_k) / (2 (q (T - 1) + qf)) short of a target
#: (~0.011 m at mu = 1e-3 in a contracting packing, above the packing's 0.05-step tolerance: hex,
#: grid packings and a touching-grid transpose froze with 0-1 robots arrived); 0.25-0.5 steps
#: made them arrive, 0.5 measured within +-1 % elsewhere (crossing and CrowdNav square faster).
LAND_STEPS = 0.5
#: Armijo constant of the line search.
_ARMIJO = 1e-4
#: The controller's default barrier weights, in units of ``(max_speed dt)^2``: the former absolute
#: (1e-1, 1e-2, 1e-3) m^2 at the default step of 0.2 m (same plans there, up to rounding).
MU_SCHEDULE = (2.5, 0.25, 0.025)
#: The controller's stopping tolerance on the expected decrease, in units of ``(max_speed dt)^2``
#: (the former 1e-7 m^2 at a 0.2 m step).
TOL = 2.5e-6


#: Longest planning horizon (steps): the dense matrices grow as T^2 per robot.
MAX_HORIZON = 500


@dataclass(frozen=True, eq=False)
class BarrierProblem:
    """The barrier problem of all robots (see the module docstring).

    Attributes
    ----------
    A : (N, K, 2), b : (N, K), mask : (N, K)
        Cell half-planes (padded rows masked out).
    x0, goal : (N, 2) arrays, m
    dt, v_max, q, r, qf, mu : float
    """

    A: np.ndarray
    b: np.ndarray
    mask: np.ndarray
    x0: np.ndarray
    goal: np.ndarray
    dt: float
    v_max: float
    q: float
    r: float
    qf: float
    mu: float

    def with_mu(self, mu: float) -> BarrierProblem:
        return BarrierProblem(
            self.A, self.b, self.mask, self.x0, self.goal, self.dt, self.v_max, self.q, self.r, self.qf, mu
        )


@dataclass(frozen=True, eq=False)
class ILQRResult:
    """Outcome of :func:`ilqr_solve`.

    Attributes
    ----------
    x : (N, T+1, 2) states, m;  u : (N, T, 2) inputs, m/s
    cost : (N,) barrier cost J
    iterations : int
    """

    x: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    iterations: int


def _slacks(pb: BarrierProblem, x):
    """Cell slacks ``s (..., N, T, K)`` for states ``x (..., N, T, 2)`` (padded rows = inf)."""
    s = pb.b[:, None, :] - np.einsum("nkd,...ntd->...ntk", pb.A, x)
    return np.where(pb.mask[:, None, :], s, np.inf)


def rollout(x0, u, dt):
    """States ``(..., N, T+1, 2)`` of ``x_{t+1} = x_t + dt u_t`` from ``x0 (N, 2)``."""
    steps = np.cumsum(dt * u, axis=-2)
    x0b = np.broadcast_to(x0[..., None, :], steps.shape[:-2] + (1, 2))
    return np.concatenate([x0b, x0[..., None, :] + steps], axis=-2)


def trajectory_cost(pb: BarrierProblem, x, u):
    """Barrier cost J per robot; ``inf`` where the trajectory is not strictly feasible.

    Parameters
    ----------
    pb : BarrierProblem
    x : (..., N, T+1, 2), u : (..., N, T, 2)

    Returns
    -------
    (..., N) float array
    """
    d = x - pb.goal[:, None, :]
    dd = np.einsum("...td,...td->...t", d, d)
    J = pb.q * dd[..., :-1].sum(-1) + pb.qf * dd[..., -1] + pb.r * np.einsum("...td,...td->...", u, u)
    w = 1.0 - np.einsum("...td,...td->...t", u, u) / pb.v_max**2
    s = _slacks(pb, x[..., 1:, :])
    feasible = (w > 0).all(-1) & (s > 0).all(axis=(-1, -2))
    with np.errstate(divide="ignore", invalid="ignore"):
        logs = np.where(pb.mask[:, None, :], np.log(np.where(s > 0, s, 1.0)), 0.0).sum(axis=(-1, -2))
        logw = np.log(np.where(w > 0, w, 1.0)).sum(-1)
    J = J - pb.mu * (logs + logw)
    return np.where(feasible, J, np.inf)


def stage_derivatives(pb: BarrierProblem, x, u):
    """Derivatives of the stage costs along a trajectory.

    Parameters
    ----------
    pb : BarrierProblem
    x : (N, T+1, 2), u : (N, T, 2); must be strictly feasible.

    Returns
    -------
    lx : (N, T+1, 2), lxx : (N, T+1, 2, 2)
        Of the state terms (``t = 0`` has no barrier; ``t = T`` is terminal).
    lu : (N, T, 2), luu : (N, T, 2, 2)
    """
    N, T1, _ = x.shape
    wq = np.full(T1, pb.q)
    wq[-1] = pb.qf
    eye = np.eye(2)
    lx = 2.0 * wq[None, :, None] * (x - pb.goal[:, None, :])
    lxx = np.broadcast_to(2.0 * wq[None, :, None, None] * eye, (N, T1, 2, 2)).copy()
    s = _slacks(pb, x[:, 1:, :])  # (N, T, K)
    inv = np.where(pb.mask[:, None, :], 1.0 / s, 0.0)
    # -mu log(b - a.x): gradient mu a / s, Hessian mu a a^T / s^2
    lx[:, 1:] += pb.mu * np.einsum("ntk,nkd->ntd", inv, pb.A)
    lxx[:, 1:] += pb.mu * np.einsum("ntk,nkd,nke->ntde", inv * inv, pb.A, pb.A)
    V2 = pb.v_max**2
    w = 1.0 - np.einsum("ntd,ntd->nt", u, u) / V2
    gu = (2.0 / V2) * u  # gradient of (1 - w)
    lu = 2.0 * pb.r * u + pb.mu * gu / w[..., None]
    luu = (2.0 * pb.r + pb.mu * (2.0 / V2) / w)[..., None, None] * eye + pb.mu * np.einsum("ntd,nte->ntde", gu, gu) / (
        w * w
    )[..., None, None]
    return lx, lxx, lu, luu


def _backward(pb: BarrierProblem, x, u, reg: float):
    """Gains ``k (N, T, 2)``, ``K (N, T, 2, 2)`` and expected-decrease terms."""
    lx, lxx, lu, luu = stage_derivatives(pb, x, u)
    N, T, _ = u.shape
    dt = pb.dt
    k = np.empty((N, T, 2))
    K = np.empty((N, T, 2, 2))
    d1 = np.zeros(N)
    d2 = np.zeros(N)
    Vx = lx[:, T]
    Vxx = lxx[:, T]
    eye = np.eye(2)
    for t in range(T - 1, -1, -1):
        Qx = lx[:, t] + Vx
        Qu = lu[:, t] + dt * Vx
        Qxx = lxx[:, t] + Vxx
        Quu = luu[:, t] + dt * dt * Vxx + reg * eye
        Qux = dt * Vxx
        Qinv = np.linalg.inv(Quu)
        kt = -np.einsum("nij,nj->ni", Qinv, Qu)
        Kt = -Qinv @ Qux
        k[:, t] = kt
        K[:, t] = Kt
        d1 += np.einsum("ni,ni->n", kt, Qu)
        d2 += 0.5 * np.einsum("ni,nij,nj->n", kt, Quu, kt)
        KtT = np.swapaxes(Kt, 1, 2)
        Vx = (
            Qx
            + np.einsum("nij,nj->ni", KtT, Qu)
            + np.einsum("nji,nj->ni", Qux, kt)
            + np.einsum("nij,njk,nk->ni", KtT, Quu, kt)
        )
        Vxx = Qxx + KtT @ Quu @ Kt + KtT @ Qux + np.swapaxes(Qux, 1, 2) @ Kt
        Vxx = 0.5 * (Vxx + np.swapaxes(Vxx, 1, 2))
    return k, K, d1, d2


_ALPHAS = 0.5 ** np.arange(10)


def _forward(pb: BarrierProblem, x, u, k, K):
    """Roll out ``u + alpha k + K (x' - x)`` for all ``alpha`` at once.

    Returns states ``(A, N, T+1, 2)``, inputs ``(A, N, T, 2)`` and costs ``(A, N)``.
    """
    nA = len(_ALPHAS)
    N, T, _ = u.shape
    xs = np.empty((nA, N, T + 1, 2))
    us = np.empty((nA, N, T, 2))
    xs[:, :, 0] = pb.x0
    a = _ALPHAS[:, None, None]
    for t in range(T):
        dx = xs[:, :, t] - x[None, :, t]
        ut = u[None, :, t] + a * k[None, :, t] + np.einsum("nij,anj->ani", K[:, t], dx)
        us[:, :, t] = ut
        xs[:, :, t + 1] = xs[:, :, t] + pb.dt * ut
    return xs, us, trajectory_cost(pb, xs, us)


def ilqr_solve_numpy(
    pb: BarrierProblem,
    u_init,
    *,
    mu_schedule=(1e-1, 1e-2, 1e-3),
    iters_per_mu: int = 8,
    tol: float = 1e-7,
    reg: float = 1e-9,
) -> ILQRResult:
    """iLQR on the barrier problem for all robots at once (batched numpy; the reference of :func:`ilqr_solve`).

    Parameters
    ----------
    pb : BarrierProblem (its ``mu`` is replaced by the schedule)
    u_init : (N, T, 2) strictly feasible initial inputs, m/s
    mu_schedule : sequence of float
        Barrier weights, decreasing.
    iters_per_mu : int
        iLQR iterations per barrier weight (stops early when the expected
        decrease of every robot is below ``tol``).

    Returns
    -------
    ILQRResult
    """
    u = np.array(u_init, dtype=float)
    x = rollout(pb.x0, u, pb.dt)
    it = 0
    J = trajectory_cost(pb, x, u)
    for mu in mu_schedule:
        p = pb.with_mu(mu)
        J = trajectory_cost(p, x, u)
        for _ in range(iters_per_mu):
            it += 1
            k, K, d1, d2 = _backward(p, x, u, reg)
            xs, us, Js = _forward(p, x, u, k, K)
            expected = -(_ALPHAS[:, None] * d1[None] + _ALPHAS[:, None] ** 2 * d2[None])  # >= 0
            accept = Js <= J[None] - _ARMIJO * np.maximum(expected, 0.0)
            first = np.argmax(accept, axis=0)
            has = accept[first, np.arange(len(J))]
            idx = np.arange(len(J))
            x = np.where(has[:, None, None], xs[first, idx], x)
            u = np.where(has[:, None, None], us[first, idx], u)
            J = np.where(has, Js[first, idx], J)
            if np.all(np.abs(d1) < tol):
                break
    return ILQRResult(x, u, J, it)


# ------------------------------------------------------------------ compiled path
@njit(cache=True)
def _cost_one(A, b, mask, goal, vmax, q, r, qf, mu, x, u):
    """Barrier cost J of one robot's trajectory ``x (T+1, 2)``, ``u (T, 2)``; inf if not strictly feasible.

    The barrier terms of a stage are summed as one logarithm of their product
    (``w_t prod_k s_{t+1,k}``; a stage has a few positive factors, far from
    under- or overflow), which is the same sum to rounding at a tenth of the cost.
    """
    T = u.shape[0]
    V2 = vmax * vmax
    d0 = x[0, 0] - goal[0]
    d1 = x[0, 1] - goal[1]
    J = q * (d0 * d0 + d1 * d1)
    uu = 0.0
    logs = 0.0
    for t in range(T):
        n2 = u[t, 0] * u[t, 0] + u[t, 1] * u[t, 1]
        uu += n2
        prod = 1.0 - n2 / V2
        if not prod > 0.0:
            return np.inf
        for k in range(A.shape[0]):
            if mask[k]:
                s = b[k] - (A[k, 0] * x[t + 1, 0] + A[k, 1] * x[t + 1, 1])
                if not s > 0.0:
                    return np.inf
                prod *= s
        logs += np.log(prod)
        d0 = x[t + 1, 0] - goal[0]
        d1 = x[t + 1, 1] - goal[1]
        J += (qf if t == T - 1 else q) * (d0 * d0 + d1 * d1)
    return J + r * uu - mu * logs


@njit(cache=True)
def _iterate_one(A, b, mask, x0, goal, dt, vmax, q, r, qf, mu, reg, alphas, x, u, J, k, Kg, xs, us):
    """One iLQR iteration of one robot (backward pass, line search); updates ``x``, ``u``; returns (J, d1)."""
    T = u.shape[0]
    V2 = vmax * vmax
    # terminal value: V = qf ||x_T - g||^2 - mu sum_k log s_{T,k}
    Vx0 = 2.0 * qf * (x[T, 0] - goal[0])
    Vx1 = 2.0 * qf * (x[T, 1] - goal[1])
    V00 = 2.0 * qf
    V01 = 0.0
    V11 = 2.0 * qf
    for kk in range(A.shape[0]):
        if mask[kk]:
            inv = 1.0 / (b[kk] - (A[kk, 0] * x[T, 0] + A[kk, 1] * x[T, 1]))
            Vx0 += mu * inv * A[kk, 0]
            Vx1 += mu * inv * A[kk, 1]
            V00 += mu * inv * inv * A[kk, 0] * A[kk, 0]
            V01 += mu * inv * inv * A[kk, 0] * A[kk, 1]
            V11 += mu * inv * inv * A[kk, 1] * A[kk, 1]
    d1 = 0.0
    d2 = 0.0
    for t in range(T - 1, -1, -1):
        # state terms of stage t (barrier for t >= 1)
        lx0 = 2.0 * q * (x[t, 0] - goal[0])
        lx1 = 2.0 * q * (x[t, 1] - goal[1])
        l00 = 2.0 * q
        l01 = 0.0
        l11 = 2.0 * q
        if t > 0:
            for kk in range(A.shape[0]):
                if mask[kk]:
                    inv = 1.0 / (b[kk] - (A[kk, 0] * x[t, 0] + A[kk, 1] * x[t, 1]))
                    lx0 += mu * inv * A[kk, 0]
                    lx1 += mu * inv * A[kk, 1]
                    l00 += mu * inv * inv * A[kk, 0] * A[kk, 0]
                    l01 += mu * inv * inv * A[kk, 0] * A[kk, 1]
                    l11 += mu * inv * inv * A[kk, 1] * A[kk, 1]
        # input terms: r ||u||^2 - mu log(1 - ||u||^2 / v^2)
        w = 1.0 - (u[t, 0] * u[t, 0] + u[t, 1] * u[t, 1]) / V2
        g0 = (2.0 / V2) * u[t, 0]
        g1 = (2.0 / V2) * u[t, 1]
        lu0 = 2.0 * r * u[t, 0] + mu * g0 / w
        lu1 = 2.0 * r * u[t, 1] + mu * g1 / w
        diag = 2.0 * r + mu * (2.0 / V2) / w
        ww = w * w
        Qx0 = lx0 + Vx0
        Qx1 = lx1 + Vx1
        Qu0 = lu0 + dt * Vx0
        Qu1 = lu1 + dt * Vx1
        Qxx00 = l00 + V00
        Qxx01 = l01 + V01
        Qxx11 = l11 + V11
        Quu00 = diag + mu * g0 * g0 / ww + dt * dt * V00 + reg
        Quu01 = mu * g0 * g1 / ww + dt * dt * V01
        Quu11 = diag + mu * g1 * g1 / ww + dt * dt * V11 + reg
        # Qux = dt Vxx (symmetric)
        X00 = dt * V00
        X01 = dt * V01
        X11 = dt * V11
        det = Quu00 * Quu11 - Quu01 * Quu01
        i00 = Quu11 / det
        i01 = -Quu01 / det
        i11 = Quu00 / det
        k0 = -(i00 * Qu0 + i01 * Qu1)
        k1 = -(i01 * Qu0 + i11 * Qu1)
        K00 = -(i00 * X00 + i01 * X01)
        K01 = -(i00 * X01 + i01 * X11)
        K10 = -(i01 * X00 + i11 * X01)
        K11 = -(i01 * X01 + i11 * X11)
        k[t, 0] = k0
        k[t, 1] = k1
        Kg[t, 0, 0] = K00
        Kg[t, 0, 1] = K01
        Kg[t, 1, 0] = K10
        Kg[t, 1, 1] = K11
        d1 += k0 * Qu0 + k1 * Qu1
        d2 += 0.5 * (k0 * (Quu00 * k0 + Quu01 * k1) + k1 * (Quu01 * k0 + Quu11 * k1))
        # Quu k, Quu K
        Qk0 = Quu00 * k0 + Quu01 * k1
        Qk1 = Quu01 * k0 + Quu11 * k1
        QK00 = Quu00 * K00 + Quu01 * K10
        QK01 = Quu00 * K01 + Quu01 * K11
        QK10 = Quu01 * K00 + Quu11 * K10
        QK11 = Quu01 * K01 + Quu11 * K11
        # Vx = Qx + K'Qu + Qux'k + K'Quu k
        Vx0 = Qx0 + (K00 * Qu0 + K10 * Qu1) + (X00 * k0 + X01 * k1) + (K00 * Qk0 + K10 * Qk1)
        Vx1 = Qx1 + (K01 * Qu0 + K11 * Qu1) + (X01 * k0 + X11 * k1) + (K01 * Qk0 + K11 * Qk1)
        # Vxx = Qxx + K'Quu K + K'Qux + Qux'K, symmetrised
        a00 = Qxx00 + (K00 * QK00 + K10 * QK10) + (K00 * X00 + K10 * X01) + (X00 * K00 + X01 * K10)
        a01 = Qxx01 + (K00 * QK01 + K10 * QK11) + (K00 * X01 + K10 * X11) + (X00 * K01 + X01 * K11)
        a10 = Qxx01 + (K01 * QK00 + K11 * QK10) + (K01 * X00 + K11 * X01) + (X01 * K00 + X11 * K10)
        a11 = Qxx11 + (K01 * QK01 + K11 * QK11) + (K01 * X01 + K11 * X11) + (X01 * K01 + X11 * K11)
        V00 = a00
        V01 = 0.5 * (a01 + a10)
        V11 = a11
    # line search: the largest alpha (1, 1/2, ...) whose rollout is strictly feasible and decreases J
    for a in alphas:
        xs[0, 0] = x0[0]
        xs[0, 1] = x0[1]
        for t in range(T):
            dx0 = xs[t, 0] - x[t, 0]
            dx1 = xs[t, 1] - x[t, 1]
            us[t, 0] = u[t, 0] + a * k[t, 0] + (Kg[t, 0, 0] * dx0 + Kg[t, 0, 1] * dx1)
            us[t, 1] = u[t, 1] + a * k[t, 1] + (Kg[t, 1, 0] * dx0 + Kg[t, 1, 1] * dx1)
            xs[t + 1, 0] = xs[t, 0] + dt * us[t, 0]
            xs[t + 1, 1] = xs[t, 1] + dt * us[t, 1]
        Js = _cost_one(A, b, mask, goal, vmax, q, r, qf, mu, xs, us)
        expected = -(a * d1 + a * a * d2)
        if Js <= J - _ARMIJO * max(expected, 0.0):
            x[:, :] = xs
            u[:, :] = us
            return Js, d1
    return J, d1


@njit(cache=True, nogil=True)
def _iterate_range(lo, hi, A, b, mask, x0, goal, dt, vmax, q, r, qf, mu, reg, alphas, x, u, J, d1):
    T = u.shape[1]
    k = np.empty((T, 2))
    Kg = np.empty((T, 2, 2))
    xs = np.empty((T + 1, 2))
    us = np.empty((T, 2))
    for i in range(lo, hi):
        J[i], d1[i] = _iterate_one(
            A[i], b[i], mask[i], x0[i], goal[i], dt, vmax, q, r, qf, mu, reg, alphas, x[i], u[i], J[i], k, Kg, xs, us
        )


@njit(cache=True)
def _costs(A, b, mask, goal, vmax, q, r, qf, mu, x, u, out):
    for i in range(A.shape[0]):
        out[i] = _cost_one(A[i], b[i], mask[i], goal[i], vmax, q, r, qf, mu, x[i], u[i])


def _strictly_feasible(pb: BarrierProblem, u) -> np.ndarray:
    """Per robot ``(N,)``: the rollout of ``u (N, T, 2)`` is strictly inside the cell and the speed disc."""
    x = np.ascontiguousarray(rollout(pb.x0, u, pb.dt))
    J = np.empty(len(x))
    _costs(
        np.ascontiguousarray(pb.A, dtype=float),
        np.ascontiguousarray(pb.b, dtype=float),
        np.ascontiguousarray(pb.mask, dtype=np.bool_),
        np.ascontiguousarray(pb.goal, dtype=float),
        float(pb.v_max),
        float(pb.q),
        float(pb.r),
        float(pb.qf),
        float(pb.mu),
        x,
        np.ascontiguousarray(u, dtype=float),
        J,
    )
    return np.isfinite(J)


def ilqr_solve(
    pb: BarrierProblem,
    u_init,
    *,
    mu_schedule=(1e-1, 1e-2, 1e-3),
    iters_per_mu: int = 8,
    tol: float = 1e-7,
    reg: float = 1e-9,
) -> ILQRResult:
    """iLQR on the barrier problem for all robots, compiled (same iterates as :func:`ilqr_solve_numpy`).

    Parameters
    ----------
    pb : BarrierProblem (its ``mu`` is replaced by the schedule)
    u_init : (N, T, 2) strictly feasible initial inputs, m/s
    mu_schedule : sequence of float
        Barrier weights, decreasing.
    iters_per_mu : int
        iLQR iterations per barrier weight (stops early when the expected
        decrease of every robot is below ``tol``).

    Returns
    -------
    ILQRResult
    """
    u = np.array(u_init, dtype=float)
    A = np.ascontiguousarray(pb.A, dtype=float)
    b = np.ascontiguousarray(pb.b, dtype=float)
    mask = np.ascontiguousarray(pb.mask, dtype=np.bool_)
    x0 = np.ascontiguousarray(pb.x0, dtype=float)
    goal = np.ascontiguousarray(pb.goal, dtype=float)
    x = np.ascontiguousarray(rollout(x0, u, pb.dt))
    N = len(x0)
    J = np.empty(N)
    d1 = np.zeros(N)
    scal = (float(pb.dt), float(pb.v_max), float(pb.q), float(pb.r), float(pb.qf))
    chunks = 1
    if N >= PARALLEL_MIN_N and threading.current_thread() is threading.main_thread():
        chunks = min(threads.n_chunks(threads.PARALLEL_MIN_N), N)
    it = 0
    _costs(A, b, mask, goal, scal[1], scal[2], scal[3], scal[4], float(pb.mu), x, u, J)
    for mu in mu_schedule:
        _costs(A, b, mask, goal, scal[1], scal[2], scal[3], scal[4], float(mu), x, u, J)
        for _ in range(iters_per_mu):
            it += 1
            args = (A, b, mask, x0, goal, *scal, float(mu), float(reg), _ALPHAS, x, u, J, d1)
            run_chunked(_iterate_range, N, chunks, args)  # threads over chunks of robots (nogil kernel)
            if np.all(np.abs(d1) < tol):
                break
    return ILQRResult(x, u, J, it)


def interior_inputs(cells, hp: HalfPlanes, x0, horizon: int, dt: float, v_max: float):
    """Strictly feasible initial inputs: head for the cell's vertex centroid at half speed.

    Returns
    -------
    u : (N, T, 2) m/s
    """
    counts = cells.counts
    nz = counts > 0
    sums = np.zeros((len(counts), 2))
    if nz.any():
        sums[nz] = np.add.reduceat(cells.vertices[: cells.offsets[-1]], cells.offsets[:-1][nz], axis=0)
    c = np.where(nz[:, None], sums / np.maximum(counts, 1)[:, None], x0)
    d = c - x0
    dist = np.linalg.norm(d, axis=1)
    rho = np.where(dist > 0, 0.5 * v_max * dt / np.maximum(dist, 1e-300), 1.0)
    lam = np.minimum(1.0, np.arange(horizon + 1)[None, :] * rho[:, None])  # (N, T+1)
    x = x0[:, None, :] + lam[..., None] * d[:, None, :]
    return np.diff(x, axis=1) / dt


class ILQRController(Controller):
    """BVC iLQR controller (log-barrier cell and speed constraints), batched over robots.

    Parameters
    ----------
    horizon : int
        T (Guo & Zuo: 20).
    q, r, qf : float
        Weights of Guo & Zuo eq. (9). ``r = None`` (default): ``q dt^2``, so the
        plan runs at full speed toward a target at least 1.6 steps away
        (:func:`bvcnav.controllers.mpc.input_weight`; Guo & Zuo's 0.1 braked for
        the navigator's carrots, docs/tracking.md).
    mu_schedule : tuple of float
        Barrier weights, decreasing, in units of ``(max_speed dt)^2`` (the
        cost's unit in the solver's coordinates, module docstring), so that
        the plans do not depend on the scene's length scale. Default
        (2.5, 0.25, 0.025): the former absolute (0.1, 0.01, 0.001) m^2 at the
        default step ``max_speed dt = 0.2 m``.
    iters_per_mu : int
        iLQR iterations per barrier weight.
    speed_fraction : float
        The barrier keeps ``||u|| < speed_fraction * max_speed``.
    compiled : bool
        Solve with the compiled kernel (:func:`ilqr_solve`); ``False`` uses the
        batched numpy reference (:func:`ilqr_solve_numpy`, same iterates, slower).
    """

    name = "ilqr"
    uses_cells = True

    def __init__(
        self,
        *,
        horizon: int = 20,
        q: float = 1.0,
        r: float | None = None,
        qf: float = 10.0,
        mu_schedule: tuple = MU_SCHEDULE,
        iters_per_mu: int = 6,
        speed_fraction: float = 1.0,
        compiled: bool = True,
    ):
        self.compiled = compiled
        self.horizon = horizon
        self.q = q
        self.r = r
        self.qf = qf
        self.mu_schedule = mu_schedule
        self.iters_per_mu = iters_per_mu
        self.speed_fraction = speed_fraction

    def reset(self, scenario) -> None:
        super().reset(scenario)
        if (
            isinstance(self.horizon, bool)
            or not isinstance(self.horizon, (int, float, np.integer))
            or int(self.horizon) != self.horizon
            or not 1 <= self.horizon <= MAX_HORIZON
        ):
            raise ValueError(f"horizon: expected an integer in 1..{MAX_HORIZON}, got {self.horizon!r}")
        if not (0 < self.speed_fraction <= 1):
            raise ValueError(f"speed_fraction: expected a number in (0, 1], got {self.speed_fraction!r}")
        mus = tuple(float(m) for m in self.mu_schedule)
        if not mus or min(mus) <= 0:
            raise ValueError(f"mu_schedule: expected positive numbers, got {self.mu_schedule!r}")
        if self.r is not None and not self.r >= 0:
            raise ValueError(f"r: expected a number >= 0 or None, got {self.r!r}")
        #: the input weight in use (``r``, or ``q dt^2``)
        self.r_ = input_weight(self.r, self.q, scenario.dt)
        self._u: np.ndarray | None = None

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        p = np.asarray(inp.positions, dtype=float)
        tg = np.asarray(inp.targets, dtype=float)
        cells = self.cells_of(inp)
        n = len(p)
        dt = sc.dt
        T = int(self.horizon)
        vmax = sc.max_speed * self.speed_fraction
        hp = cell_halfplanes(cells)
        # the solve's coordinates: relative to each robot, lengths in units of one step (module docstring)
        ell = sc.max_speed * dt
        zero = np.zeros_like(p)
        A = hp.A
        b = (hp.b - np.einsum("nkd,nd->nk", A, p)) / ell  # padded rows stay +inf
        goal = (tg - p) / ell
        mus = tuple(float(m) for m in self.mu_schedule)
        pb = BarrierProblem(A, b, hp.mask, zero, goal, dt, vmax / ell, self.q, self.r_, self.qf, mus[0])
        t0 = time.perf_counter()
        u0 = interior_inputs(cells, hp, p, T, dt, vmax) / ell
        if self._u is not None and self._u.shape == u0.shape:
            # warm start: the previous plan advanced one stage and pulled into the interior
            # (WARM_SHRINK), if still strictly feasible
            uw = WARM_SHRINK * np.concatenate([self._u[:, 1:], np.zeros((n, 1, 2))], axis=1)
            feas = _strictly_feasible(pb, uw)
            u0 = np.where(feas[:, None, None], uw, u0)
        usable = _strictly_feasible(pb, u0) & ~hp.empty
        u0 = np.where(usable[:, None, None], u0, 0.0)
        # robots without a strictly feasible start are solved on a dummy problem (x_0 = 0 < 1) and replaced
        A = np.where(usable[:, None, None], A, np.array([1.0, 0.0]))
        b = np.where(usable[:, None], b, np.inf)
        mask = hp.mask & usable[:, None]
        mask[~usable, 0] = True
        b[~usable, 0] = 1.0
        pb = BarrierProblem(A, b, mask, zero, goal, dt, vmax / ell, self.q, self.r_, self.qf, mus[0])
        solve = ilqr_solve if self.compiled else ilqr_solve_numpy
        res = solve(pb, u0, mu_schedule=mus, iters_per_mu=int(self.iters_per_mu), tol=TOL)
        self.diagnostics.solve_times.append(time.perf_counter() - t0)
        ok = usable & np.isfinite(res.cost) & np.isfinite(res.x).all(axis=(1, 2))
        p1 = np.where(ok[:, None], p + ell * res.x[:, 1], p)
        speeds = sc.robot_speeds if len(p) == sc.n_robots else sc.max_speed
        # landing: the barrier stops the plan short of a target near the cell boundary (~0.01 m
        # at mu = 1e-3 in a contracting packing, above its tolerance); a robot this close to its
        # target takes the geometric step instead (to the target if it is in the cell)
        near = ok & (np.linalg.norm(tg - p, axis=1) <= LAND_STEPS * np.asarray(speeds) * dt)
        if near.any():
            g, _ = geometric_step(cells, p, tg, self.speed_fraction * np.asarray(speeds) * dt)
            p1 = np.where(near[:, None], g, p1)
        safe = finish_step(cells, p, p1, max_step=np.asarray(speeds) * dt, failed=~ok, targets=tg, halfplanes=hp)
        self._u = np.where(ok[:, None, None], res.u, 0.0)
        return StepOutput(safe.positions, solver_failures=safe.failed, projections=safe.projected)
