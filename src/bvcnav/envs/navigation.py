"""``bvcnav/Navigation-v0``: a centralised Gymnasium environment, one action array for all robots.

Observation: ``(N, D)`` float32, one row per robot (:mod:`bvcnav.envs.observations`).
Action: ``(N, 2)`` float32 in ``[-1, 1]``, each robot's velocity in units of
``max_speed`` (rows longer than 1 are shortened to 1). Reward: the sum over
robots of :mod:`bvcnav.envs.rewards`. Terminated: every robot arrived, or
(``shield=False``) a collision. Truncated: ``max_steps`` steps.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .core import NavigationCore, StepReport
from .observations import ObservationConfig, observation_bounds
from .rewards import RewardWeights
from .scenario_source import ScenarioSource

__all__ = ["NavigationEnv"]


def step_info(core: NavigationCore, report: StepReport | None) -> dict[str, Any]:
    """The ``info`` dict of a reset (``report`` None) or a step: per-robot arrays."""
    n = core.n_robots
    info: dict[str, Any] = {"positions": core.positions, "parked": core.parked.copy()}
    if report is None:
        info.update(
            intervention=np.zeros(n),
            arrived=np.zeros(n, dtype=bool),
            collided=np.zeros(n, dtype=bool),
            rewards=np.zeros(n),
        )
    else:
        info.update(
            intervention=report.intervention,
            arrived=report.arrived,
            collided=report.collided,
            rewards=report.rewards,
            min_distance=report.min_distance,
        )
    return info


class NavigationEnv(gym.Env):
    """All robots of a scenario as one Gymnasium environment, actions through the BVC shield.

    Parameters
    ----------
    scenario : Scenario, str, os.PathLike or callable(rng) -> Scenario
        A scenario, a built-in name, a TOML path, or a generator called at
        every ``reset`` with the environment's ``numpy.random.Generator``
        (:class:`bvcnav.envs.scenario_source.ScenarioSource`).
    scenario_options : dict, optional
        Options of a built-in (``{"n": 8}``).
    shield : bool
        Project every command into the robot's buffered Voronoi cell (no
        collision, ever); False: raw dynamics, a collision ends the episode.
    max_steps : int, optional
        Truncation; default the scenario's ``max_steps``.
    observation : ObservationConfig or dict, optional
    reward : RewardWeights or dict, optional

    Attributes
    ----------
    positions : (N, 2) float64 array, m
        True positions of the underlying :class:`~bvcnav.Simulator`.
    simulator : Simulator
        The simulator of the current episode.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import bvcnav.envs
    >>> env = gym.make("bvcnav/Navigation-v0", scenario="intersection", max_steps=50)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape == (3, env.unwrapped.observation.size())
    True
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium declares it so)

    def __init__(
        self,
        scenario,
        *,
        scenario_options: dict | None = None,
        shield: bool = True,
        max_steps: int | None = None,
        observation: ObservationConfig | dict | None = None,
        reward: RewardWeights | dict | None = None,
    ) -> None:
        source = ScenarioSource(scenario, scenario_options)
        self.observation = ObservationConfig.of(observation)
        self._core = NavigationCore(
            source, shield=shield, max_steps=max_steps, observation=self.observation, reward=RewardWeights.of(reward)
        )
        sc = source.example
        n = source.n_robots
        low, high = observation_bounds(self.observation, sc.max_speed, self.observation.range_for(sc.max_speed, sc.dt))
        self.observation_space = gym.spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n, 2), dtype=np.float32)

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) true positions of the simulator, m (a copy)."""
        return self._core.positions

    @property
    def simulator(self):
        return self._core.sim

    @property
    def shield(self) -> bool:
        return self._core.shield

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._core.reset(self.np_random)
        return self._core.observe(), step_info(self._core, None)

    def step(self, action):
        report = self._core.step(action)
        obs = self._core.observe()
        reward = float(report.rewards.sum())
        return obs, reward, self._core.terminated, self._core.truncated, step_info(self._core, report)
