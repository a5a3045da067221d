"""3D swarms: buffered Voronoi cells as polyhedra, downwash-shaped robots.

Kept apart from the 2D code paths: positions are ``(N, 3)``, cells are
half-space sets (:class:`Cells3D`), the closest point is an exact small QP.
See ``docs/space3d.md``. Names are imported on first use, so loading a 3D
scenario file does not load numba or SciPy.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_LAZY = {
    "Cells3D": "cells",
    "buffered_cells_3d": "cells",
    "geometric_step_3d": "geometric",
    "Scenario3D": "scenario",
    "CenterBall": "scenario",
    "scenario3d_from_dict": "scenario",
    "Simulator3D": "simulation",
    "SimulationResult3D": "simulation",
    "simulate_3d": "simulation",
    "voronoi_neighbours_3d": "neighbours",
    "builtin": None,
}

__all__ = [
    "Cells3D",
    "CenterBall",
    "Scenario3D",
    "SimulationResult3D",
    "Simulator3D",
    "buffered_cells_3d",
    "builtin",
    "geometric_step_3d",
    "scenario3d_from_dict",
    "simulate_3d",
    "voronoi_neighbours_3d",
]

if TYPE_CHECKING:
    from . import builtin
    from .cells import Cells3D, buffered_cells_3d
    from .geometric import geometric_step_3d
    from .neighbours import voronoi_neighbours_3d
    from .scenario import CenterBall, Scenario3D, scenario3d_from_dict
    from .simulation import SimulationResult3D, Simulator3D, simulate_3d


def __getattr__(name: str) -> Any:
    try:
        module = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'bvcnav.space3d' has no attribute {name!r}") from None
    value = importlib.import_module(f".{name if module is None else module}", __name__)
    if module is not None:
        value = getattr(value, name)
    globals()[name] = value
    return value
