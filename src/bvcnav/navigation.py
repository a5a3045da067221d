"""Navigation layer: which point each robot aims at this step.

Independent of the controller (geometric, MPC, ...): it only chooses target
points, never touches cells or buffers, so Lemma 1 / Theorem 1 of Zhou still
guarantee safety whatever it decides.

* **Two-phase navigation** (spec II-A, II-D): with a center region ``C``, a
  robot targets ``C``'s centre until ``||p - c|| <= r_center``, then its goal
  (sticky; robots starting inside C go straight to their goals).
* **Stall detection**: a robot not within ``goal_tolerance`` of its goal is
  *stalled* in a step where it moved less than ``stall_speed_fraction *
  max_speed * dt``. After ``stall_steps`` consecutive stalled steps it is
  flagged *stuck* (a deadlock).
* **No-progress (livelock) detection**: a robot whose distance to its
  nominal target has not improved by ``progress_tolerance`` for
  ``progress_window`` steps is flagged too, so oscillation without progress is
  caught like a standstill. A run that ends with such a robot reports it as
  ``deadlock``; other unfinished robots are ``timeout``.
* **Right-hand rule** (spec III, Zhou III-D): a stuck robot detours to its
  right for ``detour_steps`` steps: its target becomes its nominal target
  rotated clockwise about the robot by ``detour_angle_deg``. Every robot
  turns the same way, so two robots blocking each other slide past each
  other's right side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenarios.model import Scenario

__all__ = ["DeadlockOptions", "Navigator"]


@dataclass(frozen=True)
class DeadlockOptions:
    """Deadlock detection and resolution settings.

    Attributes
    ----------
    right_hand : bool
        Enable the right-hand-rule detour.
    stall_speed_fraction : float
        A step shorter than this fraction of ``max_speed * dt`` is a stall.
    stall_steps : int
        Consecutive stalled steps before a robot is flagged stuck.
    detour_steps : int
        Steps a flagged robot keeps its rightward target.
    detour_angle_deg : float
        Clockwise rotation of the target direction during a detour, degrees.
    progress_window : int
        Steps without progress after which a robot counts as deadlocked.
    progress_tolerance : float, m
        Improvement of the best distance to the nominal target that counts as
        progress.
    """

    right_hand: bool = True
    stall_speed_fraction: float = 0.1
    stall_steps: int = 10
    detour_steps: int = 10
    detour_angle_deg: float = 90.0
    progress_window: int = 50
    progress_tolerance: float = 1e-3

    def __post_init__(self):
        if self.stall_steps < 1 or self.detour_steps < 0:
            raise ValueError("deadlock: stall_steps must be >= 1 and detour_steps >= 0")
        if not 0 < self.stall_speed_fraction < 1:
            raise ValueError(f"deadlock.stall_speed_fraction: expected a number in (0, 1), got {self.stall_speed_fraction}")


class Navigator:
    """Per-robot navigation state for one run.

    Parameters
    ----------
    scenario : Scenario
    options : DeadlockOptions
    """

    def __init__(self, scenario: Scenario, options: DeadlockOptions):
        self.scenario = scenario
        self.options = options
        n = scenario.n_robots
        self.goal_phase = np.ones(n, dtype=bool)
        if scenario.center is not None:
            self.goal_phase = self._in_center(scenario.starts)
        self.stall_count = np.zeros(n, dtype=np.int64)
        self.detour_left = np.zeros(n, dtype=np.int64)
        self.ever_stuck = np.zeros(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)
        self.deadlock_events = 0
        self.step = 0
        self.best_distance = np.linalg.norm(scenario.starts - self.nominal_targets(), axis=1)
        self.last_progress = np.zeros(n, dtype=np.int64)
        a = np.deg2rad(options.detour_angle_deg)
        self._rot = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])  # clockwise

    def _in_center(self, positions: np.ndarray) -> np.ndarray:
        c = self.scenario.center
        return np.linalg.norm(positions - c.position, axis=1) <= c.radius

    def nominal_targets(self) -> np.ndarray:
        """(N, 2) the center (phase 1) or goal (phase 2) of each robot, m."""
        sc = self.scenario
        if sc.center is None:
            return np.asarray(sc.goals)
        return np.where(self.goal_phase[:, None], sc.goals, sc.center.position)

    def targets(self, positions: np.ndarray) -> np.ndarray:
        """(N, 2) target points for this step, m."""
        nominal = self.nominal_targets()
        detour = self.detour_left > 0
        if not detour.any():
            return nominal
        out = nominal.copy()
        rel = nominal[detour] - positions[detour]
        out[detour] = positions[detour] + rel @ self._rot.T
        return out

    def reached(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool, robots within goal_tolerance of their goals."""
        sc = self.scenario
        return np.linalg.norm(positions - sc.goals, axis=1) <= sc.goal_tolerance

    @property
    def stuck(self) -> np.ndarray:
        """(N,) bool, robots currently flagged stuck (standing still)."""
        return self.stall_count >= self.options.stall_steps

    @property
    def no_progress(self) -> np.ndarray:
        """(N,) bool, unfinished robots without progress for progress_window steps."""
        return (self.step - self.last_progress >= self.options.progress_window) & ~self._reached

    @property
    def flagged(self) -> np.ndarray:
        """(N,) bool, robots currently stuck or without progress."""
        return self.stuck | self.no_progress

    def final_status(self, positions: np.ndarray) -> np.ndarray:
        """(N,) str status at the end of a run: reached, deadlock or timeout."""
        reached = self.reached(positions)
        return np.where(reached, "reached", np.where(self.flagged, "deadlock", "timeout")).astype("<U8")

    def metrics(self) -> dict:
        """Deadlock metrics of the run so far (``deadlock_events``, ``robots_ever_stuck``)."""
        return {"deadlock_events": int(self.deadlock_events), "robots_ever_stuck": int(self.ever_stuck.sum())}

    def update(self, before: np.ndarray, after: np.ndarray) -> None:
        """Advance phases, stall counters and detours after one step.

        Parameters
        ----------
        before, after : (N, 2) arrays, m
            Positions at the start and end of the step.
        """
        sc = self.scenario
        opt = self.options
        self.step += 1
        self._reached = self.reached(after)
        if sc.center is not None:
            switched = self._in_center(after) & ~self.goal_phase
            self.goal_phase |= switched
            self.best_distance[switched] = np.inf
        dist = np.linalg.norm(after - self.nominal_targets(), axis=1)
        improved = dist < self.best_distance - opt.progress_tolerance
        self.best_distance = np.where(improved, dist, self.best_distance)
        self.last_progress = np.where(improved | self._reached, self.step, self.last_progress)
        was_flagged = self.flagged
        moved = np.linalg.norm(after - before, axis=1)
        stalled = (moved < opt.stall_speed_fraction * sc.max_speed * sc.dt) & ~self.reached(after)
        self.stall_count = np.where(stalled, self.stall_count + 1, 0)
        self.detour_left = np.maximum(self.detour_left - 1, 0)
        now_stuck = self.stuck
        flagged = self.flagged
        self.deadlock_events += int((flagged & ~was_flagged).sum())
        self.ever_stuck |= flagged
        if opt.right_hand:
            start = now_stuck & (self.detour_left == 0)
            self.detour_left[start] = opt.detour_steps
            # A detour gives the robot a fresh chance before it is flagged again.
            self.stall_count[start] = 0
