"""``simulate``: run a scenario with a controller and return a :class:`SimulationResult`.

One step, for all robots at once::

    targets = navigator.targets(p)                    # center / goal / detour
    cells   = compute_cells(p, r_s, workspace)        # if the controller uses cells
    p_next  = controller.step(p, targets, cells)      # every robot from the same snapshot
    check separation and workspace of p_next          # counted, never hidden
    navigator.update(p, p_next)                       # phases, stalls, detours

The run ends when every robot is within ``goal_tolerance`` of its goal or
after ``max_steps`` steps.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .cells import Cells, compute_cells, open_plane_bounds
from .controllers import Controller, StepInput, make_controller
from .geometry.kinetic import KineticDelaunay
from .geometry.neighbours import SMALL_N, default_backend
from .metrics import COLLISION_TOL, path_lengths, separation, workspace_violations
from .navigation import DeadlockOptions, Navigator
from .scenarios.model import Scenario
from .smoothness import smoothness
from .threads import PARALLEL_MIN_N, use_threads
from .workspace import workspace_of

__all__ = ["simulate", "SimulationResult", "STATUSES", "KINETIC_MIN_N"]

#: Final per-robot statuses.
STATUSES = ("reached", "deadlock", "timeout")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Everything a run produced.

    Attributes
    ----------
    scenario : Scenario
    controller : str
        Controller name.
    positions : (T+1, N, 2) float array, m
        Positions at every step, from the starts.
    status : (N,) array of str
        ``reached``, ``deadlock`` or ``timeout`` per robot.
    metrics : dict
        See :mod:`bvcnav.metrics` for the definitions.
    targets : (T, N, 2) float array, m
        The target point each robot aimed at in each step.
    flagged_counts : (T,) int array
        Robots flagged stuck or without progress after each step.
    step_times : (T,) float array, s
        Wall time of each step.
    cells : list of Cells or None
        Cells of every step (``record_cells=True``), ``cells[t]`` for ``positions[t]``.
    """

    scenario: Scenario
    controller: str
    positions: np.ndarray
    status: np.ndarray
    metrics: dict
    targets: np.ndarray
    flagged_counts: np.ndarray
    step_times: np.ndarray
    cells: list[Cells] | None = None
    options: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of steps run, T."""
        return len(self.positions) - 1

    @property
    def times(self) -> np.ndarray:
        """(T+1,) time of each recorded configuration, s."""
        return np.arange(len(self.positions)) * self.scenario.dt


@functools.cache
def _warm_up() -> None:
    """Load (or compile) the numba kernels once per process, outside the step timing."""
    from .controllers.geometric import geometric_step

    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    geometric_step(compute_cells(p, 0.1), p, p[::-1], 0.1)
    from .workspace import Workspace

    box = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
    Workspace.build([box], [box * 0.1 + 1.5], 0.1).base_polygons(p)


#: From this many robots on, ``neighbours="auto"`` repairs last step's
#: triangulation (kinetic) instead of triangulating afresh, when the ``fast``
#: extra (Triangle) is installed.
KINETIC_MIN_N = 1000


def _kinetic_delaunay(neighbours: str, n: int):
    """A KineticDelaunay for this run, or None when the static path is used."""
    choices = ("auto", "kinetic", "triangle", "qhull", "all_pairs")
    if neighbours not in choices:
        raise ValueError(f"neighbours: expected one of {', '.join(choices)}, got {neighbours!r}")
    if neighbours == "kinetic" and default_backend() != "triangle":
        raise ValueError("neighbours: 'kinetic' needs the optional extra: pip install bvcnav[fast]")
    auto = neighbours == "auto" and default_backend() == "triangle" and n >= KINETIC_MIN_N
    if not (neighbours == "kinetic" or auto) or n <= SMALL_N:
        return None
    _warm_up_kinetic()
    return KineticDelaunay()


def _jittered_grid(side: int) -> np.ndarray:
    """(side^2, 2) points of a unit grid, jittered: a generic input for warming up kernels."""
    grid = np.stack(np.meshgrid(np.arange(float(side)), np.arange(float(side))), -1).reshape(-1, 2)
    return grid + np.random.default_rng(0).uniform(-0.1, 0.1, grid.shape)


@functools.cache
def _warm_up_threads() -> None:
    """Load (or compile) the multi-threaded kernels once, for runs of >= PARALLEL_MIN_N robots."""
    from .controllers.geometric import geometric_step

    grid = _jittered_grid(int(np.ceil(np.sqrt(PARALLEL_MIN_N))))
    kd = KineticDelaunay() if default_backend() == "triangle" else None
    for shift in (0.0, 0.01):
        p = grid + shift
        graph = kd.neighbours(p, p.min(axis=0), p.max(axis=0), 0.1) if kd else None
        geometric_step(compute_cells(p, 0.1, neighbour_graph=graph), p, p[::-1], 0.1)


@functools.cache
def _warm_up_kinetic() -> None:
    """Load (or compile) the kinetic Delaunay kernels once, outside the step timing."""
    grid = _jittered_grid(8)
    kd = KineticDelaunay()
    for shift in (0.0, 0.01):
        kd.neighbours(grid + shift, grid.min(axis=0), grid.max(axis=0), 0.1)


def _deadlock_options(deadlock) -> DeadlockOptions:
    if deadlock is None:
        return DeadlockOptions()
    if isinstance(deadlock, DeadlockOptions):
        return deadlock
    if isinstance(deadlock, dict):
        valid = DeadlockOptions.__dataclass_fields__
        for key in deadlock:
            if key not in valid:
                raise ValueError(f"deadlock: unknown option {key!r} (valid options: {', '.join(valid)})")
        return DeadlockOptions(**deadlock)
    raise ValueError(f"deadlock: expected DeadlockOptions or dict, got {type(deadlock).__name__}")


def simulate(
    scenario: Scenario,
    controller: str | Controller = "geometric",
    *,
    max_steps: int | None = None,
    record_cells: bool = False,
    deadlock: DeadlockOptions | dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    neighbours: str = "auto",
    **options,
) -> SimulationResult:
    """Run ``scenario`` with a controller.

    Parameters
    ----------
    scenario : Scenario
    controller : str or Controller
        A registered name (see :func:`bvcnav.controllers.available_controllers`)
        or a controller instance.
    max_steps : int, optional
        Overrides ``scenario.max_steps``.
    record_cells : bool
        Keep the cells of every step in the result (for pictures).
    deadlock : DeadlockOptions or dict, optional
        Deadlock detection / right-hand rule settings.
    progress : callable(step, max_steps), optional
        Called after every step (progress bars).
    neighbours : {"auto", "kinetic", "triangle", "qhull", "all_pairs"}
        How each step finds the Voronoi neighbours. ``kinetic`` repairs the
        last step's triangulation with exact edge flips
        (:class:`bvcnav.geometry.kinetic.KineticDelaunay`, needs the ``fast``
        extra); the backend names triangulate afresh every step
        (:func:`bvcnav.geometry.voronoi_neighbours`); ``auto`` is ``kinetic``
        from :data:`KINETIC_MIN_N` robots on when the ``fast`` extra is
        installed, else a fresh triangulation. All give the same cells, up to
        rounding.
    **options
        Controller options (an unknown option raises ``ValueError``).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> from bvcnav import scenarios, simulate
    >>> result = simulate(scenarios.intersection())
    >>> bool(result.metrics["success"]), result.metrics["min_distance"] >= 0.4
    (True, True)
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    ctrl = make_controller(controller, **options) if isinstance(controller, str) else controller
    nav_options = _deadlock_options(deadlock)
    limit = scenario.max_steps if max_steps is None else int(max_steps)
    if limit < 0:
        raise ValueError(f"max_steps: expected an integer >= 0, got {max_steps}")
    _warm_up()
    ctrl.reset(scenario)
    nav = Navigator(scenario, nav_options)
    rs = scenario.safety_radius
    threshold = 2 * rs - COLLISION_TOL
    # Regions / obstacles / erosion (issue 6): per-robot base polygons, a router
    # for the nominal targets, and violations checked on the whole disc.
    router = nav.router  # set by the navigator when the scenario has regions / obstacles
    ws = router.ws if router is not None else workspace_of(scenario)

    kinetic = _kinetic_delaunay(neighbours, scenario.n_robots)
    if use_threads(scenario.n_robots):
        _warm_up_threads()

    def graph(p, region):
        """Kinetic Delaunay neighbours for cells clipped to ``region`` (or None: static)."""
        if kinetic is None:
            return None
        return kinetic.neighbours(p, region.min(axis=0), region.max(axis=0), rs)

    def cells_of(p, targets):
        if ws is not None:
            base = ws.base_polygons(p, None if router is None else router.region)
            return compute_cells(p, rs, base_polygons=base, neighbour_graph=graph(p, base[0]))
        static = "auto" if neighbours == "kinetic" else neighbours
        if scenario.workspace is not None:
            return compute_cells(
                p, rs, scenario.workspace, neighbours=static, neighbour_graph=graph(p, scenario.workspace)
            )
        bounds = open_plane_bounds(p, targets)
        return compute_cells(p, rs, bounds=bounds, neighbours=static, neighbour_graph=graph(p, bounds))

    def count_violations(p):
        return workspace_violations(p, scenario.workspace) if ws is None else ws.count_violations(p)

    p = np.array(scenario.starts, dtype=float)
    traj = [p]
    targets_log, flagged_log, times = [], [], []
    cells_log: list[Cells] | None = [] if record_cells else None
    # Separation of each configuration is measured once, at the start of the step
    # that moves it on: from the cells' neighbour graph when cells are computed
    # (exact, O(N)), else with a k-d tree; the final configuration after the loop.
    min_dist, collisions = np.inf, 0
    violations = count_violations(p)
    failures = projections = 0

    for step in range(limit):
        if nav.reached(p).all():
            break
        t0 = time.perf_counter()
        targets = nav.targets(p)
        cells = None
        if ctrl.uses_cells or record_cells:
            cells = cells_of(p, targets)
            d, c = separation(p, threshold, cells.neighbour_ptr, cells.neighbour_idx)
        else:
            d, c = separation(p, threshold)
        min_dist, collisions = min(min_dist, d), collisions + c
        out = ctrl.step(StepInput(p, targets, cells if ctrl.uses_cells else None, step))
        p_next = np.asarray(out.positions, dtype=float)
        nav.update(p, p_next)  # also advances the router's waypoints and regions
        times.append(time.perf_counter() - t0)

        violations += count_violations(p_next)
        failures += out.solver_failures
        projections += out.projections
        targets_log.append(targets)
        flagged_log.append(int(nav.flagged.sum()))
        if cells_log is not None:
            cells_log.append(cells)
        traj.append(p_next)
        p = p_next
        if progress is not None:
            progress(step + 1, limit)

    d, c = separation(p, threshold)
    min_dist, collisions = min(min_dist, d), collisions + c
    positions = np.stack(traj)
    reached = nav.reached(p)
    status = nav.final_status(p)
    if cells_log is not None:
        cells_log.append(cells_of(p, nav.targets(p)))
    steps = len(positions) - 1
    lengths = path_lengths(positions)
    straight = float(np.linalg.norm(scenario.goals - scenario.starts, axis=1).sum())
    success = bool(reached.all())
    metrics = {
        "n_robots": scenario.n_robots,
        "success": success,
        "reached": int(reached.sum()),
        "deadlocked": int((status == "deadlock").sum()),
        "timed_out": int((status == "timeout").sum()),
        "steps": steps,
        "makespan_s": steps * scenario.dt if success else None,
        "min_distance": float(min_dist),
        "collisions": int(collisions),
        "workspace_violations": int(violations),
        "path_length_total": float(lengths.sum()),
        "path_length_ratio": float(lengths.sum() / straight) if straight > 0 else 1.0,
        "mean_step_ms": float(np.mean(times) * 1e3) if times else 0.0,
        **smoothness(positions, scenario.dt),
        **nav.metrics(),
        "solver_failures": int(failures),
        "projections": int(projections),
    }
    empty = np.empty((0, scenario.n_robots, 2))
    return SimulationResult(
        scenario=scenario,
        controller=ctrl.name or type(ctrl).__name__,
        positions=positions,
        status=status,
        metrics=metrics,
        targets=np.stack(targets_log) if targets_log else empty,
        flagged_counts=np.array(flagged_log, dtype=np.int64),
        step_times=np.array(times),
        cells=cells_log,
        options={"controller_options": dict(options), "deadlock": nav_options},
    )
