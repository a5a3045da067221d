"""Condensed (dense) single-integrator MPC QP, solved with DAQP.

The single-integrator MPC of :mod:`bvcnav.controllers.mpc` in the inputs only.
With ``u = (u_0, .., u_{T-1})`` (2T) and positions relative to the robot,
``p_t - p_0 = dt sum_{s<t} u_s``, i.e. ``P = S u`` with
``S = dt kron(tril(1_{T x T}), I_2)``::

    minimise   (S u - G)' W (S u - G) + r u'u          W = diag(q, .., q, qf) (x) I_2
             = u' (S'WS + r I) u - 2 G' W S u + const  G = (g - p_0) repeated T times
    subject to A_cell (S u)_t <= b_cell - A_cell p_0 - margin     t = 1..T  (T K rows)
               |u_{t,x}|, |u_{t,y}| <= v_max cos(pi/8)            (simple bounds, 2T)
               |(u_{t,x} +- u_{t,y}) / sqrt 2| <= v_max cos(pi/8) (diagonal octagon rows, 2T)

DAQP's form is ``min u'Hu/2 + f'u``, so ``H = 2 (S'WS + r I)`` and
``f = -2 S'W G``. DAQP works on the LDP form ``v = R u`` (``H = R'R``), and
re-deriving it from a new constraint matrix (``A R^-1``, per robot, per step)
cost 10x the solve itself. The controller therefore hands DAQP the problem
already in that form: ``H = I``, ``f_v = R^-T f``, rows ``A R^-1``. ``R^-1``,
``S R^-1`` and the octagon rows ``[I; D] R^-1`` are fixed for a run; each step
only the cell rows ``A_cell (S R^-1)_t`` (an ``(N, T, K, 2T)`` einsum for all
robots at once), their bounds and ``f_v`` change. One ``daqp.Model`` workspace
per robot keeps its active set between steps: ``Model.update`` without
``sense`` starts the next solve from the previous step's working set (a hot
start). A solve that fails from the hot start is retried once from an empty
working set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry.halfplanes import HalfPlanes
from .qp_batch import RowPattern

__all__ = ["CondensedSingleIntegrator", "CondensedQP", "condensed_matrices", "condensed_qp", "OCTAGON_DIRS"]

#: Stand-in for an infinite bound (DAQP treats |b| >= 1e30 as absent).
_INF = 1e30
_C = 1.0 / math.sqrt(2.0)
#: Normals of the 4 two-sided octagon rows, 45 degrees apart.
OCTAGON_DIRS = np.array([[1.0, 0.0], [_C, _C], [0.0, 1.0], [-_C, _C]])

#: Channels of :func:`condensed_qp` (rows of :class:`~bvcnav.controllers.qp_batch.RowPattern`).
CH_INPUT, CH_POSITION, CH_VELOCITY = 0, 1, 2


def condensed_matrices(horizon: int, dt: float, q: float, r: float, qf: float):
    """``S`` (2T, 2T), ``H`` (2T, 2T) and ``F`` (2T, 2) with ``f = F (g - p_0)``."""
    T = int(horizon)
    L = np.tril(np.ones((T, T)))
    S = dt * np.kron(L, np.eye(2))
    w = np.full(T, float(q))
    w[-1] = qf
    W = np.kron(np.diag(w), np.eye(2))
    H = 2.0 * (S.T @ W @ S + r * np.eye(2 * T))
    H = 0.5 * (H + H.T)
    F = -2.0 * S.T @ W @ np.kron(np.ones((T, 1)), np.eye(2))
    return S, H, F


def _prediction(horizon: int, dt: float, double: bool):
    """``p - p_0 = Sp u + Cv v_0`` and ``v = Sv u + v_0`` (stacked over ``t = 1..T``, 2T rows each)."""
    T = int(horizon)
    t = np.arange(T)
    lower = t[:, None] >= t[None, :]
    if not double:
        Sp = dt * np.kron(lower.astype(float), np.eye(2))
        return Sp, np.zeros((2 * T, 2)), np.zeros((2 * T, 2 * T))
    # p_{t+1} = p_t + dt v_t + dt^2/2 u_t: u_s enters p_{t+1} with dt^2 (t - s + 1/2)
    Sp_double = dt * dt * np.kron(np.where(lower, t[:, None] - t[None, :] + 0.5, 0.0), np.eye(2))
    Cv = dt * np.kron((t + 1.0)[:, None], np.eye(2))
    Sv = dt * np.kron(lower.astype(float), np.eye(2))
    return Sp_double, Cv, Sv


@dataclass(frozen=True, eq=False)
class CondensedQP:
    """The MPC QP in the inputs only, in least-distance form ``v = R u`` (``H = R'R``).

    For ``u = (u_0..u_{T-1})`` (n = 2T) the cost of Zhou's Problem 1 is
    ``u'Hu/2 + f'u + const`` with ``H = 2 (Sp'W Sp + r I)`` and
    ``f = 2 Sp'W (Cv v_0 - G)`` (``G`` the target relative to ``p_0``, tiled);
    with ``v = R u`` it is ``v'v/2 + (R^-T f)'v``.

    Attributes
    ----------
    dynamics : str
    horizon, n : int
    Rinv : (n, n) float array
        ``u = Rinv v``.
    Fg, Fv0 : (n, 2) float arrays
        ``f_v = Fg (g - p_0) + Fv0 v_0``.
    Sp, Cv, Sv : arrays
        ``p_{1..T} - p_0 = Sp u + Cv v_0``, ``v_{1..T} = Sv u + v_0`` (``(2T, .)``).
    pattern : RowPattern
        Channels ``u_t`` (0), ``p_t - p_0`` (1), ``v_t`` (2, double integrator);
        fixed rows: the input octagon (speed or acceleration) and, for the
        double integrator, ``v_T = 0`` (2 equalities, first) and the speed
        octagon of ``v_1..v_{T-1}``.
    """

    dynamics: str
    horizon: int
    n: int
    Rinv: np.ndarray
    Fg: np.ndarray
    Fv0: np.ndarray
    Sp: np.ndarray
    Cv: np.ndarray
    Sv: np.ndarray
    pattern: RowPattern

    def linear_cost(self, rel_target: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """``f_v (N, n)`` for targets relative to the robots ``(N, 2)`` and velocities ``(N, 2)``."""
        # broadcast products, not ``rel_target @ Fg.T``: a BLAS call with inner dimension 2 cost
        # 13 ms at N = 10,000 (10x these four passes)
        g, v = np.asarray(rel_target, dtype=float), np.asarray(v0, dtype=float)
        f = g[:, 0:1] * self.Fg[:, 0] + g[:, 1:2] * self.Fg[:, 1]
        if self.dynamics == "double_integrator":
            f += v[:, 0:1] * self.Fv0[:, 0] + v[:, 1:2] * self.Fv0[:, 1]
        return f

    def limits(self, max_speed: np.ndarray, max_accel: float) -> np.ndarray:
        """Channel limits ``(N, C)``: octagon apothems of the input (and speed) bounds."""
        apo = math.cos(math.pi / 8)
        N = len(max_speed)
        lim = np.zeros((N, self.pattern.n_channels))
        if self.dynamics == "single_integrator":
            lim[:, CH_INPUT] = max_speed * apo
        else:
            lim[:, CH_INPUT] = max_accel * apo
            lim[:, CH_VELOCITY] = max_speed * apo
        return lim

    def offsets(self, v0: np.ndarray) -> np.ndarray:
        """Channel offsets ``(N, C, T, 2)`` of the initial velocities ``v0 (N, 2)``."""
        T = self.horizon
        off = np.zeros((len(v0), self.pattern.n_channels, T, 2))
        if self.dynamics == "double_integrator":
            off[:, CH_POSITION] = (v0 @ self.Cv.T).reshape(-1, T, 2)
            off[:, CH_VELOCITY] = v0[:, None, :]
        return off


def condensed_qp(dynamics: str, horizon: int, dt: float, q: float, r: float, qf: float) -> CondensedQP:
    """The condensed QP of one robot (see :class:`CondensedQP`).

    Parameters
    ----------
    dynamics : {"single_integrator", "double_integrator"}
    horizon : int
        T.
    dt : float, s
    q, r, qf : float
        Weights ``Q = q I``, ``R = r I``, ``Q_f = qf I``.
    """
    T = int(horizon)
    double = dynamics == "double_integrator"
    Sp, Cv, Sv = _prediction(T, dt, double)
    w = np.full(T, float(q))
    w[-1] = qf
    W = np.kron(np.diag(w), np.eye(2))
    H = 2.0 * (Sp.T @ W @ Sp + r * np.eye(2 * T))
    H = 0.5 * (H + H.T)
    R = np.linalg.cholesky(H).T  # H = R'R
    Rinv = np.linalg.solve(R, np.eye(2 * T))
    tile = np.kron(np.ones((T, 1)), np.eye(2))
    Fg = Rinv.T @ (-2.0 * Sp.T @ W @ tile)
    Fv0 = Rinv.T @ (2.0 * Sp.T @ W @ Cv)
    chans = [Rinv, Sp @ Rinv] + ([Sv @ Rinv] if double else [])
    Y = np.stack([c.reshape(T, 2, 2 * T) for c in chans])
    ch, st, dr, coef = [], [], [], []

    def octagon(channel, stages):
        for t in stages:
            for d in OCTAGON_DIRS:
                for sign in (1.0, -1.0):
                    ch.append(channel)
                    st.append(t)
                    dr.append(sign * d)
                    coef.append(1.0)

    n_eq = 0
    if double:  # v_T = 0 (the axis rows; the diagonal ones are then implied)
        for d in ((1.0, 0.0), (0.0, 1.0)):
            ch.append(CH_VELOCITY)
            st.append(T - 1)
            dr.append(np.array(d))
            coef.append(0.0)
        n_eq = 2
    octagon(CH_INPUT, range(T))
    if double:
        octagon(CH_VELOCITY, range(T - 1))
    j = np.arange(T)
    lags = np.zeros((len(chans), T))
    lags[CH_POSITION] = dt * dt * (j + 0.5) if double else dt  # u_s enters p_{t+1} with lag t - s
    if double:
        lags[CH_VELOCITY] = dt
    pattern = RowPattern(Y, ch, st, np.array(dr), coef, n_eq, CH_POSITION, lags)
    return CondensedQP(dynamics, T, 2 * T, Rinv, Fg, Fv0, Sp, Cv, Sv, pattern)


class CondensedSingleIntegrator:
    """Per-robot DAQP workspaces of the condensed single-integrator QP.

    Parameters
    ----------
    horizon, dt, q, r, qf : MPC parameters (see :class:`~bvcnav.controllers.mpc.MPCController`)
    n_rows_cell : int
        K, cell rows per stage (padded rows get an infinite bound).
    n_robots : int
    umax : float
        Octagon apothem ``max_speed cos(pi/8)``.
    iter_limit : int
        DAQP active-set iteration limit.
    hot_start : bool
        Keep each robot's working set between steps.
    """

    def __init__(
        self,
        horizon: int,
        dt: float,
        q: float,
        r: float,
        qf: float,
        n_rows_cell: int,
        n_robots: int,
        umax: float,
        iter_limit: int = 1000,
        hot_start: bool = True,
    ):
        try:  # imported on first use: the other backends do not need it
            import daqp
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("solver='daqp' needs the daqp package (pip install daqp)") from exc
        self._daqp = daqp
        T, K = int(horizon), int(n_rows_cell)
        self.T, self.K, self.n = T, K, int(n_robots)
        self.dt = float(dt)
        self.hot_start = bool(hot_start)
        self.S, self.H, self.F = condensed_matrices(T, dt, q, r, qf)
        self.umax = float(umax)
        # octagon rows of each stage: (1, 0), (0, 1), (c, c), (-c, c)
        D = np.zeros((4 * T, 2 * T))
        for t in range(T):
            D[4 * t, 2 * t] = 1.0
            D[4 * t + 1, 2 * t + 1] = 1.0
            D[4 * t + 2, 2 * t : 2 * t + 2] = (_C, _C)
            D[4 * t + 3, 2 * t : 2 * t + 2] = (-_C, _C)
        self.D = D
        R = np.linalg.cholesky(self.H).T  # H = R'R, R upper triangular
        self.Rinv = np.linalg.solve(R, np.eye(2 * T))
        self.Fv = self.Rinv.T @ self.F  # f_v = Fv (g - p_0)
        self.SR = (self.S @ self.Rinv).reshape(T, 2, 2 * T)
        self.Iv = np.eye(2 * T)
        self.m_fix = 4 * T
        self.m_cell = T * K
        self.mA = self.m_fix + self.m_cell
        self._A = np.empty((self.n, self.mA, 2 * T))
        self._A[:, : self.m_fix] = (D @ self.Rinv)[None]
        self._A_cell = self._A[:, self.m_fix :].reshape(self.n, T, K, 2 * T)  # a view (einsum writes here)
        if not np.shares_memory(self._A_cell, self._A):
            raise AssertionError("cell-row view of the constraint buffer is a copy")
        self.settings = {"iter_limit": int(iter_limit)}
        self._models: list = [None] * self.n
        #: active-set iterations of the last solve of each robot
        self.iterations = np.zeros(self.n, dtype=np.int64)
        #: DAQP exit flag of the last solve of each robot (0: not solved)
        self.exitflags = np.zeros(self.n, dtype=np.int64)

    def problem_data(
        self, hp: HalfPlanes, positions: np.ndarray, targets: np.ndarray, cell_margin: float, unit: float = 1.0
    ):
        """Batched per-step LDP data: ``f_v (N, 2T)``, rows ``A R^-1 (N, mA, 2T)``, ``bu, bl (N, mA)``.

        Row order: the ``4T`` octagon rows (fixed), then the cell rows of
        ``p_1..p_T`` (``K`` each). The returned ``A`` is an internal buffer
        (DAQP copies what it is given). Lengths (``f_v``, bounds) are in units
        of ``unit`` m (the QP is homogeneous in them: the solution scales
        with ``unit``), so that DAQP's absolute tolerances act on that unit.
        """
        T = self.T
        N = len(positions)
        fv = (targets - positions) @ self.Fv.T / unit
        A = self._A
        np.einsum("nkd,tdj->ntkj", hp.A, self.SR, out=self._A_cell)
        b_rel = (hp.b - np.einsum("nkd,nd->nk", hp.A, positions) - cell_margin) / unit
        b_rel = np.where(hp.mask, np.minimum(b_rel, _INF), _INF)
        bu = np.empty((N, self.mA))
        bl = np.empty_like(bu)
        bu[:, : self.m_fix] = self.umax / unit
        bl[:, : self.m_fix] = -self.umax / unit
        bu[:, self.m_fix :] = np.tile(b_rel, (1, T))
        bl[:, self.m_fix :] = -_INF
        return fv, A, bu, bl

    def solve(
        self,
        hp: HalfPlanes,
        positions: np.ndarray,
        targets: np.ndarray,
        cell_margin: float,
        robot_times: list | None = None,
        unit: float = 1.0,
    ):
        """Solve every non-empty robot's QP.

        ``unit`` (m): the length unit of the problem handed to DAQP
        (:meth:`problem_data`); the returned inputs are in m/s.

        Returns
        -------
        u : (N, 2T) inputs ``u = R^-1 v`` (NaN where not solved)
        ok : (N,) bool, DAQP exit flag >= 1
        """
        import time

        f, A, bu, bl = self.problem_data(hp, positions, targets, cell_margin, unit)
        N = len(positions)
        u = np.full((N, 2 * self.T), np.nan)
        ok = np.zeros(N, dtype=bool)
        self.iterations[:] = 0
        self.exitflags[:] = 0
        for i in range(N):
            if hp.empty[i]:
                continue
            ti = time.perf_counter()
            x, flag, iters = self._solve_one(i, f[i], A[i], bu[i], bl[i])
            self.iterations[i] = iters
            self.exitflags[i] = flag
            if flag >= 1:
                u[i] = self.Rinv @ x * unit
                ok[i] = True
            if robot_times is not None:
                robot_times.append(time.perf_counter() - ti)
        return u, ok

    def _solve_one(self, i, f, A, bu, bl):
        m = self._models[i]
        iters = 0
        if m is not None and self.hot_start:
            m.update(f=f, A=A, bupper=bu, blower=bl)
            x, _, flag, info = m.solve()
            iters = info["iterations"]
            if flag >= 1:
                return np.array(x), flag, iters
        # first solve, cold start, or retry of a failed hot start from an empty working set
        m = self._daqp.Model()
        m.settings = self.settings
        flag = m.setup(self.Iv, f, A, bu, bl, np.zeros(len(bu), dtype=np.int32))
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag < 0:
            self._models[i] = None
            return None, int(flag), iters
        x, _, flag, info = m.solve()
        self._models[i] = m
        return np.array(x), int(flag), iters + info["iterations"]
