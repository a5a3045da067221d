"""Scenarios: the immutable :class:`Scenario`, built-in generators and the TOML loader."""

from .builtin import BUILTINS, circle, intersection, random
from .corridors import bottleneck, cross, cross_convex, obstacles
from .fleets import blocks_groups, formation, warehouse
from .loader import load_scenario, scenario_from_dict
from .menge import (
    MENGE_BUILTINS,
    menge_bottleneck,
    menge_concave,
    menge_goal_distance,
    menge_headon,
    menge_maze,
    menge_stadium,
    menge_swap,
)
from .mixed import MIXED_BUILTINS, mixed, mixed_circle
from .model import CenterRegion, Scenario, ScenarioError
from .ports import PORT_BUILTINS, crowdnav_circle, crowdnav_square, menge_4square, menge_circle
from .steerbench import (
    STEERBENCH_BUILTINS,
    steerbench_4way_confusion,
    steerbench_curves,
    steerbench_doorway_twoway,
    steerbench_double_squeeze,
    steerbench_frogger,
    steerbench_oncoming_obstacle,
    steerbench_simple,
    steerbench_surprise,
    steerbench_wall_squeeze,
)

__all__ = [
    "Scenario",
    "CenterRegion",
    "ScenarioError",
    "load_scenario",
    "scenario_from_dict",
    "intersection",
    "circle",
    "random",
    "cross",
    "cross_convex",
    "bottleneck",
    "obstacles",
    "formation",
    "blocks_groups",
    "warehouse",
    "BUILTINS",
    "mixed",
    "mixed_circle",
    "MIXED_BUILTINS",
    "menge_4square",
    "menge_circle",
    "crowdnav_circle",
    "crowdnav_square",
    "PORT_BUILTINS",
    "STEERBENCH_BUILTINS",
    "steerbench_4way_confusion",
    "steerbench_curves",
    "steerbench_doorway_twoway",
    "steerbench_double_squeeze",
    "steerbench_frogger",
    "steerbench_oncoming_obstacle",
    "steerbench_simple",
    "steerbench_surprise",
    "steerbench_wall_squeeze",
    "menge_headon",
    "menge_swap",
    "menge_concave",
    "menge_bottleneck",
    "menge_goal_distance",
    "menge_stadium",
    "menge_maze",
    "MENGE_BUILTINS",
]
