"""MPC in 3D (Zhou et al. 2017, Problem 1): every planned position inside the current cell.

Single integrator, inputs ``u = (u_0, .., u_{T-1})`` (3T), positions relative
to the robot ``P = S u`` with ``S = dt kron(tril(1_{T x T}), I_3)``::

    minimise   sum_t q ||p_t - g||^2 + qf ||p_T - g||^2 + r sum_t ||u_t||^2
    subject to A_cell p_t <= h_cell - margin         t = 1..T   (the polyhedral cell)
               d_k . u_t <= v_max beta               t = 0..T-1 (speed polytope)

The speed ball ``||u|| <= v_max`` is replaced by an inscribed polytope with
the 26 normals ``(a, b, c) / ||(a, b, c)||``, ``a, b, c in {-1, 0, 1}``, and
``beta`` chosen so that its farthest vertex is at ``v_max``. As in
:mod:`bvcnav.controllers.mpc_dense` the QP is handed to DAQP in LDP form
(``H = R'R``, variables ``v = R u``, rows ``A R^-1``), one dense solve per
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

from ..tolerances import INSIDE_TOL
from .cells import Cells3D
from .geometric import geometric_step_3d

__all__ = ["MPC3D", "speed_polytope"]

_INF = 1e30
#: Default ``cell_margin``, in units of ``max_speed dt``.
CELL_MARGIN_STEPS = 0.005


def speed_polytope() -> tuple[np.ndarray, float]:
    """Unit normals ``D (26, 3)`` and ``beta`` with ``{u : D u <= beta}`` inscribed in the unit ball."""
    from scipy.spatial import HalfspaceIntersection

    d = np.array([v for v in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(v)])
    d /= np.linalg.norm(d, axis=1)[:, None]
    hs = HalfspaceIntersection(np.column_stack([d, -np.ones(len(d))]), np.zeros(3))
    return d, 1.0 / float(np.linalg.norm(hs.intersections, axis=1).max())


class MPC3D:
    """Per-robot dense MPC over the 3D cells, solved with DAQP.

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
    """

    def __init__(
        self,
        horizon: int = 10,
        weight_position: float = 1.0,
        weight_terminal: float = 10.0,
        weight_input: float = 0.1,
        cell_margin: float | None = None,
    ):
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
        self._D, self._beta = speed_polytope()
        self._dt: float | None = None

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

    def step(self, cells: Cells3D, targets: np.ndarray, max_speed: float, dt: float) -> tuple[np.ndarray, int]:
        """Next positions ``(N, 3)`` (m) and the number of robots that fell back to the geometric step."""
        import daqp

        if self._dt != dt:
            self._setup(dt)
        T = self.T
        p = cells.positions
        ell = max_speed * dt  # the length unit of the QP (module docstring)
        margin = CELL_MARGIN_STEPS if self.cell_margin is None else self.cell_margin / ell
        fallback, _ = geometric_step_3d(cells, targets, ell)
        out = fallback.copy()
        fv = ((np.asarray(targets) - p) / ell) @ self._Fv.T
        n_speed = len(self._speed_rows)
        b_speed = np.full(n_speed, self._beta / dt)  # the speed bound in steps per second
        failures = 0
        for i in range(cells.n_robots):
            lo, hi = cells.ptr[i], cells.ptr[i + 1]
            a = cells.normals[lo:hi]
            h = cells.offsets[lo:hi] / ell - margin
            if hi == lo or h.min() < 0:  # no room for a plan (a tight or empty cell)
                failures += 1
                continue
            rows = np.einsum("kd,tdj->tkj", a, self._SR).reshape(-1, 3 * T)
            A = np.vstack([self._speed_rows, rows])
            bu = np.concatenate([b_speed, np.tile(h, T)])
            bl = np.full(len(bu), -_INF)
            x, _, flag, _ = daqp.solve(np.eye(3 * T), fv[i], A, bu, bl, np.zeros(len(bu), dtype=np.int32))
            if flag < 1:
                failures += 1
                continue
            u0 = self._Rinv[:3] @ np.asarray(x)
            step = u0 * (dt * ell)
            length = float(np.linalg.norm(step))
            if length > max_speed * dt:
                step *= max_speed * dt / length
            if (a @ step - cells.offsets[lo:hi]).max() > INSIDE_TOL:
                failures += 1
                continue
            out[i] = p[i] + step
        return out, failures
