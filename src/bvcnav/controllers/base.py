"""The controller interface every controller implements.

A controller maps one snapshot (all positions, all targets, all cells) to all
robots' next positions. Every robot decides from the same snapshot, then all
move (the two-phase step of RVO2). BVC controllers (``uses_cells = True``)
must return next positions inside each robot's current cell; the simulator
checks separation and the workspace every step and reports any violation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..cells import Cells
from ..scenarios.model import Scenario

if TYPE_CHECKING:
    from ..world import World

__all__ = ["Controller", "Diagnostics", "StepInput", "StepOutput"]


@dataclass(frozen=True, eq=False)
class StepInput:
    """What a controller sees at one step.

    Attributes
    ----------
    positions : (N, 2) float array, m
    targets : (N, 2) float array, m
        Current target point of each robot (from the navigation layer).
    cells : Cells or None
        Buffered Voronoi cells of ``positions`` (None if the controller does
        not use cells).
    step : int
        Step index, from 0.
    world : World or None
        The scenario's free space (:class:`bvcnav.world.World`): a controller
        that needs cells for other targets computes them with
        ``world.cells(positions, targets, region=region)``.
    region : (N,) int array or None
        Base region of each robot this step (worlds with regions).
    """

    positions: np.ndarray
    targets: np.ndarray
    cells: Cells | None
    step: int
    world: World | None = None
    region: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class StepOutput:
    """A controller's decision for one step.

    Attributes
    ----------
    positions : (N, 2) float array, m
        Next positions ``p + u dt``.
    solver_failures : int
        Robots whose optimiser failed this step and used the safe fallback.
    projections : int
        Robots whose planned step left the cell and was projected back.
    headings : (N,) float array or None, rad
        Headings at the next positions, for controllers of robots with a
        heading (differential drive); the simulator records them.
    """

    positions: np.ndarray
    solver_failures: int = 0
    projections: int = 0
    headings: np.ndarray | None = None


@dataclass(eq=False)
class Diagnostics:
    """What a controller measured about its own solves during a run.

    Reset by :meth:`Controller.reset`; optimisers append to it every step.

    Attributes
    ----------
    solve_times : list of float, s
        Wall time inside the solver(s) at each step, all robots.
    robot_solve_times : list of float, s
        Wall time of each single-robot solve (one entry per robot and step).
    iterations : list of (N,) int arrays
        Solver iterations of every robot at each step (0: not solved).
    refinements : int
        Solves re-run with tighter tolerances.
    last_plan : (N, T, 2) float array or None, m
        Planned positions ``p_1..p_T`` of the last step (NaN where a solve failed).
    last_plan_velocities : (N, T, 2) float array or None, m/s
        Planned velocities (double integrator; zeros otherwise).
    last_inputs : (N, 2T) float array or None
        Inputs of the last step (condensed QP backends; NaN where not solved).
    """

    solve_times: list[float] = field(default_factory=list)
    robot_solve_times: list[float] = field(default_factory=list)
    iterations: list[np.ndarray] = field(default_factory=list)
    refinements: int = 0
    last_plan: np.ndarray | None = None
    last_plan_velocities: np.ndarray | None = None
    last_inputs: np.ndarray | None = None


class Controller(ABC):
    """Base class: ``__init__`` stores options, ``reset`` sees the scenario.

    After :meth:`reset`, ``diagnostics`` (:class:`Diagnostics`) collects
    solver measurements of the run.
    """

    #: Registered name, e.g. ``"geometric"``.
    name: str = ""
    #: Whether the simulator must compute buffered Voronoi cells for it.
    uses_cells: bool = True
    #: Current per-robot headings (rad) of a controller that keeps them (set by ``reset``), else None.
    headings: np.ndarray | None = None

    def reset(self, scenario: Scenario) -> None:
        """Prepare for a new run of ``scenario`` (allocate solvers, etc.)."""
        self.scenario = scenario
        self.diagnostics = Diagnostics()

    def cells_of(self, inp: StepInput) -> Cells:
        """The step's cells; a BVC controller cannot step without them."""
        if inp.cells is None:
            raise ValueError(f"cells: controller {self.name!r} needs the buffered Voronoi cells of the step")
        return inp.cells

    @abstractmethod
    def step(self, inp: StepInput) -> StepOutput:
        """Next positions of all robots."""
