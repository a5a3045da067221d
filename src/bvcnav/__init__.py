"""bvcnav: multi-robot collision avoidance with exact Buffered Voronoi Cells.

Main entry points::

    bvcnav.buffered_voronoi_cells(positions, safety_radius, workspace=None)
    bvcnav.simulate(scenario, controller="geometric", **options)
    bvcnav.scenarios.circle(n=100), bvcnav.load_scenario("file.toml")
"""

__version__ = "0.1.0"

from . import scenarios
from .cells import Cells, buffered_voronoi_cells, closest_points, compute_cells
from .controllers import available_controllers, make_controller, register_controller
from .controllers.shield import safe_velocities
from .navigation import DeadlockOptions
from .scenarios import CenterRegion, Scenario, ScenarioError, load_scenario
from .simulation import SimulationResult, Simulator, simulate
from .threads import set_threads

__all__ = [
    "__version__",
    "Cells",
    "buffered_voronoi_cells",
    "closest_points",
    "compute_cells",
    "simulate",
    "SimulationResult",
    "Simulator",
    "DeadlockOptions",
    "Scenario",
    "CenterRegion",
    "ScenarioError",
    "load_scenario",
    "scenarios",
    "available_controllers",
    "make_controller",
    "register_controller",
    "safe_velocities",
    "set_threads",
]
