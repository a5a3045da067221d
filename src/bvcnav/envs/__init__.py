"""Learning environments whose actions pass through the BVC safety shield.

* ``gymnasium.make("bvcnav/Navigation-v0", scenario=...)``: :class:`NavigationEnv`,
  centralised (all robots' velocities as one ``(N, 2)`` action).
* ``bvcnav.envs.parallel_env(scenario=..., shield=True)``: a PettingZoo
  :class:`NavigationParallelEnv`, one agent per robot.
* :class:`NavigationVectorEnv`: many copies of a scenario stepped in one batched
  call (one cell computation and one projection for all robots of all copies);
  also ``gymnasium.make_vec("bvcnav/Navigation-v0", num_envs=B,
  vectorization_mode="vector_entry_point", scenario=...)``.

With ``shield=True`` (the default) every command is replaced by the closest
point of the robot's buffered Voronoi cell, so no episode ever has a collision
(Zhou et al. 2017, Theorem 1). Needs the ``envs`` extra:
``pip install bvcnav[envs]``.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError("bvcnav.envs needs the optional extra: pip install bvcnav[envs]") from exc

from .core import colliding_robots, velocities_from_actions
from .navigation import NavigationEnv
from .observations import FEATURES, ObservationConfig
from .rewards import RewardWeights
from .scenario_source import ScenarioSource
from .vector import NavigationVectorEnv

__all__ = [
    "ENV_ID",
    "NavigationEnv",
    "NavigationParallelEnv",
    "NavigationVectorEnv",
    "ObservationConfig",
    "RewardWeights",
    "ScenarioSource",
    "FEATURES",
    "parallel_env",
    "colliding_robots",
    "velocities_from_actions",
]

#: Gymnasium id of :class:`NavigationEnv`.
ENV_ID = "bvcnav/Navigation-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(
        id=ENV_ID,
        entry_point="bvcnav.envs.navigation:NavigationEnv",
        vector_entry_point="bvcnav.envs.vector:NavigationVectorEnv",
        disable_env_checker=False,
    )


def __getattr__(name: str):
    """PettingZoo is imported only when its environment is asked for."""
    if name in ("NavigationParallelEnv", "parallel_env"):
        from . import parallel

        return getattr(parallel, name)
    raise AttributeError(f"module 'bvcnav.envs' has no attribute {name!r}")
