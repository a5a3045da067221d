"""The stepping :class:`Simulator` and ``simulate``, a loop over it.

One step, for all robots at once (the two-phase step of RVO2: every robot
decides from the same snapshot, then all move)::

    targets = navigator.targets(p)                    # center / route / goal / detour
    cells   = world.cells(p, targets, region)         # if the controller uses cells
    p_next  = controller.step(p, targets, cells)      # inside each robot's cell
    # (the geometric controller: cells and step in one pass, World.geometric_step)
    check separation and workspace of p             # counted, never hidden
    navigator.update(p, p_next)                       # phases, stalls, detours

:func:`simulate` runs steps until every robot is within ``goal_tolerance`` of
its goal or ``max_steps`` steps have run. Users with their own loop (a fleet
at 10 Hz, a learned policy, a ROS node) drive a :class:`Simulator` directly:
measured positions in, next positions out, goals changed and robots added or
removed between steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np

from .cells import Cells, compute_cells
from .controllers import Controller, StepInput, StepOutput, controller_for_kinematics, make_controller
from .controllers.geometric import FusedStep, GeometricController
from .geometry.kinetic import KineticDelaunay
from .geometry.neighbours import SMALL_N, default_backend
from .metrics import COLLISION_TOL, fleet_separation, run_metrics, separation
from .missions import Mission, mission_of
from .navigation import DeadlockOptions, Navigator
from .navigation.routing import NoRouteError
from .recording import Recording, record_every_arg, record_to_arg
from .scenarios.model import Scenario
from .sensing import SensingModel
from .threads import PARALLEL_MIN_N, use_threads
from .tolerances import INSIDE_TOL
from .uncertain_cells import SensedCells
from .world import World

__all__ = ["simulate", "Simulator", "SimulationResult", "STATUSES", "KINETIC_MIN_N"]

#: Final per-robot statuses.
STATUSES = ("reached", "deadlock", "timeout", "removed")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Everything a run produced.

    Attributes
    ----------
    scenario : Scenario
    controller : str
        Controller name.
    positions : (M, N, 2) float array, m
        Positions at the recorded steps (:attr:`recorded_steps`; every step,
        M = T+1, by default), from the starts. A read-only memmap for runs
        streamed to disk (``record_to``).
    status : (N,) array of str
        ``reached``, ``deadlock`` or ``timeout`` per robot.
    metrics : dict
        See :mod:`bvcnav.metrics` for the definitions.
    targets : (M-1, N, 2) float array, m
        The target point each robot aimed at in each recorded step but the last.
    flagged_counts : (T,) int array
        Robots flagged stuck or without progress after each step.
    step_times : (T,) float array, s
        Wall time of each step.
    cells : list of Cells or None
        Cells of every recorded step (``record_cells=True``), ``cells[k]`` for ``positions[k]``.
    options : dict
        ``controller_options`` and ``deadlock`` settings of the run.
    regions : (M, N) int array or None
        Region each robot's cell was clipped from at each configuration
        (worlds with regions or obstacles; -1 where a robot was absent), so
        the cells of any step can be recomputed exactly
        (:meth:`bvcnav.world.World.cells`).
    goal_history : (K, 4) float array or None
        ``[step, robot, x, y]`` each time a robot got a goal (step 0: its
        first, after an unlabelled assignment; later: missions, ``set_goals``,
        robots joining), in order; None when no goal ever changed.
    headings : (M, N) float array or None, rad
        Heading of every robot at every recorded configuration (controllers
        of robots with a heading, e.g. ``diffdrive``; NaN where a robot was absent).
    recorded_steps : (M,) int array or None
        Step index of each row of ``positions`` when not every step was kept
        (``record_every`` > 1): the multiples of K, the last step, and any
        step at which :meth:`Simulator.result` was taken. None: every step.
    held_by : (N,) array of str or None
        The navigation rule holding each robot on purpose at the end of the
        run (:data:`bvcnav.navigation.HOLD_RULES`; ``""``: none), e.g. why a
        ``timeout`` robot was not moving on. None where there is no
        navigation layer (3D swarms).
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
    regions: np.ndarray | None = None
    goal_history: np.ndarray | None = None
    headings: np.ndarray | None = None
    recorded_steps: np.ndarray | None = None
    held_by: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """Number of steps run, T."""
        if self.recorded_steps is not None:
            return int(self.recorded_steps[-1])
        return len(self.positions) - 1

    @property
    def step_indices(self) -> np.ndarray:
        """(M,) step index of each recorded configuration (``arange(T+1)`` when every step was kept)."""
        if self.recorded_steps is not None:
            return np.asarray(self.recorded_steps)
        return np.arange(len(self.positions))

    @property
    def times(self) -> np.ndarray:
        """(M,) time of each recorded configuration, s."""
        return self.step_indices * self.scenario.dt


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
KINETIC_MIN_N = SMALL_N + 1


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


#: Per-robot navigation state carried over when goals change or robots join or leave.
_NAV_ROBOT_STATE = (
    "goal_phase",
    "stall_count",
    "detour_left",
    "rotating",
    "detour_side",
    "attempts",
    "waypoint",
    "yield_left",
    "ever_stuck",
    "last_progress",
    "offset_angle",
    "_slowed_steps",
)
#: Run-wide navigation counters carried over likewise.
_NAV_COUNTERS = ("step", "deadlock_events", "yield_events", "vertex_detours")


def _points_arg(value, name: str, n: int | None = None) -> np.ndarray:
    """(n, 2) float64 copy of ``value``; ValueError naming ``name`` otherwise."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.array(arr, dtype=float).reshape(-1, 2) if arr.ndim == 1 and arr.size == 2 else np.array(arr, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or (n is not None and len(arr) != n):
        want = "(N, 2)" if n is None else f"({n}, 2)"
        raise ValueError(f"{name}: expected an array of shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: must be finite (got NaN or inf)")
    return arr


def _unlabelled_goals(scenario: Scenario) -> np.ndarray:
    """Goals permuted by CAPT (Turpin et al. 2014) within each group of an unlabelled scenario."""
    from .goals import assign_goals

    goals = np.array(scenario.goals, dtype=float)
    group = np.zeros(scenario.n_robots, dtype=np.int64) if scenario.group is None else np.asarray(scenario.group)
    for g in np.unique(group[group >= 0]):
        rows = np.flatnonzero(group == g)
        goals[rows] = goals[rows][assign_goals(scenario.starts[rows], goals[rows])]
    return goals


def _unchecked_scenario(base: Scenario, starts: np.ndarray, goals: np.ndarray, fleet: dict | None = None) -> Scenario:
    """``base`` with other starts and goals, without re-validating them.

    For the result of a fleet that changed during a run: it lists every robot
    that took part, and robots that never coexisted may share a goal.
    """
    sc = object.__new__(Scenario)
    for f in fields(Scenario):
        object.__setattr__(sc, f.name, getattr(base, f.name))
    for name, value in (("starts", starts), ("goals", goals), *(fleet or {}).items()):
        value = np.array(value, dtype=float)
        value.setflags(write=False)
        object.__setattr__(sc, name, value)
    return sc


class Simulator:
    """A stepping simulator: one BVC step of every robot per :meth:`step`.

    In the style of RVO2's simulator facade: build it from a scenario and a
    controller, then call :meth:`step` in your own loop. Every step computes
    the buffered Voronoi cells of the current positions (:class:`World`),
    lets the navigation layer pick targets (center region, routes, deadlock
    detours), and moves every robot to a point of its own cell chosen by the
    controller, so robots that start ``>= 2 r_s`` apart stay so (Zhou et al.
    2017, Theorem 1).

    Parameters
    ----------
    scenario : Scenario
    controller : str or Controller
        A registered name (:func:`bvcnav.available_controllers`) or an instance.
    deadlock : DeadlockOptions or dict, optional
        Deadlock detection / resolution settings. By default controllers
        without cells (the bare baselines) run without the predictive flow
        rules (``right_offset``, ``via_offset``), so they are compared as
        published.
    neighbours : {"auto", "kinetic", "triangle", "qhull", "all_pairs"}
        How each step finds the Voronoi neighbours (see :func:`simulate`).
    record_cells : bool
        Keep the cells of every recorded step for :meth:`result` (pictures).
    record_every : int
        Keep every K-th configuration (and the first and the last) for
        :meth:`result`; metrics are still measured at every step.
    record_to : str or Path, optional
        Stream the recorded configurations and targets into this directory
        (created) as they are made instead of keeping them in memory;
        :meth:`result` then returns read-only memmaps of the files
        (:mod:`bvcnav.recording`). Cells (``record_cells``) stay in memory.
    mission : Mission, optional
        Changes goals after every step (:mod:`bvcnav.missions`); default the
        scenario's own (waypoints, lifelong tasks, unlabelled goal swaps).
        Unlabelled scenarios get their CAPT assignment here.
    sensing : SensingModel, optional
        Noisy, range-limited, delayed sensing; default ``scenario.sensing``.
        Each robot's cell is then built from its own estimates
        (:mod:`bvcnav.uncertain_cells`); true positions are recorded and checked.
    **options
        Controller options (an unknown option raises ``ValueError``).

    Attributes
    ----------
    scenario : Scenario
        The scenario as built (starts of the initial robots).
    world : World
        The free space; the only place that decides base polygons.
    controller : Controller
    step_count : int
        Steps run so far.

    Examples
    --------
    >>> import bvcnav
    >>> sim = bvcnav.Simulator(bvcnav.scenarios.intersection())
    >>> while not sim.done and sim.step_count < 200:
    ...     _ = sim.step()
    >>> sim.done, bool(sim.result().metrics["min_distance"] >= 0.4)
    (True, True)
    """

    def __init__(
        self,
        scenario: Scenario,
        controller: str | Controller = "geometric",
        *,
        deadlock: DeadlockOptions | dict | None = None,
        neighbours: str = "auto",
        record_cells: bool = False,
        record_every: int = 1,
        record_to=None,
        mission: Mission | None = None,
        sensing: SensingModel | None = None,
        **options,
    ):
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
        controller = controller_for_kinematics(controller, scenario)
        self.controller = make_controller(controller, **options) if isinstance(controller, str) else controller
        self._controller_options = dict(options)
        self._deadlock = _deadlock_options(deadlock)
        if deadlock is None and not self.controller.uses_cells:
            # baselines without cells (orca, cbf, apf, straight) run as published: bvcnav's
            # predictive flow rules steer BVC robots only (deadlock resolution stays on)
            self._deadlock = dataclasses.replace(
                self._deadlock,
                right_offset=False,
                via_offset=False,
                packing=False,
                passage_rule=False,
                make_way=False,
                corridor_lanes=False,
            )
        _kinetic_delaunay(neighbours, 0)  # validate the choice before any work
        self._neighbours = neighbours
        self._record_cells = bool(record_cells)
        self._record_every = record_every_arg(record_every)
        record_dir = record_to_arg(record_to)
        _warm_up()
        self.scenario = scenario
        self.world = World(scenario)
        sensing = scenario.sensing if sensing is None else sensing
        self._sensing = None if sensing is None else SensedCells(sensing, scenario)
        self.mission = mission_of(scenario, self.world) if mission is None else mission
        self._threshold = 2 * scenario.safety_radius - COLLISION_TOL
        self._current = scenario  # the scenario of the robots present now (starts: where they joined)
        self._p = np.array(scenario.starts, dtype=float)
        self._ids = np.arange(scenario.n_robots)
        self._next_id = scenario.n_robots
        # (ids, 2) first position and last goal of every robot that took part, row = id (arrays, not
        # per-robot objects: a million robots' rows as Python objects cost 0.5 GB)
        self._start_of = self._p.copy()
        self._goal_of = np.array(scenario.goals, dtype=float)
        # per-id radius, speed and weight of every robot that took part (mixed fleets)
        self._fleet_of = {
            a: np.array(getattr(scenario, f"robot_{a}"), dtype=float) for a in ("radii", "speeds", "weights")
        }
        self._min_norm = np.inf
        self._left: dict[int, str] = {}  # id -> status when it was removed
        self._recovering = False  # a robot was outside its cell last step: limit steps to max_speed * dt
        if scenario.assignment == "unlabelled":
            self._current = scenario.replace(goals=_unlabelled_goals(scenario))
            self._goal_of = np.array(self._current.goals, dtype=float)
        self._nav = Navigator(self._current, self._deadlock, world=self.world)
        #: [step, robot id, x, y] of every goal a robot was given
        self._goal_events: list[np.ndarray] = [
            np.column_stack([np.zeros(len(self._ids)), self._ids, np.asarray(self._current.goals, dtype=float)])
        ]
        self.controller.reset(scenario)
        if scenario.kinematics == "diff_drive" and self.controller.headings is None:
            raise ValueError(
                f'controller: {self.controller.name!r} moves holonomic robots; kinematics = "diff_drive" '
                "needs a controller that keeps headings (diffdrive)"
            )
        self._kinetic = _kinetic_delaunay(neighbours, scenario.n_robots)
        if use_threads(scenario.n_robots):
            _warm_up_threads()
        self.step_count = 0
        h0 = self.controller.headings
        # the recorded configurations: every K-th, in memory or streamed (bvcnav.recording)
        self._rec = Recording(
            self._record_every,
            record_dir,
            scenario.dt,
            headings=h0 is not None,
            regions=self._nav.router is not None,
            cells=self._record_cells,
            sensing=self._sensing,
            scenario_of=lambda: self._current,
        )
        self._rec.start(self._p, self._ids, None if h0 is None else np.array(h0, dtype=float), self._regions_now())
        self._flagged_log: list[int] = []
        self._times: list[float] = []
        self._cells: Cells | None = None  # cells of the current positions and targets (cache)
        self._min_dist, self._collisions = np.inf, 0
        self._last_violations = self.world.violations(self._p)
        self._violations = self._last_violations
        self._failures = self._projections = 0

    # ------------------------------------------------------------ state

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) current positions, m (a read-only view)."""
        v = self._p.view()
        v.setflags(write=False)
        return v

    @property
    def goals(self) -> np.ndarray:
        """(N, 2) current goals, m."""
        return self._current.goals

    @property
    def ids(self) -> np.ndarray:
        """(N,) id of each current robot: its column in :meth:`result` (0.. in order of joining)."""
        return self._ids.copy()

    @property
    def n_robots(self) -> int:
        """Robots present now."""
        return len(self._p)

    @property
    def targets(self) -> np.ndarray:
        """(N, 2) the point each robot aims at in the next step, m."""
        return self._nav.targets(self._p)

    @property
    def cells(self) -> Cells:
        """Buffered Voronoi cells of the current positions (the ones the next step uses)."""
        if self._cells is None:
            targets = self.targets
            self._cells = self._compute_cells(self._p, targets, self._cell_regions(self._p, targets))
        return self._cells

    @property
    def reached(self) -> np.ndarray:
        """(N,) bool, robots within ``goal_tolerance`` of their goals."""
        return self._nav.reached(self._p)

    @property
    def status(self) -> np.ndarray:
        """(N,) str: ``reached``, ``stuck`` (flagged by deadlock detection) or ``moving``."""
        return np.where(self.reached, "reached", np.where(self._nav.flagged, "stuck", "moving")).astype("<U8")

    @property
    def holds(self) -> np.ndarray:
        """(N,) str: the navigation rule holding each robot on purpose now, ``""`` when none.

        One of :data:`bvcnav.navigation.HOLD_RULES`: ``passage``, ``packing``, ``order``, ``junction``,
        ``make_way``, ``detour``, ``yield`` (:meth:`bvcnav.navigation.Navigator.holds`). A robot
        ``moving`` in :attr:`status` that stands still with a rule here waits on purpose.
        """
        return self._nav.holds(self._p)

    @property
    def done(self) -> bool:
        """Whether the run is over: every robot at its goal, or the mission says so."""
        if self.mission is not None:
            return self.mission.done(self)
        return bool(self.reached.all())

    @property
    def step_limit(self) -> int:
        """Steps :meth:`run` takes at most by default: ``max_steps``, or the lifelong time budget."""
        life = self.scenario.lifelong
        if life is not None:
            return math.ceil(life.duration_s / self.scenario.dt - 1e-9)
        return self.scenario.max_steps

    # ------------------------------------------------------------ stepping

    def _regions_now(self) -> np.ndarray | None:
        """(N,) int32 router region of each robot now (worlds with regions), else None."""
        router = self._nav.router
        return None if router is None else router.region.astype(np.int32)

    def _graph(self, p: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        return self._kinetic.neighbours(p, lo, hi, self._current.max_radius)

    def _separation(self, p: np.ndarray, cells: Cells | FusedStep | None) -> None:
        """Fold the separation of configuration ``p`` into the run's minimum distances and collisions."""
        ptr, idx = (None, None) if cells is None else (cells.neighbour_ptr, cells.neighbour_idx)
        shortest = cells.min_distance if isinstance(cells, FusedStep) else -np.inf
        if self._current.radii is None:
            if shortest >= self._threshold:  # measured in the fused pass: no pair is closer, none collides
                d, c = shortest, 0
            else:  # (pairs closer than the threshold are counted over all pairs)
                d, c = separation(p, self._threshold, ptr, idx)
            rs = self.scenario.safety_radius
            lam = d / (2 * rs) if rs > 0 else np.inf
        else:
            d, lam, c = fleet_separation(p, self._current.radii, COLLISION_TOL, ptr, idx)
        self._min_dist, self._min_norm = min(self._min_dist, d), min(self._min_norm, lam)
        self._collisions += c

    def _cell_regions(self, p: np.ndarray, targets: np.ndarray) -> np.ndarray | None:
        """(N,) base region of each robot's cell this step (worlds with routes), else None.

        The router's leg region, or for a robot whose target left it (a parking
        slot, a detour point) a region holding both it and its target
        (:meth:`bvcnav.workspace.Workspace.regions_towards`).
        """
        router = self._nav.router
        if router is None:
            return None
        model = self.world.model
        if model is None or model.n_regions < 2:
            return router.region
        return model.regions_towards(p, targets, router.region)

    def _compute_cells(self, p: np.ndarray, targets: np.ndarray, region: np.ndarray | None) -> Cells:
        """Cells of ``p`` aiming at ``targets``, each from base region ``region`` (:meth:`_cell_regions`)."""
        if self._sensing is not None:  # each robot's cell from its own estimates (bvcnav.uncertain_cells)
            base = self.world.base(p, targets, region)
            return self._sensing.cells(self._current, p, base, self._neighbours)
        return self.world.cells(
            p,
            targets,
            region=region,
            neighbours=self._neighbours,
            graph=None if self._kinetic is None else self._graph,
        )

    def _fused_step(self, p: np.ndarray, targets: np.ndarray, region: np.ndarray | None) -> FusedStep | None:
        """The geometric controller's step with its cells clipped in the same pass, or None.

        Only for the plain geometric controller (Zhou's rule) on true positions
        with cells that are not recorded: its next positions are bit for bit
        those of the two-pass path (cells, then the controller), and
        :attr:`cells` still computes the cells on demand.
        """
        ctrl = self.controller
        if not isinstance(ctrl, GeometricController) or not ctrl.fuses_cells:
            return None
        if self._sensing is not None or self._record_cells:
            return None
        # the two-pass path's aim, targets + (seen - p) with seen = p: + 0.0 (bit for bit, -0.0 included)
        aim = targets + 0.0
        return self.world.geometric_step(
            p,
            aim,
            ctrl.max_step_of(len(p)),
            region=region,
            neighbours=self._neighbours,
            graph=None if self._kinetic is None else self._graph,
        )

    def step(self, positions=None) -> np.ndarray:
        """Move every robot one step inside its buffered Voronoi cell.

        Parameters
        ----------
        positions : (N, 2) array_like, m, optional
            Measured positions to step from (replacing the simulated ones,
            also in the recorded trajectory); default: where the last step
            left the robots. They should be ``>= 2 r_s`` apart and in the
            free space. If they are not (a :class:`RuntimeWarning` says so),
            the cells need not contain the robots: a robot outside its cell
            moves towards it at most ``max_speed * dt`` (no faster than its
            speed allows), a robot whose cell is empty stays put, and the
            pairwise guarantee holds again once every robot is inside its cell.

        Returns
        -------
        (N, 2) array, m
            The next positions (read-only view of :attr:`positions`).
        """
        if positions is not None:
            p = _points_arg(positions, "positions", self.n_robots)
            self._p = p
            self._rec.measure_tail(self._ids, p)
            self._cells = None
            v = self.world.violations(p)
            self._violations += v - self._last_violations
            self._last_violations = v
            self._warn_unsafe(p, v)
        p = self._p
        ctrl = self.controller
        t0 = time.perf_counter()
        targets = self._nav.targets(p)
        cells = None
        region = self._cell_regions(p, targets)
        fused = self._fused_step(p, targets, region) if self._cells is None else None
        if fused is None and (ctrl.uses_cells or self._record_cells):
            cells = self._cells if self._cells is not None else self._compute_cells(p, targets, region)
        self._separation(p, cells if fused is None else fused)
        if fused is not None:
            out = StepOutput(fused.positions, projections=fused.projections)
            # the two-pass path's p_next, out + (p - seen) with seen = p: + 0.0 (bit for bit, -0.0 included)
            p_next = fused.positions + 0.0
        else:
            # controllers without cells (baselines) decide from the sensed positions; their step is a displacement
            seen = p if self._sensing is None or ctrl.uses_cells else self._sensing.snapshot(p)
            aim = targets + (seen - p)  # navigation stays on the true positions
            inp = StepInput(seen, aim, cells if ctrl.uses_cells else None, self.step_count, self.world, region)
            out = ctrl.step(inp)
            p_next = np.array(out.positions, dtype=float) + (p - seen)
        if positions is not None or self._recovering:  # robots outside their cells recover at their speed
            self._recovering = _limit_steps(p, p_next, self._current.robot_speeds * self.scenario.dt)
        self._nav.update(p, p_next)  # also advances the router's waypoints and regions
        self._times.append(time.perf_counter() - t0)

        self._last_violations = self.world.violations(p_next)
        self._violations += self._last_violations
        self._failures += out.solver_failures
        self._projections += out.projections
        self._flagged_log.append(self._nav.n_flagged)
        self._rec.log_step(targets, self._ids, cells)
        h = None
        if self._rec.headings is not None:
            h = np.array(out.headings if out.headings is not None else ctrl.headings, dtype=float)
        self._rec.push(p_next, self._ids, self._next_id, h, self._regions_now())
        self._p = p_next
        self._cells = None
        self.step_count += 1
        if self.mission is not None:
            self.mission.update(self)
        return self.positions

    def _warn_unsafe(self, p: np.ndarray, violations: int) -> None:
        """Warn once per call site when measured positions ``p`` overlap or leave the free space."""
        if self._current.radii is None:
            d, close = separation(p, self._threshold)
        else:
            d, _, close = fleet_separation(p, self._current.radii, COLLISION_TOL)
        if close or violations:
            warnings.warn(
                f"positions: {close} pair(s) closer than r_i + r_j (smallest distance {d:.4g} m) and "
                f"{violations} robot(s) outside the workspace: the cells need not contain them this step",
                RuntimeWarning,
                stacklevel=3,
            )

    def run(self, max_steps: int | None = None, progress: Callable[[int, int], None] | None = None) -> SimulationResult:
        """Step until every robot is home or ``max_steps`` more steps ran; then :meth:`result`.

        Parameters
        ----------
        max_steps : int, optional
            Default ``scenario.max_steps``.
        progress : callable(step, max_steps), optional
            Called after every step.
        """
        limit = self.step_limit if max_steps is None else int(max_steps)
        if limit < 0:
            raise ValueError(f"max_steps: expected an integer >= 0, got {max_steps}")
        for k in range(limit):
            if self.done:
                break
            self.step()
            if progress is not None:
                progress(k + 1, limit)
        return self.result()

    # ------------------------------------------------------------ fleet changes

    def set_goals(self, goals, robots=None) -> None:
        """Give robots new goals (they restart navigation from where they are).

        The other robots keep their navigation state, and the controller keeps
        its state (warm starts) for everyone.

        Parameters
        ----------
        goals : (K, 2) array_like, m
            New goals, ``>= 2 r_s`` apart from every other current goal.
        robots : (K,) int array_like, optional
            Rows (current indices) of the robots; default all (K = N).
        """
        rows = np.arange(self.n_robots) if robots is None else self._rows(robots, "robots")
        g = _points_arg(goals, "goals", len(rows))
        new_goals = np.array(self._current.goals, dtype=float)
        new_goals[rows] = g
        self._check_goals(new_goals, rows)
        current = _unchecked_scenario(self._current, self._current.starts, new_goals)
        try:
            self._nav.retarget(rows, current, self._p)
        except NoRouteError as exc:
            i = int(rows[exc.robot])
            raise ValueError(
                f"goals: robot {i}'s goal {new_goals[i].tolist()} is not reachable from where it is"
            ) from None
        self._current = current
        self._cells = None
        self._goal_of[self._ids[rows]] = new_goals[rows]
        self._log_goals(rows, new_goals[rows])

    def _check_goals(self, goals: np.ndarray, rows: np.ndarray) -> None:
        """New goals ``goals[rows]`` keep ``r_i + r_j`` from every other goal and lie in the free space."""
        from scipy.spatial import cKDTree

        radii = np.asarray(self._current.robot_radii, dtype=float)
        reach = float(radii[rows].max() + radii.max())
        tree = cKDTree(goals)
        for k, near in zip(rows, tree.query_ball_point(goals[rows], reach)):
            for j in near:
                if j != k and np.linalg.norm(goals[k] - goals[j]) < radii[k] + radii[j] - INSIDE_TOL:
                    raise ValueError(
                        f"goals: robot {int(k)}'s goal {goals[k].tolist()} is closer than r_i + r_j = "
                        f"{radii[k] + radii[j]:g} m to robot {int(j)}'s goal"
                    )
        outside = self.world.outside(goals[rows])
        if outside.any():
            k = int(rows[np.flatnonzero(outside)[0]])
            raise ValueError(f"goals: robot {k}'s goal {goals[k].tolist()} is outside the free space of the workspace")

    def add_robots(self, starts, goals, *, radii=None, speeds=None, weights=None) -> np.ndarray:
        """Add robots at ``starts`` (``>= r_i + r_j`` from everyone) heading to ``goals``.

        Parameters
        ----------
        starts, goals : (K, 2) array_like, m
        radii, speeds, weights : (K,) array_like, optional
            The new robots' radius (m), top speed (m/s) and weight; default
            the scenario's ``safety_radius``, ``max_speed`` and 1.

        Returns
        -------
        (K,) int array, the new robots' ids (appended as the last rows).
        """
        s = _points_arg(starts, "starts")
        g = _points_arg(goals, "goals", len(s))
        n = self.n_robots
        new_ids = np.arange(self._next_id, self._next_id + len(s))
        p = np.vstack([self._p, s])
        carry = np.concatenate([np.arange(n), np.full(len(s), -1)])
        extra = {"radii": radii, "speeds": speeds, "weights": weights}
        self._rebuild(p, np.vstack([self._current.goals, g]), carry, carry < 0, extra)
        for a in extra:
            self._fleet_of[a] = np.concatenate([self._fleet_of[a], getattr(self._current, f"robot_{a}")[n:]])
        self._next_id += len(s)
        self._ids = np.concatenate([self._ids, new_ids])
        tail: dict = {"positions": p, "ids": self._ids}  # they are there from this time on
        if self._rec.headings is not None and self.controller.headings is not None:
            tail["headings"] = np.array(self.controller.headings, dtype=float)
        if self._rec.regions is not None:
            tail["regions"] = self._regions_now()
        self._rec.set_tail(**tail)
        v = self.world.violations(p)
        self._violations += v - self._last_violations
        self._last_violations = v
        self._start_of = np.concatenate([self._start_of, s])  # rows new_ids
        self._goal_of = np.concatenate([self._goal_of, g])
        self._log_goals(np.arange(n, n + len(s)), g)
        return new_ids

    def remove_robots(self, robots) -> None:
        """Remove robots from the run; their trajectories end here.

        Parameters
        ----------
        robots : (K,) int array_like
            Current rows of the robots. Rows shift after a removal (the
            robots after a removed one move up): to name robots across
            changes use their ids, ``np.flatnonzero(np.isin(sim.ids, ids))``.

        A removed robot keeps the status ``reached`` if it had arrived, else
        it ends ``removed``: it does not count against ``success``.
        """
        rows = self._rows(robots, "robots")
        keep = np.setdiff1d(np.arange(self.n_robots), rows)
        if len(keep) == 0:
            raise ValueError("robots: cannot remove every robot")
        final = self._final_status()
        for r in rows:
            self._left[int(self._ids[r])] = "reached" if final[r] == "reached" else "removed"
        self._rebuild(self._p[keep], self._current.goals[keep], keep, np.zeros(len(keep), dtype=bool))
        self._ids = self._ids[keep]  # the last recorded configuration still shows the removed robots
        self._last_violations = self.world.violations(self._p)

    def _fleet_rows(self, carry: np.ndarray, extra: dict) -> dict:
        """``radii`` / ``speeds`` / ``weights`` of the rebuilt fleet (rows ``carry``; -1 rows from ``extra``)."""
        out: dict[str, np.ndarray | None] = {}
        new = carry < 0
        defaults = {"radii": self.scenario.safety_radius, "speeds": self.scenario.max_speed, "weights": 1.0}
        for a, default in defaults.items():
            given = extra.get(a)
            if getattr(self._current, a) is None and given is None:
                out[a] = None
                continue
            col = np.empty(len(carry))
            col[~new] = getattr(self._current, f"robot_{a}")[carry[~new]]
            if given is None:
                col[new] = default
            else:
                g = np.asarray(given, dtype=float).reshape(-1)
                if len(g) != int(new.sum()):
                    raise ValueError(f"{a}: expected {int(new.sum())} values (one per new robot), got {len(g)}")
                col[new] = g
            out[a] = col
        return out

    def _log_goals(self, rows: np.ndarray, goals: np.ndarray) -> None:
        ids = self._ids[np.asarray(rows, dtype=np.int64)]
        self._goal_events.append(np.column_stack([np.full(len(ids), float(self.step_count)), ids, goals]))

    def _rows(self, robots, name: str) -> np.ndarray:
        """(K,) int64 row indices in the caller's order; distinct and in range."""
        rows = np.asarray(robots).reshape(-1)
        if rows.dtype.kind not in "iu":
            raise ValueError(f"{name}: expected integer row indices, got dtype {rows.dtype}")
        if len(rows) and (rows.min() < 0 or rows.max() >= self.n_robots):
            raise ValueError(f"{name}: indices must be in [0, {self.n_robots}), got {rows.min()}..{rows.max()}")
        if len(np.unique(rows)) != len(rows):
            raise ValueError(f"{name}: indices must be distinct, got {rows.tolist()}")
        return rows.astype(np.int64)

    def _rebuild(
        self, p: np.ndarray, goals: np.ndarray, carry: np.ndarray, fresh: np.ndarray, extra: dict | None = None
    ) -> None:
        """New navigator and controller state for the robots ``p`` with ``goals``.

        ``carry[k]`` is the old row of new row ``k`` (-1: a new robot);
        navigation state of carried robots is kept, except for ``fresh`` rows
        (new goals). Controllers are reset (warm starts are lost) when the set
        of robots changes; new goals alone keep them (controllers see targets
        every step). ``extra`` gives the new robots' ``radii`` / ``speeds`` /
        ``weights`` (None: defaults).
        """
        same_robots = len(carry) == self.n_robots and bool(np.all(carry == np.arange(len(carry))))
        changes: dict = {"starts": p, "goals": goals}
        if not same_robots:  # per-robot fields follow the robots
            changes.update(self._fleet_rows(carry, extra or {}))
            sc = self._current
            if sc.headings is not None:  # the controller carries the headings of robots that stay
                changes["headings"] = None
            if sc.group is not None:
                changes["group"] = np.where(carry >= 0, sc.group[np.maximum(carry, 0)], -1)
            if sc.waypoints is not None:
                changes["waypoints"] = tuple(sc.waypoints[c] if c >= 0 else np.zeros((0, 2)) for c in carry)
            loop = np.zeros(len(carry), dtype=bool) if sc.loop is None else np.asarray(sc.loop)
            changes["loop"] = np.where(carry >= 0, loop[np.maximum(carry, 0)], False)
            if self.mission is not None:
                self.mission.resize(carry)
        current = self._current.replace(**changes)  # validates separation and workspace
        if not same_robots:
            self.world = self.world.for_fleet(current)
        old = self._nav
        nav = Navigator(current, self._deadlock, world=self.world)
        keep = (carry >= 0) & ~fresh
        for name in _NAV_ROBOT_STATE:
            getattr(nav, name)[keep] = getattr(old, name)[carry[keep]]
        nav.ever_stuck[carry >= 0] |= old.ever_stuck[carry[carry >= 0]]
        for name in _NAV_COUNTERS:
            setattr(nav, name, getattr(old, name))
        nav.last_progress[~keep] = nav.step
        self._nav, self._current, self._p = nav, current, p
        if not same_robots:
            self.controller.reset(current)
            self._kinetic = _kinetic_delaunay(self._neighbours, len(p))
        self._cells = None

    # ------------------------------------------------------------ result

    def _final_status(self) -> np.ndarray:
        return self._nav.final_status(self._p)

    def result(self) -> SimulationResult:
        """The run so far as a :class:`SimulationResult` (metrics include the current configuration).

        With robots added or removed, ``positions`` has one column per robot
        that ever took part (its id, :attr:`ids`), NaN while it was absent,
        and ``scenario`` lists their first positions and last goals. With
        ``record_every`` > 1 the current step is kept from now on (so a
        result taken mid-run stays valid), and the metrics cover every step.
        """
        p = self._p
        if self._current.radii is None:
            d, c = separation(p, self._threshold)
            rs = self.scenario.safety_radius
            lam = d / (2 * rs) if rs > 0 else np.inf
        else:
            d, lam, c = fleet_separation(p, self._current.radii)
        min_dist, collisions = min(self._min_dist, d), self._collisions + c
        min_norm = min(self._min_norm, lam)
        sc = self.scenario
        status_now = self._final_status()
        rec = self._rec
        rec.pin()
        positions, targets, regions, result_sc, status = self._padded(status_now)
        held = self._nav.holds(p)
        if not self._uniform_fleet():  # robots left or joined: by id, "" for the absent
            padded = np.full(len(status), "", dtype="<U8")
            padded[self._ids] = held
            held = padded
        cells_log = None
        if rec.cells is not None:
            aim = self._nav.targets(p)  # (not ``targets``: the recorded ones go into the result below)
            cells_log = [*rec.cells, self._compute_cells(p, aim, self._cell_regions(p, aim))]
        motion = rec.motion_with_tail(self._next_id)
        online: dict = {}
        if motion is not None:  # thinned or streamed rows: motion measured at every step
            online = {"lengths": motion.lengths, "smoothness": motion.smoothness()}
        metrics = run_metrics(
            result_sc,
            positions,
            status,
            min_distance=min_dist,
            collisions=collisions,
            min_normalised_distance=min_norm,
            workspace_violations=self._violations,
            step_times=np.array(self._times),
            navigation=self._nav.metrics(),
            solver_failures=self._failures,
            projections=self._projections,
            steps=self.step_count,
            **online,
        )
        if self.mission is not None:
            metrics.update(self.mission.metrics(self))
        if self._sensing is not None:
            if motion is not None:
                metrics.update(motion.collision_rates())
            else:
                metrics.update(self._sensing.metrics(positions, self._current))
        kept = np.array(rec.steps, dtype=np.int64)
        every_step = len(kept) == self.step_count + 1
        return SimulationResult(
            scenario=result_sc if result_sc is not None else sc,
            controller=self.controller.name or type(self.controller).__name__,
            positions=positions,
            status=status,
            metrics=metrics,
            targets=targets,
            flagged_counts=np.array(self._flagged_log, dtype=np.int64),
            step_times=np.array(self._times),
            cells=cells_log,
            options={"controller_options": dict(self._controller_options), "deadlock": self._deadlock},
            regions=regions,
            goal_history=self._goal_history(),
            headings=self._padded_headings(),
            held_by=held,
            recorded_steps=None if every_step else kept,
        )

    @property
    def recorded_rows(self) -> int:
        """Configurations and targets held in memory by the recording (0 when streaming to disk)."""
        return self._rec.in_memory_rows()

    def _goal_history(self) -> np.ndarray | None:
        """(K, 4) ``[step, robot, x, y]`` of every goal given, or None if goals never changed."""
        if len(self._goal_events) == 1 and self._next_id == self.scenario.n_robots:
            return None
        return np.concatenate(self._goal_events)

    def _uniform_fleet(self) -> bool:
        """Whether every recorded row holds the initial robots, in order."""
        return self._rec.uniform and self._next_id == self.scenario.n_robots

    def _padded_headings(self) -> np.ndarray | None:
        """(M, N) headings over every robot that took part (NaN while absent), or None."""
        log = self._rec.headings
        if log is None:
            return None
        if self._uniform_fleet():
            return log.stacked()
        return log.padded(self._rec.ids, self._next_id, np.nan, "headings_padded.npy")

    def _padded(self, status_now: np.ndarray):
        """Trajectory, targets, scenario and status over every robot that took part."""
        rec = self._rec
        if self._uniform_fleet():
            positions = rec.positions.stacked()
            targets = rec.targets.stacked() if len(rec.targets) else np.empty((0, self.scenario.n_robots, 2))
            sc = self.scenario if self._current is self.scenario else self.scenario.replace(goals=self._current.goals)
            regions = None if rec.regions is None else rec.regions.stacked()
            return positions, targets, regions, sc, status_now
        m = self._next_id
        positions = rec.positions.padded(rec.ids, m, np.nan, "positions_padded.npy")
        targets = rec.targets.padded(rec.target_ids, m, np.nan, "targets_padded.npy")
        regions = None if rec.regions is None else rec.regions.padded(rec.ids, m, -1, "regions_padded.npy")
        status = np.empty(m, dtype="<U8")
        for i, s in self._left.items():
            status[i] = s
        status[self._ids] = status_now
        starts, goals = self._start_of[:m], self._goal_of[:m]
        fleet = {a: self._fleet_of[a] for a in ("radii", "speeds", "weights") if getattr(self._current, a) is not None}
        return positions, targets, regions, _unchecked_scenario(self.scenario, starts, goals, fleet), status


def _limit_steps(p: np.ndarray, p_next: np.ndarray, max_step: np.ndarray) -> bool:
    """Shorten, in place, every step ``p_next - p`` longer than its robot's ``max_step`` (m); whether any was."""
    step = p_next - p
    length = np.hypot(step[:, 0], step[:, 1])
    over = length > max_step * (1.0 + 1e-12)
    if not over.any():
        return False
    p_next[over] = p[over] + step[over] * (max_step[over] / length[over])[:, None]
    return True


def simulate(
    scenario: Scenario,
    controller: str | Controller = "geometric",
    *,
    max_steps: int | None = None,
    record_cells: bool = False,
    record_every: int = 1,
    record_to=None,
    deadlock: DeadlockOptions | dict | None = None,
    progress: Callable[[int, int], None] | None = None,
    neighbours: str = "auto",
    sensing: SensingModel | None = None,
    **options,
) -> SimulationResult:
    """Run ``scenario`` with a controller: a :class:`Simulator` stepped until done.

    Parameters
    ----------
    scenario : Scenario
    controller : str or Controller
        A registered name (see :func:`bvcnav.controllers.available_controllers`)
        or a controller instance.
    max_steps : int, optional
        Overrides ``scenario.max_steps`` (a lifelong scenario runs for its
        ``duration_s`` by default).
    record_cells : bool
        Keep the cells of every recorded step in the result (for pictures).
    record_every : int
        Keep every K-th configuration (always the first and the last); the
        metrics still cover every step (see :class:`Simulator`).
    record_to : str or Path, optional
        Stream the recorded configurations into this directory instead of
        memory; the result's arrays are memmaps of its files.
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
    sensing : SensingModel, optional
        See :class:`Simulator`.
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
    if max_steps is not None and int(max_steps) < 0:
        raise ValueError(f"max_steps: expected an integer >= 0, got {max_steps}")
    sim = Simulator(
        scenario,
        controller,
        deadlock=deadlock,
        neighbours=neighbours,
        record_cells=record_cells,
        record_every=record_every,
        record_to=record_to,
        sensing=sensing,
        **options,
    )
    return sim.run(max_steps, progress)
