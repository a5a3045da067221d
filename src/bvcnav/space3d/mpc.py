"""MPC in 3D (Zhou et al. 2017, Problem 1): every planned position inside the current cell.

Single integrator, inputs ``u = (u_0, .., u_{T-1})`` (3T), positions relative
to the robot ``P = S u`` with ``S = dt kron(tril(1_{T x T}), I_3)``::

    minimise   sum_t q ||p_t - g||^2 + qf ||p_T - g||^2 + r sum_t ||u_t||^2
    subject to A_cell p_t <= h_cell - margin         t = 1..T   (the polyhedral cell)
               d_k . u_t <= v_max beta               t = 0..T-1 (speed polytope)

The speed ball ``||u|| <= v_max`` is replaced by an inscribed polytope with
the 26 normals ``(a, b, c) / ||(a, b, c)||``, ``a, b, c in {-1, 0, 1}``, and
``beta`` chosen so that its farthest vertex is at ``v_max``. As in
:mod:`bvcnav.controllers.mpc_dense` the QP is solved in LDP form
(``H = R'R``, variables ``v = R u``, rows ``A R^-1``). ``solver="batch"``
(default) solves all robots in one compiled call, the dual active-set method
of :mod:`bvcnav.space3d.qp_batch3d` (channels: the inputs ``u_t`` and the
positions ``p_{t+1}``; rows: the 26 speed normals on every input, the cell's
half-spaces on every position), hot-started from each robot's previous
working set; ``solver="daqp"`` is the reference, one dense DAQP solve per
robot. The executed step is the plan's first position; a failed solve, an
empty cell or a point outside the cell falls back to the geometric step
(:mod:`bvcnav.space3d.geometric`), which is always inside.

The QP is solved in units of one step ``l = v_max dt`` (positions relative to
the robot divided by ``l``), as the 2D MPC does (docs/controllers.md, "Scale
invariance"): a scene scaled by any factor gets the same plans, and the
default ``cell_margin`` is ``0.005 l`` (1e-3 m at the default 0.2 m step).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..controllers.qp_batch import SOLVED, RowPattern
from ..tolerances import INSIDE_TOL
from .cells import Cells3D
from .geometric import geometric_step_3d
from .qp_batch3d import BatchedQP3D

__all__ = ["MPC3D", "SOLVERS_3D", "speed_polytope"]

_INF = 1e30
#: Default ``cell_margin``, in units of ``max_speed dt``.
CELL_MARGIN_STEPS = 0.005
#: QP backends of :class:`MPC3D`: the batched kernel (default) and the per-robot reference.
SOLVERS_3D = ("batch", "daqp")


def speed_polytope() -> tuple[np.ndarray, float]:
    """Unit normals ``D (26, 3)`` and ``beta`` with ``{u : D u <= beta}`` inscribed in the unit ball."""
    from scipy.spatial import HalfspaceIntersection

    d = np.array([v for v in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(v)])
    d /= np.linalg.norm(d, axis=1)[:, None]
    hs = HalfspaceIntersection(np.column_stack([d, -np.ones(len(d))]), np.zeros(3))
    return d, 1.0 / float(np.linalg.norm(hs.intersections, axis=1).max())


class MPC3D:
    """Dense MPC over the 3D cells, all robots in one batched solve (or DAQP per robot).

    Parameters
    ----------
    horizon : int
        T, planned steps.
    weight_position, weight_terminal, weight_input : float
        ``q``, ``qf`` (1/m^2) and ``r`` (s^2/m^2) of the cost.
    cell_margin : float or None, m
        Planned positions keep this far inside the cell (absorbs solver tolerance).
        ``None`` (default): ``0.005 max_speed dt`` (1e-3 m at the default 0.2 m
        step); a number given is in metres.
    solver : {"batch", "daqp"}
        ``"batch"`` (default): one compiled dual active-set solve for all
        robots, hot-started; ``"daqp"``: one DAQP solve per robot (the reference).
    hot_start : bool
        ``"batch"`` only: start each robot from its previous working set.
    """

    def __init__(
        self,
        horizon: int = 10,
        weight_position: float = 1.0,
        weight_terminal: float = 10.0,
        weight_input: float = 0.1,
        cell_margin: float | None = None,
        solver: str = "batch",
        hot_start: bool = True,
    ):
        if solver not in SOLVERS_3D:
            raise ValueError(f"solver: expected one of {', '.join(SOLVERS_3D)}, got {solver!r}")
        if solver == "daqp":
            import daqp  # noqa: F401  (fail early with a clear ImportError)

        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
        for name, v in (("weight_position", weight_position), ("weight_terminal", weight_terminal)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a number >= 0, got {v!r}")
        if not (math.isfinite(weight_input) and weight_input > 0):
            raise ValueError(f"weight_input: expected a number > 0, got {weight_input!r}")
        if cell_margin is not None and not (math.isfinite(cell_margin) and cell_margin >= 0):
            raise ValueError(f"cell_margin: expected a number >= 0 or None, got {cell_margin!r}")
        self.T = horizon
        self.q, self.qf, self.r = float(weight_position), float(weight_terminal), float(weight_input)
        self.cell_margin = None if cell_margin is None else float(cell_margin)
        self.solver = solver
        self.hot_start = bool(hot_start)
        self._D, self._beta = speed_polytope()
        self._dt: float | None = None
        self._batch: BatchedQP3D | None = None
        #: active-set iterations of each robot's last batched solve (empty for DAQP)
        self.iterations = np.zeros(0, dtype=np.int64)

    def _setup(self, dt: float) -> None:
        T = self.T
        S = dt * np.kron(np.tril(np.ones((T, T))), np.eye(3))
        w = np.full(T, self.q)
        w[-1] += self.qf
        W = np.kron(np.diag(w), np.eye(3))
        H = 2.0 * (S.T @ W @ S + self.r * np.eye(3 * T))
        H = 0.5 * (H + H.T)
        F = -2.0 * S.T @ W @ np.kron(np.ones((T, 1)), np.eye(3))
        R = np.linalg.cholesky(H).T
        self._Rinv = np.linalg.solve(R, np.eye(3 * T))
        self._Fv = self._Rinv.T @ F
        self._SR = (S @ self._Rinv).reshape(T, 3, 3 * T)
        self._speed_rows = np.kron(np.eye(T), self._D) @ self._Rinv
        self._dt = dt
        # the batched form: channel 0 the inputs u_t = Rinv_t v, channel 1 the positions
        # p_{t+1} = dt sum_{s<=t} u_s; fixed rows the speed normals of every stage,
        # bound beta * limits[:, 0] (limits[:, 0] = 1 / dt: v_max in steps per second)
        Y = np.stack([self._Rinv.reshape(T, 3, 3 * T), self._SR])
        lags = np.zeros((2, T))
        lags[1] = dt
        n_d = len(self._D)
        pattern = RowPattern(
            Y,
            np.zeros(T * n_d, dtype=np.int64),
            np.repeat(np.arange(T), n_d),
            np.tile(self._D, (T, 1)),
            np.full(T * n_d, self._beta),
            0,
            1,
            lags,
        )
        self._batch = BatchedQP3D(pattern, hot_start=self.hot_start)

    def step(self, cells: Cells3D, targets: np.ndarray, max_speed: float, dt: float) -> tuple[np.ndarray, int]:
        """Next positions ``(N, 3)`` (m) and the number of robots that fell back to the geometric step.

        Parameters
        ----------
        cells : Cells3D
            The robots' buffered cells (half-spaces relative to each robot, m).
        targets : (N, 3) array_like, m
        max_speed : float, m/s
        dt : float, s
        """
        if self._dt != dt:
            self._setup(dt)
        p = cells.positions
        ell = max_speed * dt  # the length unit of the QP (module docstring)
        margin = CELL_MARGIN_STEPS if self.cell_margin is None else self.cell_margin / ell
        fallback, _ = geometric_step_3d(cells, targets, ell)
        fv = ((np.asarray(targets, dtype=float) - p) / ell) @ self._Fv.T
        if self.solver == "daqp":
            u0, ok = self._solve_daqp(cells, fv, margin, dt, ell)
        else:
            u0, ok = self._solve_batch(cells, fv, margin, dt, ell)
        step = u0 * (dt * ell)
        length = np.sqrt((step[:, None, :] @ step[:, :, None])[:, 0, 0])  # bit for bit np.linalg.norm of each row
        over = length > ell
        step[over] *= (ell / length[over])[:, None]
        # the executed step must lie in the cell (it always does up to the solver's tolerance)
        ptr = cells.ptr
        counts = np.diff(ptr)
        owner = np.repeat(np.arange(cells.n_robots), counts)
        g = np.einsum("kd,kd->k", cells.normals, step[owner]) - cells.offsets
        worst = np.full(cells.n_robots, -np.inf)
        np.maximum.at(worst, owner, g)
        ok &= (counts > 0) & (worst <= INSIDE_TOL)
        out = np.where(ok[:, None], p + step, fallback)
        return out, int((~ok).sum())

    def _padded_cells(self, cells: Cells3D, margin: float, ell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells as ``A (N, K, 3)``, ``h (N, K)`` in steps (``inf``: absent) and the robots with no room to plan."""
        N = cells.n_robots
        counts = np.diff(cells.ptr)
        K = max(int(counts.max(initial=0)), 1)
        owner = np.repeat(np.arange(N), counts)
        slot = np.arange(len(owner)) - cells.ptr[owner]
        A = np.zeros((N, K, 3))
        h = np.full((N, K), np.inf)
        A[owner, slot] = cells.normals
        h[owner, slot] = cells.offsets / ell - margin
        # no room for a plan: an empty cell or one too tight for the margin
        skip = (counts == 0) | (h.min(axis=1) < 0)
        return A, h, skip

    def _solve_batch(self, cells: Cells3D, fv: np.ndarray, margin: float, dt: float, ell: float):
        assert self._batch is not None
        N = cells.n_robots
        A, h, skip = self._padded_cells(cells, margin, ell)
        limits = np.zeros((N, 2))
        limits[:, 0] = 1.0 / dt  # the speed bound in steps per second
        offsets = np.zeros((N, 2, self.T, 3))  # positions relative to the robot
        sol = self._batch.solve(fv, A, h, limits, offsets, skip)
        self.iterations = sol.iterations
        ok = sol.flags == SOLVED
        u0 = np.where(ok[:, None], sol.channels[:, 0, 0, :], 0.0)
        return u0, ok

    def _solve_daqp(self, cells: Cells3D, fv: np.ndarray, margin: float, dt: float, ell: float):
        import daqp

        T = self.T
        N = cells.n_robots
        u0 = np.zeros((N, 3))
        ok = np.zeros(N, dtype=bool)
        n_speed = len(self._speed_rows)
        b_speed = np.full(n_speed, self._beta / dt)  # the speed bound in steps per second
        for i in range(N):
            lo, hi = cells.ptr[i], cells.ptr[i + 1]
            a = cells.normals[lo:hi]
            h = cells.offsets[lo:hi] / ell - margin
            if hi == lo or h.min() < 0:  # no room for a plan (a tight or empty cell)
                continue
            rows = np.einsum("kd,tdj->tkj", a, self._SR).reshape(-1, 3 * T)
            A = np.vstack([self._speed_rows, rows])
            bu = np.concatenate([b_speed, np.tile(h, T)])
            bl = np.full(len(bu), -_INF)
            x, _, flag, _ = daqp.solve(np.eye(3 * T), fv[i], A, bu, bl, np.zeros(len(bu), dtype=np.int32))
            if flag < 1:
                continue
            u0[i] = self._Rinv[:3] @ np.asarray(x)
            ok[i] = True
        return u0, ok
