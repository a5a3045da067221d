"""The stepping :class:`Simulator3D` and ``simulate_3d``, a loop over it.

One step, for all robots at once (as :class:`bvcnav.Simulator` in 2D)::

    targets = navigator.targets(p)                  # center ball / goal / right-hand detour
    cells   = buffered_cells_3d(p, r_s, c, W)       # half-spaces per robot
    p_next  = controller(cells, targets)            # inside each robot's cell
    check separation (scaled metric) and workspace  # counted, never hidden
    navigator.update(p, p_next)

Separation is measured in the downwash-scaled metric ``||(dx, dy, dz / c)||``,
in which the ellipsoidal robots are balls of radius ``r_s``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..metrics import COLLISION_TOL, path_lengths
from ..navigation.navigator import DeadlockOptions
from .cells import Cells3D, as_points_3d, buffered_cells_3d, scale_z
from .geometric import geometric_step_3d
from .navigation import Navigator3D
from .scenario import Scenario3D

__all__ = ["Simulator3D", "SimulationResult3D", "simulate_3d", "CONTROLLERS_3D", "separation_3d", "run_metrics_3d"]

#: Controllers the 3D simulator accepts.
CONTROLLERS_3D = ("geometric", "mpc")


@dataclass(frozen=True, eq=False)
class SimulationResult3D:
    """Everything a 3D run produced.

    Attributes
    ----------
    scenario : Scenario3D
    controller : str
    positions : (T+1, N, 3) float array, m
    status : (N,) str array
        ``reached``, ``deadlock`` or ``timeout``.
    metrics : dict
        As in 2D (:mod:`bvcnav.metrics`); ``min_distance`` is in the
        downwash-scaled metric (m; the Euclidean distance when ``c = 1``).
    targets : (T, N, 3) float array, m
    flagged_counts : (T,) int array
    step_times : (T,) float array, s
    options : dict
    """

    scenario: Scenario3D
    controller: str
    positions: np.ndarray
    status: np.ndarray
    metrics: dict
    targets: np.ndarray
    flagged_counts: np.ndarray
    step_times: np.ndarray
    options: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.positions) - 1

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.positions)) * self.scenario.dt


def separation_3d(positions: np.ndarray, downwash: float, threshold: float, graph=None) -> tuple[float, int]:
    """Minimum scaled pairwise distance and number of pairs below ``threshold``.

    Parameters
    ----------
    positions : (N, 3) array, m
    downwash : float
    threshold : float, m
    graph : (ptr, idx), optional
        A superset of the scaled Delaunay graph: the nearest neighbour of every
        point is a Delaunay neighbour, so the minimum over its edges is exact.
    """
    from scipy.spatial import cKDTree

    n = len(positions)
    if n < 2:
        return float("inf"), 0
    q = scale_z(positions, downwash)
    if graph is not None:
        ptr, idx = graph
        rows = np.repeat(np.arange(n), np.diff(ptr))
        dmin = float(np.sqrt(((q[idx] - q[rows]) ** 2).sum(axis=1)).min())
        if dmin >= threshold:
            return dmin, 0
    tree = cKDTree(q)
    if graph is None:
        dd, _ = tree.query(q, k=2)
        dmin = float(dd[:, 1].min())
        if dmin >= threshold:
            return dmin, 0
    return dmin, len(tree.query_pairs(threshold, output_type="ndarray"))


def _workspace_violations(scenario: Scenario3D, p: np.ndarray) -> int:
    ws = scenario.workspace_halfspaces
    if ws is None:
        return 0
    a, b = ws
    return int(((p @ a.T - b).max(axis=1) > COLLISION_TOL).sum())


def _smoothness(positions: np.ndarray, dt: float) -> dict:
    out = {}
    for key, order in (("mean_sq_accel", 2), ("mean_sq_jerk", 3)):
        if len(positions) <= order:
            out[key] = 0.0
            continue
        d = np.diff(positions, n=order, axis=0) / dt**order
        out[key] = float(np.einsum("tnd,tnd->tn", d, d).mean())
    return out


def run_metrics_3d(scenario: Scenario3D, positions: np.ndarray, status: np.ndarray, **measured) -> dict:
    """The metrics dict of a 3D run, with the keys and definitions of :func:`bvcnav.metrics.run_metrics`."""
    steps = len(positions) - 1
    lengths = path_lengths(positions)
    straight = float(np.linalg.norm(scenario.goals - scenario.starts, axis=1).sum())
    reached = status == "reached"
    success = bool(reached.all())
    return {
        "n_robots": len(status),
        "success": success,
        "reached": int(reached.sum()),
        "deadlocked": int((status == "deadlock").sum()),
        "timed_out": int((status == "timeout").sum()),
        "steps": steps,
        "makespan_s": steps * scenario.dt if success else None,
        "min_distance": float(measured["min_distance"]),
        "collisions": int(measured["collisions"]),
        "workspace_violations": int(measured["workspace_violations"]),
        "path_length_total": float(lengths.sum()),
        "path_length_ratio": float(lengths.sum() / straight) if straight > 0 else 1.0,
        "mean_step_ms": float(np.mean(measured["step_times"]) * 1e3) if len(measured["step_times"]) else 0.0,
        **_smoothness(positions, scenario.dt),
        **measured["navigation"],
        "solver_failures": int(measured["solver_failures"]),
        "projections": 0,
    }


@functools.cache
def _warm_up() -> None:
    """Load (or compile) the numba kernels once per process, outside the step timing."""
    p = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    geometric_step_3d(buffered_cells_3d(p, 0.1), p[::-1], 0.1)


class Simulator3D:
    """A stepping simulator in 3D: one BVC step of every robot per :meth:`step`.

    Parameters
    ----------
    scenario : Scenario3D
    controller : {"geometric", "mpc"}
    deadlock : DeadlockOptions or dict, optional
        Detection / right-hand rule settings (:class:`Navigator3D`).
    **options
        Controller options (``mpc``: ``horizon``, ``weight_input``, ...; see
        :class:`bvcnav.space3d.mpc.MPC3D`).

    Examples
    --------
    >>> from bvcnav.space3d import Simulator3D, builtin
    >>> sim = Simulator3D(builtin.layers(per_layer=4))
    >>> result = sim.run(400)
    >>> bool(result.metrics["success"]), result.metrics["min_distance"] >= 0.4
    (True, True)
    """

    def __init__(
        self,
        scenario: Scenario3D,
        controller: str = "geometric",
        *,
        deadlock: DeadlockOptions | dict | None = None,
        **options,
    ):
        from ..simulation import _deadlock_options

        if not isinstance(scenario, Scenario3D):
            raise ValueError(f"scenario: expected a Scenario3D, got {type(scenario).__name__}")
        if controller not in CONTROLLERS_3D:
            raise ValueError(f"controller: expected one of {', '.join(CONTROLLERS_3D)} in 3D, got {controller!r}")
        self.controller = controller
        self._mpc = None
        if controller == "mpc":
            from .mpc import MPC3D

            self._mpc = MPC3D(**options)
        elif options:
            raise ValueError(f"{next(iter(options))}: unknown option for the geometric controller (it takes none)")
        self._options = dict(options)
        self._deadlock = _deadlock_options(deadlock)
        _warm_up()
        self.scenario = scenario
        self._ws = scenario.workspace_halfspaces
        self._threshold = 2 * scenario.safety_radius - COLLISION_TOL
        self._p = np.array(scenario.starts, dtype=float)
        self._nav = Navigator3D(scenario, self._deadlock)
        self.step_count = 0
        self._traj: list[np.ndarray] = [self._p]
        self._targets_log: list[np.ndarray] = []
        self._flagged_log: list[int] = []
        self._times: list[float] = []
        self._cells: Cells3D | None = None
        self._min_dist, self._collisions = np.inf, 0
        self._violations = _workspace_violations(scenario, self._p)
        self._failures = 0

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) current positions, m (read-only view)."""
        v = self._p.view()
        v.setflags(write=False)
        return v

    @property
    def n_robots(self) -> int:
        return len(self._p)

    @property
    def targets(self) -> np.ndarray:
        """(N, 3) the point each robot aims at in the next step, m."""
        return self._nav.targets(self._p)

    @property
    def cells(self) -> Cells3D:
        """Buffered cells of the current positions (the ones the next step uses)."""
        if self._cells is None:
            self._cells = self._compute_cells(self._p)
        return self._cells

    @property
    def reached(self) -> np.ndarray:
        return self._nav.reached(self._p)

    @property
    def status(self) -> np.ndarray:
        """(N,) str: ``reached``, ``stuck`` or ``moving``."""
        return np.where(self.reached, "reached", np.where(self._nav.flagged, "stuck", "moving")).astype("<U8")

    @property
    def done(self) -> bool:
        return bool(self.reached.all())

    def _compute_cells(self, p: np.ndarray) -> Cells3D:
        sc = self.scenario
        return buffered_cells_3d(p, sc.safety_radius, downwash=sc.downwash, workspace=self._ws)

    def step(self, positions=None) -> np.ndarray:
        """Move every robot one step inside its buffered cell.

        Parameters
        ----------
        positions : (N, 3) array_like, m, optional
            Measured positions to step from (replacing the simulated ones).

        Returns
        -------
        (N, 3) array, m: the next positions (read-only view).
        """
        sc = self.scenario
        if positions is not None:
            p = as_points_3d(positions, "positions", self.n_robots)
            self._violations += _workspace_violations(sc, p) - _workspace_violations(sc, self._p)
            self._p = p
            self._traj[-1] = p
            self._cells = None
        p = self._p
        t0 = time.perf_counter()
        targets = self._nav.targets(p)
        cells = self._cells if self._cells is not None else self._compute_cells(p)
        d, c = separation_3d(p, sc.downwash, self._threshold, (cells.neighbour_ptr, cells.neighbour_idx))
        self._min_dist, self._collisions = min(self._min_dist, d), self._collisions + c
        if self._mpc is not None:
            p_next, failures = self._mpc.step(cells, targets, sc.max_speed, sc.dt)
            self._failures += failures
        else:
            p_next, _ = geometric_step_3d(cells, targets, sc.max_speed * sc.dt)
        self._nav.update(p, p_next)
        self._times.append(time.perf_counter() - t0)
        self._violations += _workspace_violations(sc, p_next)
        self._targets_log.append(targets)
        self._flagged_log.append(int(self._nav.flagged.sum()))
        self._traj.append(p_next)
        self._p = p_next
        self._cells = None
        self.step_count += 1
        return self.positions

    def run(self, max_steps: int | None = None, progress: Callable[[int, int], None] | None = None):
        """Step until every robot is home or ``max_steps`` more steps ran; then :meth:`result`."""
        limit = self.scenario.max_steps if max_steps is None else int(max_steps)
        if limit < 0:
            raise ValueError(f"max_steps: expected an integer >= 0, got {max_steps}")
        for k in range(limit):
            if self.done:
                break
            self.step()
            if progress is not None:
                progress(k + 1, limit)
        return self.result()

    def set_goals(self, goals, robots=None) -> None:
        """New goals for some robots (rows ``robots``, default all); navigation restarts for them."""
        rows = np.arange(self.n_robots) if robots is None else np.unique(np.asarray(robots, dtype=np.int64))
        g = as_points_3d(goals, "goals", len(rows))
        new = np.array(self.scenario.goals)
        new[rows] = g
        self.scenario = self.scenario.replace(goals=new)
        old = self._nav
        self._nav = Navigator3D(self.scenario, self._deadlock, positions=self._p)
        keep = np.ones(self.n_robots, dtype=bool)
        keep[rows] = False
        self._nav.via[keep] = old.via[keep]  # via points planned from here for the new goals only
        for name in ("stall_count", "detour_left", "detour_side", "attempts", "best_distance", "goal_phase"):
            getattr(self._nav, name)[keep] = getattr(old, name)[keep]
        self._nav.best_distance[rows] = np.inf
        self._nav.goal_phase[rows] = True if self.scenario.center is None else self._nav._in_center(self._p[rows])
        self._nav.ever_stuck |= old.ever_stuck
        self._nav.deadlock_events, self._nav.step = old.deadlock_events, old.step
        self._nav.last_progress[:] = old.step

    def result(self) -> SimulationResult3D:
        """The run so far (metrics include the current configuration)."""
        sc = self.scenario
        d, c = separation_3d(self._p, sc.downwash, self._threshold)
        positions = np.stack(self._traj)
        status = self._nav.final_status(self._p)
        metrics = run_metrics_3d(
            sc,
            positions,
            status,
            min_distance=min(self._min_dist, d),
            collisions=self._collisions + c,
            workspace_violations=self._violations,
            step_times=np.array(self._times),
            navigation=self._nav.metrics(),
            solver_failures=self._failures,
        )
        targets = np.stack(self._targets_log) if self._targets_log else np.empty((0, self.n_robots, 3))
        return SimulationResult3D(
            scenario=sc,
            controller=self.controller,
            positions=positions,
            status=status,
            metrics=metrics,
            targets=targets,
            flagged_counts=np.array(self._flagged_log, dtype=np.int64),
            step_times=np.array(self._times),
            options={"controller_options": dict(self._options), "deadlock": self._deadlock},
        )


def simulate_3d(
    scenario: Scenario3D,
    controller: str = "geometric",
    *,
    max_steps: int | None = None,
    deadlock: DeadlockOptions | dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    **options,
) -> SimulationResult3D:
    """Run a 3D scenario to completion (a :class:`Simulator3D` stepped until done).

    Examples
    --------
    >>> from bvcnav.space3d import builtin, simulate_3d
    >>> r = simulate_3d(builtin.sphere(n=30))
    >>> bool(r.metrics["success"]), r.metrics["collisions"]
    (True, 0)
    """
    sim = Simulator3D(scenario, controller, deadlock=deadlock, **options)
    return sim.run(max_steps, progress)
