"""The engine both environments share: a :class:`~bvcnav.Simulator` driven by velocity commands.

Each step every robot ``i`` commands a velocity ``u_i`` (``||u_i|| <= max_speed``).
With the shield (default) the simulator's controller replaces the desired next
position ``q_i = p_i + u_i dt`` by the closest point of robot ``i``'s buffered
Voronoi cell (:class:`bvcnav.controllers.shield.ShieldedController`), so every
pair stays ``>= 2 r_s`` apart whatever the commands (Zhou et al. 2017, Lemma 1
and Theorem 1). Without it the robots move to ``q_i`` and a step that brings a
pair closer than ``2 r_s`` (or a robot out of the workspace) ends the episode.

A robot within ``goal_tolerance`` of its goal *arrives*: it parks there (its
later commands are ignored) and stays in the scene as a static robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers.base import Controller, StepInput, StepOutput
from ..controllers.shield import ShieldedController
from ..geometry.polygon import points_in_polygon
from ..metrics import COLLISION_TOL, separation
from ..scenarios import Scenario
from ..simulation import Simulator
from .observations import ObservationConfig, observations
from .rewards import RewardWeights, step_rewards
from .scenario_source import ScenarioSource

__all__ = ["CommandController", "NavigationCore", "StepReport", "colliding_robots", "velocities_from_actions"]


class CommandController(Controller):
    """Moves every robot by the velocity in :attr:`command` (m/s) for one ``dt``; no cells."""

    name = "command"
    uses_cells = False

    def __init__(self) -> None:
        self.command: np.ndarray | None = None

    def step(self, inp: StepInput) -> StepOutput:
        u = np.zeros_like(inp.positions) if self.command is None else self.command
        return StepOutput(inp.positions + u * self.scenario.dt)


def velocities_from_actions(actions, n: int, max_speed: float, name: str = "action") -> np.ndarray:
    """(n, 2) velocities, m/s, from actions in units of ``max_speed``.

    Each component is clipped to ``[-1, 1]`` and a row longer than 1 is
    shortened to 1 (the speed disc), then scaled by ``max_speed``.
    """
    try:
        a = np.asarray(actions, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected an array of real numbers ({exc})") from None
    if a.size != 2 * n:
        raise ValueError(f"{name}: expected {n} x 2 numbers, got shape {a.shape}")
    a = np.clip(a.reshape(n, 2), -1.0, 1.0)
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: must be finite (got NaN)")
    norm = np.hypot(a[:, 0], a[:, 1])
    a = a / np.maximum(norm, 1.0)[:, None]
    return a * max_speed


def colliding_robots(positions: np.ndarray, threshold: float, group: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: robots closer than ``threshold`` to another robot (of the same ``group``)."""
    p = np.asarray(positions, dtype=float)
    n = len(p)
    hit = np.zeros(n, dtype=bool)
    if n < 2:
        return hit
    from scipy.spatial import cKDTree

    pairs = cKDTree(p).query_pairs(threshold, output_type="ndarray")
    if group is not None and len(pairs):
        pairs = pairs[group[pairs[:, 0]] == group[pairs[:, 1]]]
    hit[pairs.reshape(-1)] = True
    return hit


def outside_workspace(world, positions: np.ndarray) -> np.ndarray:
    """(N,) bool: robots outside the free space of ``world`` (disc, with erosion)."""
    if world.model is not None:
        return world.model.violations(positions)
    if world.polygon is not None:
        return ~points_in_polygon(positions, world.polygon, COLLISION_TOL)
    return np.zeros(len(positions), dtype=bool)


@dataclass(frozen=True, eq=False)
class StepReport:
    """What one step did, per robot.

    Attributes
    ----------
    rewards : (N,) float array
    intervention : (N,) float array, m/s
        ``||u - u*||``: how much the shield changed each command (0 without it).
    arrived : (N,) bool array
        Robots that arrived at this step.
    parked : (N,) bool array
        Robots that have arrived (this step or before).
    collided : (N,) bool array
        Robots closer than ``2 r_s`` to another or outside the workspace after the step.
    min_distance : float, m
        Smallest distance between two robots after the step.
    """

    rewards: np.ndarray
    intervention: np.ndarray
    arrived: np.ndarray
    parked: np.ndarray
    collided: np.ndarray
    min_distance: float


class NavigationCore:
    """A :class:`~bvcnav.Simulator` stepped with velocity commands (module docstring).

    Parameters
    ----------
    source : ScenarioSource
    shield : bool
    max_steps : int or None
        Truncation; default the scenario's ``max_steps``.
    observation : ObservationConfig
    reward : RewardWeights
    """

    def __init__(
        self,
        source: ScenarioSource,
        *,
        shield: bool,
        max_steps: int | None,
        observation: ObservationConfig,
        reward: RewardWeights,
    ) -> None:
        if not isinstance(shield, bool | np.bool_):
            raise ValueError(f"shield: expected True or False, got {shield!r}")
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps: expected an integer >= 1 or None, got {max_steps!r}")
        self.source = source
        self.shield = bool(shield)
        self._max_steps = max_steps
        self.observation = observation
        self.reward = reward
        self.n_robots = source.n_robots
        self._command = CommandController()
        self.sim: Simulator | None = None

    # ------------------------------------------------------------ state

    @property
    def scenario(self) -> Scenario:
        """The scenario of the current episode."""
        return self._sim.scenario

    @property
    def _sim(self) -> Simulator:
        if self.sim is None:
            raise RuntimeError("the environment must be reset before it is stepped or observed")
        return self.sim

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) true positions of the simulator, m (a copy)."""
        return np.array(self._sim.positions)

    @property
    def max_steps(self) -> int:
        return self.scenario.max_steps if self._max_steps is None else self._max_steps

    @property
    def step_count(self) -> int:
        return self._sim.step_count

    def sensing_range(self, scenario: Scenario | None = None) -> float:
        sc = self.scenario if scenario is None else scenario
        return self.observation.range_for(sc.max_speed, sc.dt)

    # ------------------------------------------------------------ episode

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode on a scenario drawn with ``rng``."""
        sc = self.source.draw(rng)
        ctrl: Controller = ShieldedController(self._command) if self.shield else self._command
        self.sim = Simulator(sc, ctrl)
        self.velocities = np.zeros((sc.n_robots, 2))
        self.parked = np.asarray(self.sim.reached, dtype=bool).copy()
        self.collided = np.zeros(sc.n_robots, dtype=bool)

    def observe(self) -> np.ndarray:
        """(N, D) float32 observations of the current configuration."""
        sim = self._sim
        sc = sim.scenario
        cells = sim.cells if "cell" in self.observation.features else None
        return observations(
            self.observation,
            np.asarray(sim.positions),
            self.velocities,
            np.asarray(sim.goals),
            cells,
            max_speed=sc.max_speed,
            sensing_range=self.sensing_range(sc),
        )

    def step(self, actions) -> StepReport:
        """Command every robot (actions ``(N, 2)`` in units of ``max_speed``) and step once."""
        sim = self._sim
        sc = sim.scenario
        u = velocities_from_actions(actions, sc.n_robots, sc.max_speed)
        u[self.parked] = 0.0
        p0 = np.array(sim.positions)
        goals = np.asarray(sim.goals)
        self._command.command = u
        p1 = np.array(sim.step())
        desired = p0 + u * sc.dt
        v = (p1 - p0) / sc.dt
        intervention = np.hypot(*(p1 - desired).T) / sc.dt if self.shield else np.zeros(sc.n_robots)
        threshold = 2 * sc.safety_radius - COLLISION_TOL
        collided = colliding_robots(p1, threshold) | outside_workspace(sim.world, p1)
        reached = np.asarray(sim.reached, dtype=bool)
        arrived = reached & ~self.parked
        self.parked = self.parked | arrived
        rewards = step_rewards(
            self.reward,
            np.hypot(*(goals - p0).T),
            np.hypot(*(goals - p1).T),
            arrived,
            intervention,
            collided,
            max_step=sc.max_speed * sc.dt,
            max_speed=sc.max_speed,
        )
        self.velocities, self.collided = v, collided
        min_d = float(separation(p1, threshold)[0])
        return StepReport(rewards, intervention, arrived, self.parked.copy(), collided, min_d)

    @property
    def terminated(self) -> bool:
        """Every robot arrived, or (without the shield) a collision happened."""
        return bool(self.parked.all() or self.collided.any())

    @property
    def truncated(self) -> bool:
        """``max_steps`` steps ran without termination."""
        return self.step_count >= self.max_steps and not self.terminated
