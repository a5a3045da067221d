"""Many copies of a scenario stepped in one call: the batched fast path.

B environments of N robots each are stacked into one set of ``B N`` robots.
Each step computes the buffered Voronoi cells of all of them in one call of
:func:`bvcnav.compute_cells`, with a block-diagonal neighbour graph (robots
of different environments never bound each other's cells) and each robot's
own environment's base polygon, and projects all commands in one
:func:`~bvcnav.controllers.shield.shielded_positions` call. The cells are the
cells each environment would compute alone (Zhou et al. 2017, eq. 4: only the
robot's own neighbours' half-planes and its base polygon enter), so a robot
of the stack moves exactly as in a single :class:`~bvcnav.envs.NavigationEnv`.

In the open plane each robot's base is a box around its environment that
holds the disc ``D(p_i, 2 max_speed dt)``, which holds every
``D(q_i, ||q_i - p_i||)`` of a command ``||q_i - p_i|| <= max_speed dt``:
the closest point of the cell to ``q_i`` lies in it, so the box never
changes a shielded step, and the cells of one step serve the next.

Gymnasium's next-step autoreset: after an environment ends, the next
:meth:`NavigationVectorEnv.step` resets it (its action is ignored; reward 0).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..cells import Cells, compute_cells
from ..controllers.shield import shielded_positions
from ..geometry.neighbours import SMALL_N, voronoi_neighbours
from ..metrics import COLLISION_TOL
from ..scenarios import Scenario
from ..world import World
from .core import colliding_robots, outside_workspace, velocities_from_actions
from .observations import ObservationConfig, observation_bounds, observations
from .rewards import RewardWeights, step_rewards
from .scenario_source import ScenarioSource

__all__ = ["NavigationVectorEnv"]

#: Scenario fields every environment of a batch must share (one kernel call uses them).
_SHARED = ("dt", "safety_radius", "max_speed", "goal_tolerance")


def _block_all_pairs(b: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR of all pairs within each of ``b`` blocks of ``n`` robots."""
    j = np.arange(n)
    local = np.broadcast_to(j, (n, n))[~np.eye(n, dtype=bool)].reshape(n, n - 1)  # row i: every j != i
    idx = (local[None, :, :] + (np.arange(b) * n)[:, None, None]).reshape(-1)
    ptr = np.arange(b * n + 1, dtype=np.int64) * (n - 1)
    return ptr, idx.astype(np.int64)


def _block_graph(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block-diagonal candidate-neighbour CSR of ``p`` (B, N, 2): each environment's Voronoi neighbours."""
    b, n, _ = p.shape
    if n <= SMALL_N:
        return _block_all_pairs(b, n)
    ptrs, idxs, base = [np.zeros(1, dtype=np.int64)], [], 0
    for k in range(b):  # one triangulation per environment (large N: its cost dwarfs the loop)
        ptr, idx = voronoi_neighbours(p[k])
        ptrs.append(ptr[1:] + base)
        idxs.append(idx + k * n)
        base += len(idx)
    return np.concatenate(ptrs), np.concatenate(idxs)


class NavigationVectorEnv(VectorEnv):
    """B copies of :class:`~bvcnav.envs.NavigationEnv`, stepped in one batched call.

    Parameters
    ----------
    scenario, scenario_options, shield, max_steps, observation, reward
        As for :class:`~bvcnav.envs.NavigationEnv`. Every drawn scenario must
        share ``dt``, ``safety_radius``, ``max_speed`` and ``goal_tolerance``.
    num_envs : int
        B.

    Attributes
    ----------
    positions : (B, N, 2) float64 array, m
        True positions of every robot of every environment.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}  # noqa: RUF012 (Gymnasium declares it so)

    def __init__(
        self,
        scenario,
        num_envs: int = 1,
        *,
        scenario_options: dict | None = None,
        shield: bool = True,
        max_steps: int | None = None,
        observation: ObservationConfig | dict | None = None,
        reward: RewardWeights | dict | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        if not isinstance(shield, bool | np.bool_):
            raise ValueError(f"shield: expected True or False, got {shield!r}")
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps: expected an integer >= 1 or None, got {max_steps!r}")
        self.source = ScenarioSource(scenario, scenario_options)
        self.observation = ObservationConfig.of(observation)
        self.reward = RewardWeights.of(reward)
        self.shield = bool(shield)
        self._max_steps = max_steps
        self.num_envs = int(num_envs)
        self.n_robots = n = self.source.n_robots
        sc = self.source.example
        self._shared = {k: getattr(sc, k) for k in _SHARED}
        self._range = self.observation.range_for(sc.max_speed, sc.dt)
        low, high = observation_bounds(self.observation, sc.max_speed, self._range)
        self.single_observation_space = gym.spaces.Box(np.tile(low, (n, 1)), np.tile(high, (n, 1)), dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(n, 2), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        b = self.num_envs
        self._rngs = [seeding.np_random(None)[0] for _ in range(b)]
        self._scenarios: list[Scenario | None] = [None] * b
        self._worlds: list[World | None] = [None] * b
        self._p = np.zeros((b, n, 2))
        self._v = np.zeros((b, n, 2))
        self._g = np.zeros((b, n, 2))
        self._parked = np.zeros((b, n), dtype=bool)
        self._collided = np.zeros((b, n), dtype=bool)
        self._steps = np.zeros(b, dtype=np.int64)
        self._limits = np.zeros(b, dtype=np.int64)
        self._autoreset = np.zeros(b, dtype=bool)
        self._cells: Cells | None = None
        self._group = np.repeat(np.arange(b), n)

    # ------------------------------------------------------------ state

    @property
    def positions(self) -> np.ndarray:
        """(B, N, 2) true positions, m (a copy)."""
        return self._p.copy()

    @property
    def scenarios(self) -> list[Scenario]:
        """The scenario of each environment's current episode."""
        return [s for s in self._scenarios if s is not None]

    # ------------------------------------------------------------ episodes

    def _reset_env(self, k: int) -> None:
        sc = self.source.draw(self._rngs[k])
        for key, value in self._shared.items():
            if getattr(sc, key) != value:
                got = getattr(sc, key)
                raise ValueError(f"scenario: every environment of a batch needs {key} = {value}, got {got}")
        self._scenarios[k] = sc
        world = World(sc)
        if world.kind == "convex":
            assert world.polygon is not None
            world.polygon = np.ascontiguousarray(world.polygon, dtype=float)
        self._worlds[k] = world
        self._p[k] = sc.starts
        self._g[k] = sc.goals
        self._v[k] = 0.0
        self._parked[k] = np.hypot(*(self._p[k] - self._g[k]).T) <= sc.goal_tolerance
        self._collided[k] = False
        self._steps[k] = 0
        self._limits[k] = sc.max_steps if self._max_steps is None else self._max_steps
        self._autoreset[k] = False

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every environment; ``seed`` s seeds environment k with s + k (as ``SyncVectorEnv``)."""
        if seed is not None:
            seeds = [seed + k for k in range(self.num_envs)] if isinstance(seed, int | np.integer) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(int(s))[0] for s in seeds]
        for k in range(self.num_envs):
            self._reset_env(k)
        self._cells = self._compute_cells() if self._needs_cells else None
        return self._observe(), self._info(None)

    # ------------------------------------------------------------ batched kernels

    @property
    def _needs_cells(self) -> bool:
        return self.shield or "cell" in self.observation.features

    def _base_polygons(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-robot base polygons (CSR) of the stacked robots (module docstring)."""
        b, n = self.num_envs, self.n_robots
        worlds = [w for w in self._worlds if w is not None]
        if all(w.kind == "open" for w in worlds):
            s = self._shared["max_speed"] * self._shared["dt"]
            lo = self._p.min(axis=1) - 2 * s  # (B, 2): D(p_i, 2 s) for every robot
            hi = self._p.max(axis=1) + 2 * s
            margin = np.maximum((hi - lo).max(axis=1), 1.0)[:, None]  # as open_plane_bounds
            lo, hi = lo - margin, hi + margin
            box = np.stack([lo, np.stack([hi[:, 0], lo[:, 1]], 1), hi, np.stack([lo[:, 0], hi[:, 1]], 1)], axis=1)
            return np.repeat(box, n, axis=0).reshape(-1, 2), np.arange(b * n + 1, dtype=np.int64) * 4
        verts, counts = [], []
        for k, w in enumerate(worlds):  # bounded worlds: each environment's own polygons
            if w.kind == "convex":
                assert w.polygon is not None
                verts.append(np.tile(w.polygon, (n, 1)))
                counts.append(np.full(n, len(w.polygon)))
            elif w.kind == "regions":
                assert w.model is not None
                v, off = w.model.base_polygons(self._p[k])
                verts.append(v)
                counts.append(np.diff(off))
            else:
                raise ValueError("scenario: a batch cannot mix open-plane and bounded scenarios")
        offsets = np.zeros(b * n + 1, dtype=np.int64)
        offsets[1:] = np.cumsum(np.concatenate(counts))
        return np.concatenate(verts), offsets

    def _compute_cells(self) -> Cells:
        p = self._p.reshape(-1, 2)
        return compute_cells(
            p,
            self._shared["safety_radius"],
            base_polygons=self._base_polygons(),
            neighbour_graph=_block_graph(self._p),
        )

    def _outside(self, q: np.ndarray) -> np.ndarray:
        """(B, N) bool: robots outside their environment's free space."""
        out = np.zeros((self.num_envs, self.n_robots), dtype=bool)
        worlds = [w for w in self._worlds if w is not None]
        if all(w.kind == "open" for w in worlds):
            return out
        first = worlds[0]
        shared = first.polygon
        if shared is not None and all(w.polygon is not None and np.array_equal(w.polygon, shared) for w in worlds):
            return outside_workspace(first, q.reshape(-1, 2)).reshape(out.shape)
        for k, w in enumerate(worlds):
            out[k] = outside_workspace(w, q[k])
        return out

    def _observe(self) -> np.ndarray:
        obs = observations(
            self.observation,
            self._p.reshape(-1, 2),
            self._v.reshape(-1, 2),
            self._g.reshape(-1, 2),
            self._cells,
            max_speed=self._shared["max_speed"],
            sensing_range=self._range,
            n_blocks=self.num_envs,
        )
        return obs.reshape(self.num_envs, self.n_robots, -1)

    def _info(self, parts: dict | None) -> dict[str, Any]:
        b, n = self.num_envs, self.n_robots
        info: dict[str, Any] = {"positions": self._p.copy(), "parked": self._parked.copy()}
        if parts is None:
            parts = {
                "intervention": np.zeros((b, n)),
                "arrived": np.zeros((b, n), dtype=bool),
                "collided": np.zeros((b, n), dtype=bool),
                "rewards": np.zeros((b, n)),
            }
        info.update(parts)
        for key in list(info):
            info["_" + key] = np.ones(b, dtype=bool)
        return info

    # ------------------------------------------------------------ stepping

    def step(self, actions):
        """Step every environment (``actions`` (B, N, 2) in units of ``max_speed``)."""
        b, n = self.num_envs, self.n_robots
        dt, vmax = self._shared["dt"], self._shared["max_speed"]
        restart = self._autoreset.copy()
        for k in np.flatnonzero(restart):
            self._reset_env(int(k))
        if restart.any() and self._needs_cells:
            self._cells = self._compute_cells()
        u = velocities_from_actions(actions, b * n, vmax, "actions").reshape(b, n, 2)
        u[self._parked | restart[:, None]] = 0.0
        p0 = self._p.copy()
        desired = p0 + u * dt
        if self.shield:
            assert self._cells is not None
            q, _ = shielded_positions(self._cells, p0.reshape(-1, 2), desired.reshape(-1, 2))
            q = q.reshape(b, n, 2)
            q[restart] = p0[restart]
            intervention = np.hypot(*(q - desired).reshape(-1, 2).T).reshape(b, n) / dt
        else:
            q = desired
            intervention = np.zeros((b, n))
        collided = colliding_robots(q.reshape(-1, 2), 2 * self._shared["safety_radius"] - COLLISION_TOL, self._group)
        collided = collided.reshape(b, n) | self._outside(q)
        d1 = np.hypot(*(self._g - q).reshape(-1, 2).T).reshape(b, n)
        arrived = (d1 <= self._shared["goal_tolerance"]) & ~self._parked & ~restart[:, None]
        rewards = step_rewards(
            self.reward,
            np.hypot(*(self._g - p0).reshape(-1, 2).T).reshape(b, n),
            d1,
            arrived,
            intervention,
            collided,
            max_step=vmax * dt,
            max_speed=vmax,
        )
        rewards[restart] = 0.0
        self._p = q
        self._v = (q - p0) / dt
        self._parked |= arrived
        self._collided = collided
        self._steps[~restart] += 1
        if self._needs_cells:
            self._cells = self._compute_cells()
        terminated = (self._parked.all(axis=1) | collided.any(axis=1)) & ~restart
        truncated = (self._steps >= self._limits) & ~terminated & ~restart
        self._autoreset = terminated | truncated
        parts = {"intervention": intervention, "arrived": arrived, "collided": collided, "rewards": rewards}
        return self._observe(), rewards.sum(axis=1), terminated, truncated, self._info(parts)
