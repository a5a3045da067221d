"""Model-predictive BVC controller (Zhou et al. 2017, Problem 1; Guo & Zuo eq. 9).

Notation (per robot; ``p`` position, ``v`` velocity, ``u`` input, ``g`` target)::

    minimise   sum_{t=1}^{T-1} q ||p_t - g||^2 + qf ||p_T - g||^2 + sum_{t=0}^{T-1} r ||u_t||^2
    subject to x_{t+1} = A_d x_t + B_d u_t,        x_0 = current state
               A_cell p_t <= b_cell - margin,       t = 1..T   (the current cell)
               u_t in the speed (or acceleration) octagon
               [double integrator] v_t in the speed octagon, v_T = 0

``single_integrator``: ``x = p``, ``u`` = velocity, ``p_{t+1} = p_t + dt u_t``.
``double_integrator``: ``x = (p, v)``, ``u`` = acceleration,
``p_{t+1} = p_t + dt v_t + dt^2/2 u_t``, ``v_{t+1} = v_t + dt u_t``.
The ``t = 0`` state term of eq. (9) is a constant and is dropped.

Speed limit: a regular octagon, 4 two-sided rows per stage
(``|d_j . u| <= a`` for the 4 directions ``d_j`` at 45 degrees). Single
integrator (``octagon="circumscribed"``, the default): the octagon
circumscribed about the disc ``||u|| <= max_speed`` (apothem ``a =
max_speed``), so the plan may use full speed in every direction; the first
step, the only one executed, is then shortened along its direction to
``max_speed dt`` by the safety tail (the segment from ``p_0`` lies in the
convex cell, so the shortened step is in the cell too). The inscribed octagon
(``a = max_speed cos(pi/8)``, a subset of the disc) lost up to 7.6 % of the
speed (3.4 % on average over a route round an obstacle; docs/tracking.md).
Double integrator: always the inscribed octagon, since the planned velocity
``v_1`` becomes the next state; the executed step ``dt (v_0 + v_1)/2`` is an
average of two octagon points, hence within ``max_speed dt``. The executed
step is finally capped at ``max_speed dt``.

Input weight: ``r = None`` (the default) means ``r = q dt^2`` for the single
integrator, i.e. a step ``dt u`` costs as much as a position error of the same
length. The unconstrained tracking law is then ``u = -k (p - g)`` with
``k dt = (sqrt 5 - 1)/2 = 0.62`` (the discrete Riccati equation
``P^2 - q P - q^2 = 0``), so the robot moves at full speed toward any target at
least ``1.6 max_speed dt`` away, as the geometric controller does. Guo & Zuo's
``r = 0.1`` (``k = 2.7 /s`` at ``dt = 0.1 s``) made the plan brake for the
navigator's carrots (2-3 steps ahead): 0.81 ``max_speed`` along a route,
1.24x the geometric controller's time (docs/tracking.md). The double
integrator keeps ``r = 0.1`` (its input is an acceleration).

The QP is written in coordinates relative to the robot's current position,
so OSQP's relative tolerances act on metres of motion, not on the workspace
size. With the robot-relative coordinates the QP is homogeneous in the
lengths (scaling every length and speed by ``L`` scales the solution by
``L``), so its length-valued constants (``cell_margin``, the solvers'
absolute tolerances) default to fixed fractions of one step
``max_speed dt``: a scene scaled by any factor, or shifted by any offset,
gets the same plans up to rounding (``max_accel`` is the robot's, in
m/s^2). Every cell is padded to ``K`` half-planes (padded rows
``(1, 0) . p <= +inf``), so the sparsity pattern never changes: each step only updates ``q``,
``l``, ``u`` and the values of ``A`` and warm-starts from the shifted previous
plan. ``K`` grows (and the solver is rebuilt) only when a cell has more edges.

Safety: the executed position must lie in the current cell (half-plane test,
tolerance 1e-9 m); otherwise it is projected to the cell's closest point and
counted in ``projections``. When OSQP does not return ``solved`` (or returns
``solved inaccurate`` with a plan violating the cell by more than 1e-6 m),
the robot takes the geometric controller's step (single integrator) or brakes
at ``max_accel`` (double integrator; projected into the cell if needed), and is
counted in ``solver_failures``. A robot with an empty cell stays put.

Solvers (``solver``): ``"batch"`` (the default, both dynamics) solves the
condensed QP in the inputs only (2T variables, dense;
:func:`~bvcnav.controllers.mpc_dense.condensed_qp`) for all robots in one
compiled call, a dual active-set method hot-started per robot from its
previous working set (:mod:`bvcnav.controllers.qp_batch`). ``"daqp"`` solves
the same condensed QP (single integrator only) with DAQP, one workspace per
robot (:mod:`bvcnav.controllers.mpc_dense`). ``"osqp"`` solves the sparse QP
above with OSQP (ADMM); its layouts (``layout``): ``"batched"`` stacks all
robots into one block-diagonal OSQP problem; ``"per_robot"`` keeps one OSQP
workspace per robot. With DAQP a solve counts as failed when its exit flag is
< 1 (infeasible, iteration limit, cycling, ...); with ``"batch"`` when it is
not ``SOLVED`` (infeasible, iteration limit). See ``docs/controllers.md`` for
measured times.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..geometry.halfplanes import HalfPlanes, cell_halfplanes, max_violation
from .base import Controller, StepInput, StepOutput
from .mpc_dense import CH_INPUT, CH_POSITION, CH_VELOCITY, OCTAGON_DIRS, CondensedSingleIntegrator, condensed_qp
from .qp_batch import SOLVED, BatchedQP
from .safety import finish_step

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = [
    "MPCController",
    "QPLayout",
    "build_qp_layout",
    "qp_vectors",
    "input_weight",
    "speed_octagon_scale",
    "DYNAMICS",
    "LAYOUTS",
    "SOLVERS",
    "OCTAGONS",
]

DYNAMICS = ("single_integrator", "double_integrator")
LAYOUTS = ("batched", "per_robot")
SOLVERS = ("batch", "daqp", "osqp")
OCTAGONS = ("circumscribed", "inscribed")

#: Apothem / circumradius of the regular octagon.
OCTAGON_APOTHEM = math.cos(math.pi / 8)


def input_weight(r: float | None, q: float, dt: float, dynamics: str = "single_integrator") -> float:
    """The MPC's input weight: ``r``, or its default ``q dt^2`` (single integrator) / 0.1 (double).

    ``r = q dt^2`` prices a step ``dt u`` like a position error of the same
    length: the tracking gain is ``k dt = 0.62`` per step, so the plan runs at
    full speed toward a target at least ``1.6 max_speed dt`` away (module docstring).
    """
    if r is not None:
        return float(r)
    return float(q) * float(dt) ** 2 if dynamics == "single_integrator" else 0.1


def speed_octagon_scale(octagon: str | None, dynamics: str) -> float:
    """Bound of the speed octagon fed to the QP, in units of ``max_speed`` (its apothem is this times cos(pi/8)).

    ``1 / cos(pi/8)`` (circumscribed about the speed disc) for the single
    integrator by default; 1 (inscribed) for ``octagon="inscribed"`` and the
    double integrator.
    """
    if octagon == "inscribed" or dynamics != "single_integrator":
        return 1.0
    return 1.0 / OCTAGON_APOTHEM


def _osqp():
    """OSQP and its two accepted status values, imported on first use (it costs 70 ms at import)."""
    import osqp

    return osqp, osqp.SolverStatus.OSQP_SOLVED.value, osqp.SolverStatus.OSQP_SOLVED_INACCURATE.value


#: A plan from an inaccurate OSQP solve is used only if it violates the cell by less, in units of
#: ``max_speed dt`` (the former 1e-6 m at the default 0.2 m step).
INACCURATE_TOL_STEPS = 5e-6
#: Default ``cell_margin``, in units of ``max_speed dt`` (the former 1e-3 m at the default 0.2 m step).
CELL_MARGIN_STEPS = 5e-3
#: Default OSQP ``eps_abs``, in units of ``max_speed dt`` (the former 1e-3 m at the default 0.2 m step).
EPS_ABS_STEPS = 5e-3
#: Primal tolerance of the batched active-set solve (m, m/s rows), in units of ``max_speed dt``
#: (the former 1e-9 at the default 0.2 m step).
PRIMAL_TOL_STEPS = 5e-9


#: Longest planning horizon (steps): the dense matrices grow as T^2 per robot.
MAX_HORIZON = 500


@dataclass(frozen=True, eq=False)
class QPLayout:
    """Fixed sparsity pattern of one robot's QP (variables ``z``, rows ``A z``).

    ``z = [x_1, .., x_T, u_0, .., u_{T-1}]`` (``nx`` then 2 entries per stage).
    Rows: dynamics (``T nx``), cell (``T K``), input octagon (``4 T``) and, for
    the double integrator, velocity octagon (``4 T``; the ``t = T`` rows have
    bounds 0, i.e. ``v_T = 0``).

    Attributes
    ----------
    horizon, n_rows_cell, nx : int
        T, K and the state size (2 or 4).
    n, m : int
        Number of variables and of constraint rows.
    rows, cols : (nnz,) int arrays
        Structural entries (COO), all nonzero.
    fixed : (nnz,) float array
        Values of the entries that do not depend on the cell.
    cell_entry, cell_src : int arrays
        Entries ``cell_entry`` take ``A_cell.reshape(K * 2)[cell_src]``.
    csc_perm : (nnz,) int array
        COO entry stored at each CSC data position (OSQP's ``Ax`` order).
    P_diag : (n,) float array
        Diagonal of the cost Hessian (OSQP's ``P``; cost ``z'Pz/2 + q'z``).
    """

    horizon: int
    n_rows_cell: int
    nx: int
    n: int
    m: int
    rows: np.ndarray
    cols: np.ndarray
    fixed: np.ndarray
    cell_entry: np.ndarray
    cell_src: np.ndarray
    csc_perm: np.ndarray
    P_diag: np.ndarray

    def ix(self, t: int) -> int:
        """Index in ``z`` of ``x_t`` (``t`` from 1)."""
        return (t - 1) * self.nx

    def iu(self, t: int) -> int:
        """Index in ``z`` of ``u_t`` (``t`` from 0)."""
        return self.horizon * self.nx + 2 * t

    def marker_matrix(self, offset: int = 0) -> sp.coo_matrix:
        """COO matrix whose entry ``e`` holds ``e + 1 + offset`` (to track order)."""
        import scipy.sparse as sp

        data = np.arange(len(self.rows), dtype=float) + 1.0 + offset
        return sp.coo_matrix((data, (self.rows, self.cols)), shape=(self.m, self.n))


def _dynamics(dt: float, nx: int) -> tuple[np.ndarray, np.ndarray]:
    if nx == 2:
        return np.eye(2), dt * np.eye(2)
    Ad = np.eye(4)
    Ad[0, 2] = Ad[1, 3] = dt
    Bd = np.zeros((4, 2))
    Bd[0, 0] = Bd[1, 1] = 0.5 * dt * dt
    Bd[2, 0] = Bd[3, 1] = dt
    return Ad, Bd


def build_qp_layout(
    horizon: int, n_rows_cell: int, dt: float, dynamics: str, q: float, r: float, qf: float
) -> QPLayout:
    """The fixed QP pattern of one robot (see :class:`QPLayout`)."""
    T, K = int(horizon), int(n_rows_cell)
    nx = 2 if dynamics == "single_integrator" else 4
    Ad, Bd = _dynamics(dt, nx)
    n = T * (nx + 2)
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    src: list[int] = []

    def add(r_, c_, v_, s_=-1):
        rows.append(r_)
        cols.append(c_)
        vals.append(v_)
        src.append(s_)

    ix = lambda t: (t - 1) * nx  # noqa: E731
    iu = lambda t: T * nx + 2 * t  # noqa: E731
    # dynamics: x_{t+1} - A_d x_t - B_d u_t = (A_d x_0 for t = 0, else 0)
    for t in range(T):
        for a in range(nx):
            row = t * nx + a
            add(row, ix(t + 1) + a, 1.0)
            if t > 0:
                for c in range(nx):
                    if Ad[a, c] != 0.0:
                        add(row, ix(t) + c, -Ad[a, c])
            for c in range(2):
                if Bd[a, c] != 0.0:
                    add(row, iu(t) + c, -Bd[a, c])
    base = T * nx
    # cell: A_cell[k] . p_t <= b_k   (t = 1..T)
    for t in range(1, T + 1):
        for k in range(K):
            for d in range(2):
                add(base + (t - 1) * K + k, ix(t) + d, 1.0, 2 * k + d)
    base += T * K
    # input octagon
    for t in range(T):
        for j, (dx, dy) in enumerate(OCTAGON_DIRS):
            if dx != 0.0:
                add(base + 4 * t + j, iu(t), dx)
            if dy != 0.0:
                add(base + 4 * t + j, iu(t) + 1, dy)
    base += 4 * T
    if nx == 4:  # velocity octagon on v_1..v_T
        for t in range(1, T + 1):
            for j, (dx, dy) in enumerate(OCTAGON_DIRS):
                if dx != 0.0:
                    add(base + 4 * (t - 1) + j, ix(t) + 2, dx)
                if dy != 0.0:
                    add(base + 4 * (t - 1) + j, ix(t) + 3, dy)
        base += 4 * T
    m = base
    rows_a = np.array(rows, dtype=np.int64)
    cols_a = np.array(cols, dtype=np.int64)
    src_a = np.array(src, dtype=np.int64)
    import scipy.sparse as sp

    marker = sp.coo_matrix((np.arange(len(rows_a), dtype=float) + 1.0, (rows_a, cols_a)), shape=(m, n)).tocsc()
    csc_perm = marker.data.astype(np.int64) - 1
    if len(csc_perm) != len(rows_a):
        raise AssertionError("duplicate entries in the QP pattern")
    P_diag = np.zeros(n)
    for t in range(1, T + 1):
        P_diag[ix(t) : ix(t) + 2] = 2.0 * (qf if t == T else q)
    P_diag[T * nx :] = 2.0 * r
    return QPLayout(
        T, K, nx, n, m, rows_a, cols_a, np.array(vals), np.nonzero(src_a >= 0)[0], src_a[src_a >= 0], csc_perm, P_diag
    )


def qp_vectors(
    layout: QPLayout,
    hp: HalfPlanes,
    positions,
    velocities,
    targets,
    dt: float,
    max_speed: float,
    max_accel: float,
    cell_margin: float,
):
    """Per-robot QP data in coordinates relative to each robot's position.

    Parameters
    ----------
    layout : QPLayout
    hp : HalfPlanes with ``K == layout.n_rows_cell``
    positions, velocities, targets : (N, 2) arrays (m, m/s, m)
    dt, max_speed, max_accel, cell_margin : float

    Returns
    -------
    q : (N, n) linear cost
    lo, hi : (N, m) row bounds
    Ax : (N, nnz) values of ``A`` in OSQP's CSC order
    """
    T, K, nx = layout.horizon, layout.n_rows_cell, layout.nx
    N = len(positions)
    g = targets - positions
    q = np.zeros((N, layout.n))
    # q_w ||p - g||^2 = p' (P/2) p - (P g)' p + const, with P = 2 q_w
    qx = np.zeros((N, T, nx))
    qx[:, :, :2] = -layout.P_diag[: T * nx].reshape(T, nx)[None, :, :2] * g[:, None, :]
    q[:, : T * nx] = qx.reshape(N, -1)
    lo = np.empty((N, layout.m))
    hi = np.empty((N, layout.m))
    # dynamics rows: equality, t = 0 block = A_d x_0 with x_0 = (0, v_0)
    dyn = np.zeros((N, T, nx))
    if nx == 4:
        dyn[:, 0, :2] = dt * velocities
        dyn[:, 0, 2:] = velocities
    lo[:, : T * nx] = dyn.reshape(N, -1)
    hi[:, : T * nx] = dyn.reshape(N, -1)
    base = T * nx
    b_rel = hp.b - np.einsum("nkd,nd->nk", hp.A, positions) - cell_margin
    b_rel = np.where(hp.mask, b_rel, np.inf)
    lo[:, base : base + T * K] = -np.inf
    hi[:, base : base + T * K] = np.tile(b_rel, (1, T))
    base += T * K
    umax = (max_speed if nx == 2 else max_accel) * OCTAGON_APOTHEM
    lo[:, base : base + 4 * T] = -umax
    hi[:, base : base + 4 * T] = umax
    base += 4 * T
    if nx == 4:
        vmax = max_speed * OCTAGON_APOTHEM
        lo[:, base : base + 4 * T] = -vmax
        hi[:, base : base + 4 * T] = vmax
        # v_T = 0 through the two axis rows only (4 zero rows for 2 unknowns
        # would be a degenerate active set, on which OSQP's polishing fails)
        last = base + 4 * (T - 1) + np.array([0, 2])
        lo[:, last] = 0.0
        hi[:, last] = 0.0
    vals = np.broadcast_to(layout.fixed, (N, len(layout.fixed))).copy()
    vals[:, layout.cell_entry] = hp.A.reshape(N, K * 2)[:, layout.cell_src]
    return q, lo, hi, vals[:, layout.csc_perm]


def _osqp_settings(max_iter, eps_abs, eps_rel, polish, adaptive_rho, check_termination=25):
    return dict(
        verbose=False,
        max_iter=int(max_iter),
        eps_abs=float(eps_abs),
        eps_rel=float(eps_rel),
        polishing=bool(polish),
        warm_starting=True,
        adaptive_rho=bool(adaptive_rho),
        check_termination=int(check_termination),
    )


class MPCController(Controller):
    """BVC model-predictive controller: condensed QP (batched active set or DAQP) or sparse QP (OSQP).

    Parameters
    ----------
    horizon : int
        T, planning steps (Guo & Zuo: 20).
    q, r, qf : float
        Weights ``Q = q I``, ``R = r I``, ``Q_f = qf I``. ``r = None`` (default):
        ``q dt^2`` for the single integrator (full speed toward a target at
        least 1.6 steps away; module docstring), 0.1 for the double integrator.
    dynamics : {"single_integrator", "double_integrator"}
    octagon : {"circumscribed", "inscribed"} or None
        Speed octagon of the single integrator: circumscribed about the speed
        disc (plan at full speed in every direction; the executed step is
        capped at ``max_speed dt``) or inscribed in it (a subset of the disc,
        up to 7.6 % slower). ``None`` (default): circumscribed for the single
        integrator, inscribed for the double integrator (the only choice there).
    max_accel : float, m/s^2
        Acceleration bound (double integrator only).
    solver : {"batch", "daqp", "osqp"}, optional
        QP backend. Default ``"batch"``: the condensed dense QP of all robots
        in one compiled dual active-set solve, hot-started per robot.
        ``"daqp"``: the same QP with DAQP (single integrator only).
        ``"osqp"``: the sparse QP with OSQP.
    iter_limit : int
        ``"batch"``: active-set iterations per robot (reaching it is a failure).
    daqp_iter_limit : int
        DAQP active-set iteration limit (a solve reaching it is a failure).
    hot_start : bool
        ``"batch"`` and ``"daqp"``: start each robot's solve from its previous active set.
    layout : {"batched", "per_robot"}
        OSQP: one block-diagonal problem for all robots, or one per robot.
    cell_margin : float or None, m
        The plan is kept this far inside the cell, so that OSQP's tolerance
        rarely puts the executed point outside (it would be projected).
        ``None`` (default): ``0.005 max_speed dt`` (1 mm at the default
        0.2 m step), so that the plans do not depend on the length scale.
    max_iter, eps_abs, eps_rel, polish, adaptive_rho
        OSQP settings. The defaults (loose ``eps`` 1e-3 plus polishing) were
        the fastest setting that kept projections rare (docs/controllers.md).
        ``eps_abs = None`` (default): ``0.005 max_speed dt`` (1e-3 m at the
        default step); a number is in m.
    refine : bool
        ``per_robot`` layout only: when polishing fails and the plan leaves
        the cell, continue the solve with 100x tighter tolerances.
    """

    name = "mpc"
    uses_cells = True

    def __init__(
        self,
        *,
        horizon: int = 20,
        q: float = 1.0,
        r: float | None = None,
        qf: float = 10.0,
        dynamics: str = "single_integrator",
        octagon: str | None = None,
        max_accel: float = 2.0,
        layout: str = "per_robot",
        cell_margin: float | None = None,
        max_iter: int = 4000,
        eps_abs: float | None = None,
        eps_rel: float = 1e-3,
        polish: bool = True,
        adaptive_rho: bool = True,
        refine: bool = False,
        check_termination: int = 25,
        shift_warm_start: bool = False,
        solver: str | None = None,
        daqp_iter_limit: int = 1000,
        hot_start: bool = True,
        iter_limit: int = 1000,
    ):
        self.solver = solver
        self.iter_limit = iter_limit
        self.daqp_iter_limit = daqp_iter_limit
        self.hot_start = hot_start
        self.horizon = horizon
        self.q = q
        self.r = r
        self.qf = qf
        self.dynamics = dynamics
        self.octagon = octagon
        self.max_accel = max_accel
        self.layout = layout
        self.cell_margin = cell_margin
        self.max_iter = max_iter
        self.eps_abs = eps_abs
        self.eps_rel = eps_rel
        self.polish = polish
        self.adaptive_rho = adaptive_rho
        self.refine = refine
        self.check_termination = check_termination
        self.shift_warm_start = shift_warm_start

    # ------------------------------------------------------------------ setup
    def _validate(self):
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics: expected one of {', '.join(DYNAMICS)}, got {self.dynamics!r}")
        if self.solver is not None and self.solver not in SOLVERS:
            raise ValueError(f"solver: expected one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if self.solver == "daqp" and self.dynamics != "single_integrator":
            raise ValueError("solver: 'daqp' supports only dynamics='single_integrator' (hint: solver='osqp')")
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout: expected one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if (
            isinstance(self.horizon, bool)
            or not isinstance(self.horizon, (int, float, np.integer))
            or int(self.horizon) != self.horizon
            or not 1 <= self.horizon <= MAX_HORIZON
        ):
            raise ValueError(f"horizon: expected an integer in 1..{MAX_HORIZON}, got {self.horizon!r}")
        for name in ("q", "qf") + (("r",) if self.r is not None else ()):
            if not (getattr(self, name) >= 0):
                raise ValueError(f"{name}: expected a number >= 0, got {getattr(self, name)!r}")
        if self.octagon not in OCTAGONS + (None,):
            raise ValueError(f"octagon: expected one of {', '.join(map(repr, OCTAGONS))} or None, got {self.octagon!r}")
        if self.octagon == "circumscribed" and self.dynamics != "single_integrator":
            raise ValueError("octagon: 'circumscribed' needs dynamics='single_integrator' (hint: octagon=None)")
        if not input_weight(self.r, self.q, self.scenario.dt, self.dynamics) > 0 and not self.q > 0:
            raise ValueError("q, r: at least one must be > 0 (hint: q=1.0, r=None)")
        if self.eps_abs is not None and not self.eps_abs >= 0:
            raise ValueError(f"eps_abs: expected a number >= 0 or None, got {self.eps_abs!r}")
        if not self.max_accel > 0:
            raise ValueError(f"max_accel: expected a number > 0, got {self.max_accel!r}")
        if isinstance(self.iter_limit, bool) or int(self.iter_limit) != self.iter_limit or self.iter_limit < 1:
            raise ValueError(f"iter_limit: expected an integer >= 1, got {self.iter_limit!r}")
        if self.cell_margin is not None and not self.cell_margin >= 0:
            raise ValueError(f"cell_margin: expected a number >= 0, got {self.cell_margin!r}")

    def reset(self, scenario) -> None:
        super().reset(scenario)
        self._validate()
        #: the backend in use ("batch", "daqp" or "osqp")
        self.backend = self.solver or "batch"
        #: the input weight in use (``r``, or its default for the dynamics and ``dt``)
        self.r_ = input_weight(self.r, self.q, scenario.dt, self.dynamics)
        #: speed octagon bound / max_speed fed to the QP (apothem = bound cos(pi/8))
        self._speed_scale = speed_octagon_scale(self.octagon, self.dynamics)
        step = scenario.max_speed * scenario.dt  # the length unit of the defaults (module docstring)
        #: the cell margin in use, m (``cell_margin``, or its default in units of a step)
        self.cell_margin_ = CELL_MARGIN_STEPS * step if self.cell_margin is None else float(self.cell_margin)
        #: OSQP's eps_abs in use
        self.eps_abs_ = EPS_ABS_STEPS * step if self.eps_abs is None else float(self.eps_abs)
        self._inaccurate_tol = INACCURATE_TOL_STEPS * step
        self._primal_tol = PRIMAL_TOL_STEPS * step
        n = scenario.n_robots
        self.velocities = np.zeros((n, 2))
        self._K = 0
        self._solvers: list | None = None
        self._z: np.ndarray | None = None
        self._batch: BatchedQP | None = None

    def _max_speeds(self, n: int) -> np.ndarray:
        """Speed limit of each robot ``(N,)``, m/s (the one place the MPC reads it; per robot in a mixed fleet)."""
        sc = self.scenario
        if n == sc.n_robots:
            return np.asarray(sc.robot_speeds, dtype=float)
        return np.broadcast_to(np.asarray(sc.max_speed, dtype=float), (n,))

    def _build(self, K: int, n: int):
        sc = self.scenario
        self._K = K
        self._qp = build_qp_layout(self.horizon, K, sc.dt, self.dynamics, self.q, self.r_, self.qf)
        L = self._qp
        self._z = None
        if self.backend == "daqp":
            self._dense = CondensedSingleIntegrator(
                self.horizon,
                sc.dt,
                self.q,
                self.r_,
                self.qf,
                K,
                n,
                sc.max_speed * self._speed_scale * OCTAGON_APOTHEM,
                self.daqp_iter_limit,
                self.hot_start,
            )
            self._solvers = []
            return
        settings = _osqp_settings(
            self.max_iter, self.eps_abs_, self.eps_rel, self.polish, self.adaptive_rho, self.check_termination
        )
        A1 = L.marker_matrix().tocsc()
        A1.data = L.fixed[L.csc_perm].copy()
        import scipy.sparse as sp

        osqp, _, _ = _osqp()
        P1 = sp.diags(L.P_diag, format="csc")
        zero_l = np.full(L.m, -np.inf)
        zero_u = np.full(L.m, np.inf)
        if self.layout == "batched":
            A = sp.block_diag([A1] * n, format="csc")
            P = sp.block_diag([P1] * n, format="csc")
            # block_diag keeps every block's CSC order, so OSQP's Ax is the
            # per-robot values concatenated; checked here once.
            mk = sp.block_diag([L.marker_matrix(i * len(L.rows)).tocsc() for i in range(n)], format="csc")
            expect = (np.arange(n)[:, None] * len(L.rows) + L.csc_perm[None, :] + 1).ravel()
            if not np.array_equal(mk.data.astype(np.int64), expect):
                raise AssertionError("unexpected CSC order of the block-diagonal QP")
            s = osqp.OSQP()
            s.setup(P, np.zeros(L.n * n), A, np.tile(zero_l, n), np.tile(zero_u, n), **settings)
            self._solvers = [s]
        else:
            self._solvers = []
            for _ in range(n):
                s = osqp.OSQP()
                # OSQP may keep (and scale) the arrays it is given: one copy each
                s.setup(P1.copy(), np.zeros(L.n), A1.copy(), zero_l.copy(), zero_u.copy(), **settings)
                self._solvers.append(s)
        self._z = None

    # ------------------------------------------------------------------- step
    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        p = np.asarray(inp.positions, dtype=float)
        tg = np.asarray(inp.targets, dtype=float)
        cells = self.cells_of(inp)
        n = len(p)
        dt = sc.dt
        max_step = self._max_speeds(n) * dt  # (N,): the safety tail caps every robot at its own speed
        if self.backend == "batch":
            return self._step_batch(p, tg, cells, n, dt, max_step)
        counts = cells.counts
        K = max(int(counts.max()) if n else 0, 4)
        if self._solvers is None or K > self._K:
            self._build(max(K + 2, 8), n)
        L = self._qp
        if self.backend == "daqp":
            return self._step_daqp(inp, p, tg, cells, n, dt, max_step)
        solvers = self._solvers
        _, _SOLVED, _SOLVED_INACCURATE = _osqp()
        assert solvers is not None  # built above
        hp = cell_halfplanes(cells, self._K)
        vmax = sc.max_speed * self._speed_scale
        q, lo, hi, Ax = qp_vectors(L, hp, p, self.velocities, tg, dt, vmax, self.max_accel, self.cell_margin_)
        # empty cells: the robot stays put; give its block a trivially feasible problem
        lo[hp.empty] = np.where(np.isfinite(lo[hp.empty]), 0.0, -np.inf)
        hi[hp.empty] = np.where(np.isfinite(hi[hp.empty]), 0.0, np.inf)

        # Warm start: OSQP reuses the previous (x, y) of each workspace. The plan
        # is relative to the robot, so the unshifted previous plan is already a
        # close guess; shifting x by one stage (``_shift_plan``) measured worse
        # (mean 201 vs 178 iterations on circle(n=100)) because y stays unshifted.
        zshift = _shift_plan(self._z, L) if (self.shift_warm_start and self._z is not None) else None
        t0 = time.perf_counter()
        z = np.full((n, L.n), np.nan)
        ok = np.zeros(n, dtype=bool)
        if self.layout == "batched":
            s = solvers[0]
            s.update(q=q.ravel().copy(), l=lo.ravel().copy(), u=hi.ravel().copy(), Ax=Ax.ravel().copy())
            if zshift is not None:
                s.warm_start(x=zshift.ravel().copy())
            res = s.solve(raise_error=False)
            st = res.info.status_val
            if st in (_SOLVED, _SOLVED_INACCURATE) and res.x is not None:
                z = np.asarray(res.x).reshape(n, L.n).copy()
                ok[:] = True if st == _SOLVED else self._plan_ok(z, hp, p)
        else:
            inacc = np.zeros(n, dtype=bool)
            for i, s in enumerate(solvers):
                if hp.empty[i]:
                    continue
                ti = time.perf_counter()
                # copies: osqp-python 1.1.3 misreads row views of a 2-D array
                # (it ignores their offset), giving silently wrong solutions
                s.update(q=q[i].copy(), l=lo[i].copy(), u=hi[i].copy(), Ax=Ax[i].copy())
                if zshift is not None:
                    s.warm_start(x=zshift[i].copy())
                res = s.solve(raise_error=False)
                st = res.info.status_val
                if (
                    self.refine
                    and st in (_SOLVED, _SOLVED_INACCURATE)
                    and res.info.status_polish != 1
                    and self._plan_violation(res.x, hp, i, p[i]) > 0.0
                ):
                    # polishing failed and the plan leaves the (unshrunk) cell:
                    # continue ADMM from this iterate with 100x tighter tolerances
                    s.update_settings(eps_abs=self.eps_abs_ * 1e-2, eps_rel=self.eps_rel * 1e-2)
                    res = s.solve(raise_error=False)
                    s.update_settings(eps_abs=self.eps_abs_, eps_rel=self.eps_rel)
                    st = res.info.status_val
                    self.diagnostics.refinements += 1
                if st in (_SOLVED, _SOLVED_INACCURATE) and res.x is not None:
                    z[i] = res.x
                    ok[i] = True
                    inacc[i] = st == _SOLVED_INACCURATE
                self.diagnostics.robot_solve_times.append(time.perf_counter() - ti)
            if inacc.any():
                ok &= self._plan_ok(np.nan_to_num(z), hp, p) | ~inacc
        self.diagnostics.solve_times.append(time.perf_counter() - t0)
        ok &= ~hp.empty & np.isfinite(z).all(axis=1)

        nx = L.nx
        p1 = p + np.where(ok[:, None], np.nan_to_num(z[:, L.ix(1) : L.ix(1) + 2]), 0.0)
        v1 = np.zeros((n, 2))
        if nx == 4:
            v1 = np.where(ok[:, None], np.nan_to_num(z[:, L.ix(1) + 2 : L.ix(1) + 4]), 0.0)
        failed = ~ok & ~hp.empty
        if nx == 4:
            _brake(p, self.velocities, failed, p1, v1, dt, self.max_accel)
        v1[hp.empty] = 0.0
        safe = finish_step(
            cells, p, p1, max_step=max_step, failed=failed if nx == 2 else None, targets=tg, halfplanes=hp
        )
        p1 = safe.positions
        self.velocities = v1
        self._z = np.where(ok[:, None], z, 0.0)
        states = np.nan_to_num(z[:, : L.horizon * nx]).reshape(n, L.horizon, nx)
        diag = self.diagnostics
        diag.last_plan = np.where(ok[:, None, None], p[:, None, :] + states[:, :, :2], np.nan)
        diag.last_plan_velocities = np.zeros_like(diag.last_plan)
        if nx == 4:
            diag.last_plan_velocities = np.where(ok[:, None, None], states[:, :, 2:], np.nan)
        return StepOutput(p1, solver_failures=int(failed.sum()), projections=safe.projected)

    def _step_batch(self, p, tg, cells, n, dt, max_step):
        """One step with the batched condensed backend (both dynamics)."""
        double = self.dynamics == "double_integrator"
        if self._batch is None:
            self._cqp = condensed_qp(self.dynamics, self.horizon, dt, self.q, self.r_, self.qf)
            self._batch = BatchedQP(
                self._cqp.pattern, self.iter_limit, primal_tol=self._primal_tol, hot_start=self.hot_start
            )
        cq = self._cqp
        T = cq.horizon
        hp = cell_halfplanes(cells)
        v0 = self.velocities if (double and self.velocities.shape == (n, 2)) else np.zeros((n, 2))
        b_rel = np.where(hp.mask, hp.b - np.einsum("nkd,nd->nk", hp.A, p) - self.cell_margin_, np.inf)
        t0 = time.perf_counter()
        sol = self._batch.solve(
            cq.linear_cost(tg - p, v0),
            hp.A,
            b_rel,
            cq.limits(self._max_speeds(n) * self._speed_scale, self.max_accel),
            cq.offsets(v0),
            hp.empty,
        )
        self.diagnostics.solve_times.append(time.perf_counter() - t0)
        self.diagnostics.iterations.append(sol.iterations)
        # the channels at the optimum: inputs, positions p_1..p_T - p_0, velocities
        ok = (sol.flags == SOLVED) & np.isfinite(sol.channels).all(axis=(1, 2, 3))
        u = sol.channels[:, CH_INPUT].reshape(n, 2 * T)
        all_ok = bool(ok.all())
        # p_1..p_T - p_0 (zero for failed robots); a view when every solve succeeded (nothing writes it)
        rel = sol.channels[:, CH_POSITION] if all_ok else np.where(ok[:, None, None], sol.channels[:, CH_POSITION], 0.0)
        vel = sol.channels[:, CH_VELOCITY] if double else rel
        p1 = p + (rel[:, 0] if all_ok else np.where(ok[:, None], rel[:, 0], 0.0))
        failed = ~ok & ~hp.empty
        if double:
            v1 = np.where(ok[:, None], vel[:, 0], 0.0)
            _brake(p, v0, failed, p1, v1, dt, self.max_accel)
            v1[hp.empty] = 0.0
        safe = finish_step(
            cells, p, p1, max_step=max_step, failed=None if double else failed, targets=tg, halfplanes=hp
        )
        self.velocities = v1 if double else np.zeros((n, 2))
        diag = self.diagnostics
        # (arrays of the solution are fresh each step: views are safe; np.zeros is lazily zeroed memory)
        diag.last_plan = p[:, None, :] + rel
        if not all_ok:
            diag.last_plan[~ok] = np.nan
        diag.last_plan_velocities = np.where(ok[:, None, None], vel, np.nan) if double else np.zeros(rel.shape)
        diag.last_inputs = u if all_ok else np.where(ok[:, None], u, np.nan)
        n_failed = int(failed.sum()) if double else safe.failed
        return StepOutput(safe.positions, solver_failures=n_failed, projections=safe.projected)

    def _step_daqp(self, inp, p, tg, cells, n, dt, max_step):
        """One step with the condensed DAQP backend (single integrator)."""
        D = self._dense
        sc = self.scenario
        T = self.horizon
        hp = cell_halfplanes(cells, self._K)
        t0 = time.perf_counter()
        u, ok = D.solve(hp, p, tg, self.cell_margin_, self.diagnostics.robot_solve_times, unit=sc.max_speed * dt)
        self.diagnostics.solve_times.append(time.perf_counter() - t0)
        self.diagnostics.iterations.append(D.iterations.copy())
        ok &= ~hp.empty & np.isfinite(u).all(axis=1)
        uu = np.nan_to_num(u).reshape(n, T, 2)
        rel = dt * np.cumsum(uu, axis=1)  # p_1..p_T - p_0
        p1 = p + np.where(ok[:, None], rel[:, 0], 0.0)
        safe = finish_step(cells, p, p1, max_step=max_step, failed=~ok, targets=tg, halfplanes=hp)
        p1 = safe.positions
        self.velocities = np.zeros((n, 2))
        diag = self.diagnostics
        diag.last_plan = np.where(ok[:, None, None], p[:, None, :] + rel, np.nan)
        diag.last_plan_velocities = np.zeros_like(diag.last_plan)
        diag.last_inputs = np.where(ok[:, None], u, np.nan)
        return StepOutput(p1, solver_failures=safe.failed, projections=safe.projected)

    def _plan_violation(self, zi, hp, i, pi):
        """Largest cell violation (m) of robot ``i``'s planned positions ``zi``."""
        L = self._qp
        rel = np.asarray(zi)[: L.horizon * L.nx].reshape(L.horizon, L.nx)[:, :2]
        s = (rel + pi) @ hp.A[i].T - hp.b[i]
        return float(np.max(np.where(hp.mask[i], s, -np.inf)))

    def _plan_ok(self, z, hp, p):
        """Per robot: planned positions violate the cell by at most ``INACCURATE_TOL_STEPS`` steps."""
        L = self._qp
        rel = z[:, : L.horizon * L.nx].reshape(len(p), L.horizon, L.nx)[:, :, :2]
        viol = max_violation(hp, rel + p[:, None, :])
        return np.nan_to_num(viol, nan=np.inf).max(axis=1) <= self._inaccurate_tol


def _brake(p, v0, failed, p1, v1, dt, max_accel):
    """Failed double-integrator robots brake as hard as allowed: ``v_1 = v_0 - dt a``, ``||a|| <= max_accel``.

    Writes ``p1`` and ``v1`` (N, 2) of the ``failed`` robots in place.
    """
    if not failed.any():
        return
    vf = v0[failed]
    dv = np.linalg.norm(vf, axis=1, keepdims=True)
    cut = np.minimum(dv, max_accel * dt)
    a = -vf / np.maximum(dv, 1e-300) * (cut / dt)
    p1[failed] = p[failed] + dt * vf + 0.5 * dt * dt * a
    v1[failed] = vf + dt * a


def _shift_plan(z: np.ndarray, L: QPLayout) -> np.ndarray:
    """Previous plans advanced one stage (last state repeated, last input 0).

    The plans are relative to the previous position; re-centre them on the
    new one (``x_1`` of the old plan) so they stay a good warm start.
    """
    n = len(z)
    T, nx = L.horizon, L.nx
    x = z[:, : T * nx].reshape(n, T, nx)
    u = z[:, T * nx :].reshape(n, T, 2)
    xs = np.concatenate([x[:, 1:], x[:, -1:]], axis=1).copy()
    xs[:, :, :2] -= x[:, :1, :2]
    us = np.concatenate([u[:, 1:], np.zeros((n, 1, 2))], axis=1)
    return np.concatenate([xs.reshape(n, -1), us.reshape(n, -1)], axis=1)
