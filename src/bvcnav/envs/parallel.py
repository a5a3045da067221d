"""A PettingZoo ``ParallelEnv``: one agent per robot, actions through the BVC shield.

Agent ``robot_i`` is row ``i`` of the scenario. It observes its own row of
:mod:`bvcnav.envs.observations` (``(D,)`` float32) and acts with its velocity
in units of ``max_speed`` (``(2,)`` in ``[-1, 1]``). An agent terminates when
its robot arrives (the robot parks at its goal and stays in the scene); every
agent terminates together on a collision (``shield=False``) and is truncated
together after ``max_steps``. A live agent without an action stands still.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .core import NavigationCore
from .observations import ObservationConfig, observation_bounds
from .rewards import RewardWeights
from .scenario_source import ScenarioSource

__all__ = ["NavigationParallelEnv", "parallel_env"]


class NavigationParallelEnv(ParallelEnv):
    """Every robot of a scenario as a PettingZoo agent (module docstring).

    Parameters are those of :class:`bvcnav.envs.NavigationEnv`.

    Attributes
    ----------
    positions : (N, 2) float64 array, m
        True positions of the underlying simulator, every robot (also parked ones).
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "bvcnav_navigation_v0", "render_modes": []}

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
        self.possible_agents = [f"robot_{i}" for i in range(source.n_robots)]
        self.agents: list[str] = []
        self.render_mode = None
        low, high = observation_bounds(self.observation, sc.max_speed, self.observation.range_for(sc.max_speed, sc.dt))
        self._obs_space = spaces.Box(low, high, dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: self._act_space for a in self.possible_agents}
        self._np_random, _ = seeding.np_random(None)

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) true positions of the simulator, m (a copy)."""
        return self._core.positions

    @property
    def simulator(self):
        return self._core.sim

    def _info(self, i: int, report=None) -> dict[str, Any]:
        if report is None:
            return {"intervention": 0.0, "arrived": False, "collided": False}
        return {
            "intervention": float(report.intervention[i]),
            "arrived": bool(report.arrived[i]),
            "collided": bool(report.collided[i]),
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self._core.reset(self._np_random)
        live = ~self._core.parked
        self.agents = [a for a, ok in zip(self.possible_agents, live) if ok]
        obs = self._core.observe()
        rows = {a: i for i, a in enumerate(self.possible_agents)}
        return {a: obs[rows[a]] for a in self.agents}, {a: self._info(rows[a]) for a in self.agents}

    def step(self, actions: dict):
        core = self._core
        rows = {a: i for i, a in enumerate(self.possible_agents)}
        a = np.zeros((core.n_robots, 2))
        for agent, act in actions.items():
            if agent in rows and agent in self.agents:
                a[rows[agent]] = np.asarray(act, dtype=float).reshape(2)
        report = core.step(a)
        obs = core.observe()
        ended = core.terminated
        truncated = core.truncated
        live = self.agents
        observations = {ag: obs[rows[ag]] for ag in live}
        rewards = {ag: float(report.rewards[rows[ag]]) for ag in live}
        terminations = {ag: bool(ended or report.parked[rows[ag]]) for ag in live}
        truncations = {ag: truncated for ag in live}
        infos = {ag: self._info(rows[ag], report) for ag in live}
        self.agents = [ag for ag in live if not (terminations[ag] or truncations[ag])]
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """(N * D,) float32: every robot's observation, flattened (a centralised critic's input)."""
        return self._core.observe().reshape(-1)


def parallel_env(scenario, **kwargs) -> NavigationParallelEnv:
    """A :class:`NavigationParallelEnv` (PettingZoo's ``parallel_env`` convention)."""
    return NavigationParallelEnv(scenario, **kwargs)
