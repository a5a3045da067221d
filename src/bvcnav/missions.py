"""Missions: goals that change during a run (waypoints, lifelong tasks, unlabelled swaps).

A mission is consulted by :meth:`bvcnav.Simulator.run` after every step and
may give robots new goals through :meth:`bvcnav.Simulator.set_goals`. It only
changes goals (targets), never cells or buffers, so every BVC controller stays
collision-free whatever the mission decides (Zhou et al. 2017, Lemma 1).

``WaypointMission``
    Each robot visits its waypoints in order (optionally looping); a robot
    within ``goal_tolerance`` of its current waypoint moves on to the next one
    as soon as that point is ``>= 2 r_s`` from every other robot's current
    goal (otherwise it waits there: a shared station works as a queue).
``LifelongMission``
    On arrival a robot gets a new task from a :class:`bvcnav.goals.TaskStream`;
    the run lasts ``duration_s``. Metrics: ``tasks_completed``,
    ``throughput_per_min``, ``mean_task_time_s``.
``GoalSwapMission``
    Unlabelled robots (interchangeable within a group): when a robot is
    flagged stuck, it and each Delaunay neighbour of its group swap goals if
    that lowers the sum of their squared distances to their goals (the local
    form of the CAPT objective, Turpin et al. 2014). Metric: ``goal_swaps``.

Missions compose: :class:`Missions` runs several in order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .goals import TaskStream

if TYPE_CHECKING:
    from .simulation import Simulator

__all__ = ["Mission", "WaypointMission", "LifelongMission", "GoalSwapMission", "Missions", "mission_of"]


class Mission:
    """Base class: :meth:`update` after every step; :meth:`done` ends the run."""

    def update(self, sim: Simulator) -> None:
        """Change goals after a step (default: nothing)."""

    def done(self, sim: Simulator) -> bool:
        """Whether the run may stop now (default: every robot at its goal)."""
        return bool(sim.reached.all())

    def metrics(self, sim: Simulator) -> dict:
        """Extra metrics for the result."""
        return {}

    def resize(self, carry: np.ndarray) -> None:
        """Robots joined or left: new row ``k`` was old row ``carry[k]`` (-1: a new robot)."""


def _free(goal: np.ndarray, goals: np.ndarray, row: int, need: float) -> bool:
    """Whether ``goal`` keeps ``need`` from every current goal but row ``row``'s."""
    others = np.delete(goals, row, axis=0)
    return len(others) == 0 or float(np.linalg.norm(others - goal, axis=1).min()) >= need


@dataclass
class WaypointMission(Mission):
    """Visit waypoints in order.

    Parameters
    ----------
    waypoints : list of (K_i, 2) arrays, m
        Robot ``i``'s points after its first goal (the scenario's goal is the
        first waypoint); rows follow the simulator's robots at construction.
    loop : bool or (N,) bool array
        After the last waypoint start again from the first (the scenario goal).

    Attributes
    ----------
    visits : list of list of (step, waypoint index)
        When each robot reached each waypoint.
    """

    waypoints: list
    loop: bool | np.ndarray = False
    visits: list = field(init=False)
    _next: np.ndarray = field(init=False)
    _route: list = field(init=False)
    _logged: np.ndarray = field(init=False)

    def start(self, sim: Simulator) -> None:
        """Bind to a simulator (called by :meth:`Simulator.run`)."""
        goals = np.asarray(sim.goals, dtype=float)
        if len(self.waypoints) != sim.n_robots:
            raise ValueError(f"waypoints: expected one list per robot ({sim.n_robots}), got {len(self.waypoints)}")
        self._route = [
            np.vstack([goals[i : i + 1], np.asarray(w, dtype=float).reshape(-1, 2)])
            for i, w in enumerate(self.waypoints)
        ]
        self._next = np.ones(sim.n_robots, dtype=np.int64)  # index into route of the goal after the current one
        self._loop = np.broadcast_to(np.asarray(self.loop, dtype=bool), (sim.n_robots,))
        self._logged = np.zeros(sim.n_robots, dtype=np.int64)  # route position of the last logged visit
        self.visits = [[] for _ in range(sim.n_robots)]

    def _finished(self, i: int) -> bool:
        return not bool(self._loop[i]) and bool(self._next[i] >= len(self._route[i]))

    def resize(self, carry: np.ndarray) -> None:
        if not hasattr(self, "_route"):
            return
        old = (self._route, self._next, self._loop, self.visits, self._logged)
        self._route = [old[0][c] if c >= 0 else np.zeros((1, 2)) for c in carry]
        self._next = np.array([old[1][c] if c >= 0 else 1 for c in carry], dtype=np.int64)  # new: no waypoints
        self._loop = np.array([old[2][c] if c >= 0 else False for c in carry], dtype=bool)
        self.visits = [old[3][c] if c >= 0 else [] for c in carry]
        self._logged = np.array([old[4][c] if c >= 0 else 0 for c in carry], dtype=np.int64)

    def update(self, sim: Simulator) -> None:
        if not hasattr(self, "_route"):
            self.start(sim)
        reached = np.flatnonzero(sim.reached)
        goals = np.array(sim.goals, dtype=float)
        need = 2 * sim.scenario.safety_radius
        rows, new = [], []
        for i in (int(r) for r in reached):
            m = len(self._route[i])
            if self._logged[i] != self._next[i]:  # first step at this point of the route (per lap)
                self.visits[i].append((sim.step_count, (int(self._next[i]) - 1) % m))
                self._logged[i] = self._next[i]
            if self._finished(i):
                continue
            nxt = self._route[i][int(self._next[i]) % m]
            if _free(nxt, goals, int(i), need):
                goals[i] = nxt
                rows.append(int(i))
                new.append(nxt)
                self._next[i] += 1
        if rows:
            sim.set_goals(np.array(new), robots=np.array(rows))

    def done(self, sim: Simulator) -> bool:
        if not hasattr(self, "_route"):
            self.start(sim)
        return bool(sim.reached.all() and all(self._finished(i) for i in range(sim.n_robots)))

    def metrics(self, sim: Simulator) -> dict:
        out: dict = {"waypoints_visited": int(sum(len(v) for v in self.visits))}
        if self._loop.any():
            # patrols never end: a run succeeds when every other route is done and nobody is stuck
            done = all(self._finished(i) or bool(self._loop[i]) for i in range(sim.n_robots))
            out["success"] = bool(done and not (sim.status == "stuck").any())
        return out


@dataclass
class LifelongMission(Mission):
    """A new task on every arrival, for ``duration_s`` seconds.

    Parameters
    ----------
    stream : TaskStream
    duration_s : float, s
    """

    stream: TaskStream
    duration_s: float
    completed: int = 0
    task_times: list = field(default_factory=list)
    _started: np.ndarray | None = None

    def update(self, sim: Simulator) -> None:
        if self._started is None:
            self._started = np.zeros(sim.n_robots)
        reached = np.flatnonzero(sim.reached)
        if len(reached) == 0:
            return
        t = sim.step_count * sim.scenario.dt
        self.completed += len(reached)
        self.task_times.extend((t - self._started[reached]).tolist())
        new = self.stream.next_goals(np.asarray(sim.goals), reached)
        sim.set_goals(new, robots=reached)
        self._started[reached] = t

    def done(self, sim: Simulator) -> bool:
        return sim.step_count * sim.scenario.dt >= self.duration_s - 1e-9

    def resize(self, carry: np.ndarray) -> None:
        if self._started is not None:
            self._started = np.where(carry >= 0, self._started[np.maximum(carry, 0)], 0.0)

    def metrics(self, sim: Simulator) -> dict:
        minutes = sim.step_count * sim.scenario.dt / 60.0
        return {
            "success": bool(self.done(sim)),  # the time budget ran out without a failure
            "tasks_completed": int(self.completed),
            "throughput_per_min": float(self.completed / minutes) if minutes > 0 else 0.0,
            "mean_task_time_s": float(np.mean(self.task_times)) if self.task_times else None,
        }


@dataclass
class GoalSwapMission(Mission):
    """Stuck unlabelled robots swap goals with a Delaunay neighbour when it helps.

    Parameters
    ----------
    group : (N,) int array
        Group of each robot; robots swap goals only within a group (-1: labelled, never).
    cooldown_steps : int
        A robot that swapped does not swap again for this many steps.
    """

    group: np.ndarray
    swaps: int = 0
    cooldown_steps: int = 10
    _last_swap: np.ndarray | None = None

    def resize(self, carry: np.ndarray) -> None:
        self.group = np.where(carry >= 0, np.asarray(self.group)[np.maximum(carry, 0)], -1)
        if self._last_swap is not None:
            self._last_swap = np.where(carry >= 0, self._last_swap[np.maximum(carry, 0)], -(10**9))

    def update(self, sim: Simulator) -> None:
        if self._last_swap is None or len(self._last_swap) != sim.n_robots:
            self._last_swap = np.full(sim.n_robots, -(10**9), dtype=np.int64)
        # a robot that just swapped gets time to use its new goal (no back-and-forth)
        rested = sim.step_count - self._last_swap >= self.cooldown_steps
        stuck = np.flatnonzero((sim.status == "stuck") & rested)
        if len(stuck) == 0:
            return
        cells = sim.cells
        ptr, idx = cells.neighbour_ptr, cells.neighbour_idx
        p = np.asarray(sim.positions)
        goals = np.array(sim.goals, dtype=float)
        group = np.asarray(self.group)
        changed: set[int] = set()
        for i in stuck:
            if group[i] < 0 or i in changed:
                continue
            for j in idx[ptr[i] : ptr[i + 1]]:
                j = int(j)
                if j >= len(p) or j == i or j in changed or group[j] != group[i] or not rested[j]:
                    continue
                now = np.sum((p[i] - goals[i]) ** 2) + np.sum((p[j] - goals[j]) ** 2)
                swapped = np.sum((p[i] - goals[j]) ** 2) + np.sum((p[j] - goals[i]) ** 2)
                if swapped < now - 1e-12:
                    pair = np.array([int(i), j])
                    changed.update(pair.tolist())
                    self._last_swap[pair] = sim.step_count  # swapped or not: not planned again at once
                    try:
                        sim.set_goals(goals[pair[::-1]], robots=pair)
                    except ValueError:  # a robot a baseline pushed off the free space has no route from there
                        break
                    goals[pair] = goals[pair[::-1]]
                    self.swaps += 1
                    break

    def metrics(self, sim: Simulator) -> dict:
        return {"goal_swaps": int(self.swaps)}


@dataclass
class Missions(Mission):
    """Several missions, updated in order; done when all are."""

    parts: list

    def update(self, sim: Simulator) -> None:
        for m in self.parts:
            m.update(sim)

    def done(self, sim: Simulator) -> bool:
        return all(m.done(sim) for m in self.parts)

    def metrics(self, sim: Simulator) -> dict:
        out: dict = {}
        for m in self.parts:
            out.update(m.metrics(sim))
        return out

    def resize(self, carry: np.ndarray) -> None:
        for m in self.parts:
            m.resize(carry)


def mission_of(scenario, world=None) -> Mission | None:
    """The mission a scenario asks for (waypoints, lifelong tasks, unlabelled swaps), or None."""
    parts: list[Mission] = []
    if scenario.waypoints is not None and any(len(w) for w in scenario.waypoints):
        parts.append(WaypointMission(list(scenario.waypoints), loop=np.asarray(scenario.loop)))
    if scenario.lifelong is not None:
        parts.append(LifelongMission(_task_stream(scenario, world), scenario.lifelong.duration_s))
    if scenario.assignment == "unlabelled":
        group = np.zeros(scenario.n_robots, dtype=np.int64) if scenario.group is None else np.asarray(scenario.group)
        if (group >= 0).any():
            parts.append(GoalSwapMission(group))
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else Missions(parts)


def _task_stream(scenario, world) -> TaskStream:
    """Tasks uniform in the workspace (its free space), or from the stations."""
    from .geometry.polygon import points_in_polygon
    from .world import World

    world = World(scenario) if world is None else world
    life = scenario.lifelong
    if world.model is not None:
        model = world.model
        inside = lambda q: ~model.violations(q)  # noqa: E731
        box_pts = np.concatenate(model.regions)
    elif world.polygon is not None:
        poly = world.polygon
        inside = lambda q: points_in_polygon(q, poly, 0.0)  # noqa: E731
        box_pts = poly
    else:
        inside = None
        box_pts = np.concatenate([scenario.starts, scenario.goals])
    box = None if life.stations is not None else np.array([box_pts.min(axis=0), box_pts.max(axis=0)])
    return TaskStream(scenario.safety_radius, box=box, stations=life.stations, seed=life.seed, inside=inside)
