"""bvcnav: multi-robot collision avoidance with exact Buffered Voronoi Cells.

Main entry points::

    bvcnav.buffered_voronoi_cells(positions, safety_radius, workspace=None)
    bvcnav.simulate(scenario, controller="geometric", **options)
    bvcnav.scenarios.circle(n=100), bvcnav.load_scenario("file.toml")

The names below are imported on first use (:pep:`562` module ``__getattr__``),
so ``import bvcnav`` and ``bvcnav --version`` do not load numba, SciPy or
matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Exported name -> submodule that defines it (None: the name is the submodule).
_LAZY = {
    "scenarios": None,
    "viz": None,
    "io": None,
    "Cells": "cells",
    "buffered_voronoi_cells": "cells",
    "closest_points": "cells",
    "compute_cells": "cells",
    "available_controllers": "controllers",
    "make_controller": "controllers",
    "register_controller": "controllers",
    "DeadlockOptions": "navigation",
    "CenterRegion": "scenarios",
    "Scenario": "scenarios",
    "ScenarioError": "scenarios",
    "load_scenario": "scenarios",
    "safe_velocities": "controllers.shield",
    "SimulationResult": "simulation",
    "Simulator": "simulation",
    "World": "world",
    "simulate": "simulation",
    "set_threads": "threads",
    "space3d": None,
    "Scenario3D": "space3d",
    "Simulator3D": "space3d",
    "simulate_3d": "space3d",
}

__all__ = [
    "__version__",
    "Cells",
    "buffered_voronoi_cells",
    "closest_points",
    "compute_cells",
    "simulate",
    "SimulationResult",
    "Simulator",
    "World",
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
    "space3d",
    "Scenario3D",
    "Simulator3D",
    "simulate_3d",
]

if TYPE_CHECKING:
    from . import scenarios, space3d
    from .cells import Cells, buffered_voronoi_cells, closest_points, compute_cells
    from .controllers import available_controllers, make_controller, register_controller
    from .controllers.shield import safe_velocities
    from .navigation import DeadlockOptions
    from .scenarios import CenterRegion, Scenario, ScenarioError, load_scenario
    from .simulation import SimulationResult, Simulator, simulate
    from .space3d import Scenario3D, Simulator3D, simulate_3d
    from .threads import set_threads
    from .world import World


def __getattr__(name: str) -> Any:
    """Import an exported name's submodule on first access and cache the name."""
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'bvcnav' has no attribute {name!r}") from None
    value = importlib.import_module(f".{name if module is None else module}", __name__)
    if module is not None:
        value = getattr(value, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
