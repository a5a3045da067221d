"""Navigation in 3D: which point each robot aims at this step.

As in 2D (:mod:`bvcnav.navigation.navigator`) this layer only moves target
points, never the buffer, so Zhou et al.'s Theorem 1 keeps every robot safe
whatever it decides.

* **Two-phase navigation** (Guo & Zuo, II-A) through a center ball: a robot
  targets the ball's centre until it is inside, then its goal (sticky).
* **Detection**: a robot that moved less than ``stall_speed_fraction * v dt``
  for ``stall_steps`` consecutive steps is *stuck*; one whose best distance
  to its nominal target has not improved by ``progress_tolerance`` for
  ``progress_window`` steps has *no progress*. Either flags it.
* **Right-hand rule about the vertical** (Zhou III-D): a stuck robot aims for
  ``detour_steps`` steps at ``p + R (n - p)``, where ``R`` turns the heading
  ``u`` by ``detour_angle_deg`` towards its right ``w = u x e_z / |u x e_z|``
  (clockwise seen from above, as the 2D rule in the ground plane). A vertical
  heading has no right in that sense; it uses ``w = u x e_x``, so two robots
  meeting head-on vertically still turn opposite ways. Attempts escalate and
  alternate sides after ``flip_after`` failures, as in 2D.
* **Via points on a shell** (:mod:`bvcnav.space3d.via`, ``via_offset``): robots
  whose straight flights would meet ``via_min_crowd`` (at least 11: a shell
  at least one clearance in radius) or more robots within
  ``2 r_s + via_gap_steps * v dt`` at once first fly to a via point beside that
  crowd, spread over a sphere round it, then to their goal (open space or a
  box, without a center ball).
"""

from __future__ import annotations

import numpy as np

from ..navigation.navigator import DeadlockOptions

__all__ = ["Navigator3D", "right_of"]


def right_of(u: np.ndarray) -> np.ndarray:
    """(N, 3) unit "right" vector of each heading ``u`` (N, 3): ``u x e_z``, or ``u x e_x`` if vertical."""
    w = np.cross(u, np.array([0.0, 0.0, 1.0]))
    norm = np.linalg.norm(w, axis=1)
    vertical = norm < 1e-6 * np.maximum(np.linalg.norm(u, axis=1), 1e-300)
    if vertical.any():
        w[vertical] = np.cross(u[vertical], np.array([1.0, 0.0, 0.0]))
        norm[vertical] = np.linalg.norm(w[vertical], axis=1)
    return w / np.maximum(norm, 1e-300)[:, None]


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(((a - b) ** 2).sum(axis=-1))


class Navigator3D:
    """Per-robot navigation state of a 3D run.

    Parameters
    ----------
    scenario : Scenario3D
    options : DeadlockOptions
        The 2D settings; ``right_hand``, ``stall_*``, ``detour_*``,
        ``max_escalation``, ``flip_after``, ``progress_*``, ``via_offset``,
        ``via_gap_steps``, ``via_min_crowd`` are used.
    positions : (N, 3) array, m, optional
        Where the robots are (default the scenario's starts): via points are
        planned from here.
    """

    def __init__(self, scenario, options: DeadlockOptions, positions: np.ndarray | None = None):
        self.scenario = scenario
        self.options = options
        n = scenario.n_robots
        here = np.asarray(scenario.starts if positions is None else positions, dtype=float)
        #: (N, 3) via point of each robot, m (NaN: none); dropped once passed
        self.via = self._plan_via(here)
        self.goal_phase = np.ones(n, dtype=bool)
        if scenario.center is not None:
            self.goal_phase = self._in_center(scenario.starts)
        self.stall_count = np.zeros(n, dtype=np.int64)
        self.detour_left = np.zeros(n, dtype=np.int64)
        self.detour_side = np.ones(n, dtype=np.int64)
        self.attempts = np.zeros(n, dtype=np.int64)
        self.ever_stuck = np.zeros(n, dtype=bool)
        self.deadlock_events = 0
        self.step = 0
        self.best_distance = _distances(scenario.starts, self.nominal_targets())
        self.last_progress = np.zeros(n, dtype=np.int64)
        self._reached = np.zeros(n, dtype=bool)

    def _plan_via(self, positions: np.ndarray) -> np.ndarray:
        sc, opt = self.scenario, self.options
        n = len(positions)
        if not opt.via_offset or sc.center is not None:
            return np.full((n, 3), np.nan)
        from .via import via_points_3d

        clearance = 2 * sc.safety_radius + opt.via_gap_steps * sc.max_speed * sc.dt
        via = via_points_3d(positions, sc.goals, sc.max_speed, clearance, opt.via_min_crowd, downwash=sc.downwash)
        ws = sc.workspace_halfspaces
        if ws is not None:  # a via point must leave the robot room inside the workspace (unit rows)
            A, b = ws
            with np.errstate(invalid="ignore"):
                inside = (via @ A.T <= b - sc.safety_radius * max(sc.downwash, 1.0)).all(axis=1)
            via[~inside] = np.nan
        return via

    def _drop_passed_via(self, positions: np.ndarray) -> None:
        """Forget via points a robot has passed (beyond the plane through it normal to its heading)."""
        has = np.isfinite(self.via[:, 0])
        if not has.any():
            return
        sc = self.scenario
        idx = np.flatnonzero(has)
        u = sc.goals[idx] - self.via[idx]
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
        ahead = ((positions[idx] - self.via[idx]) * u).sum(axis=1) > -sc.max_speed * sc.dt
        self.via[idx[ahead]] = np.nan

    def _in_center(self, positions: np.ndarray) -> np.ndarray:
        c = self.scenario.center
        return _distances(positions, c.position) <= c.radius

    def nominal_targets(self) -> np.ndarray:
        """(N, 3) the center (phase 1) or the goal (phase 2) of each robot, m."""
        sc = self.scenario
        if sc.center is None:
            return np.asarray(sc.goals)
        return np.where(self.goal_phase[:, None], sc.goals, sc.center.position)

    def targets(self, positions: np.ndarray) -> np.ndarray:
        """(N, 3) target points for this step, m (detouring robots turned to their right)."""
        nominal = self.nominal_targets()
        self._drop_passed_via(positions)
        via = np.isfinite(self.via[:, 0])
        if via.any():
            nominal = np.where(via[:, None], self.via, nominal)
        detour = self.detour_left > 0
        if not detour.any():
            return nominal
        out = nominal.copy()
        rel = nominal[detour] - positions[detour]
        w = right_of(rel) * np.linalg.norm(rel, axis=1, keepdims=True) * self.detour_side[detour, None]
        a = np.deg2rad(self.options.detour_angle_deg)
        out[detour] = positions[detour] + np.cos(a) * rel + np.sin(a) * w
        return out

    def reached(self, positions: np.ndarray) -> np.ndarray:
        """(N,) bool, robots within goal_tolerance of their goals."""
        return _distances(positions, self.scenario.goals) <= self.scenario.goal_tolerance

    @property
    def stuck(self) -> np.ndarray:
        return self.stall_count >= self.options.stall_steps

    @property
    def flagged(self) -> np.ndarray:
        """(N,) bool, robots currently stuck or without progress."""
        no_progress = (self.step - self.last_progress >= self.options.progress_window) & ~self._reached
        return self.stuck | no_progress

    def final_status(self, positions: np.ndarray) -> np.ndarray:
        """(N,) str: reached, deadlock (flagged) or timeout."""
        reached = self.reached(positions)
        return np.where(reached, "reached", np.where(self.flagged, "deadlock", "timeout")).astype("<U8")

    def metrics(self) -> dict:
        return {"deadlock_events": int(self.deadlock_events), "robots_ever_stuck": int(self.ever_stuck.sum())}

    def update(self, before: np.ndarray, after: np.ndarray) -> None:
        """Advance phases, detection counters and detours after one step ((N, 3) positions, m)."""
        sc, opt = self.scenario, self.options
        was_flagged = self.flagged
        self.step += 1
        self._reached = self.reached(after)
        if sc.center is not None:
            switched = self._in_center(after) & ~self.goal_phase
            self.goal_phase |= switched
            self.best_distance[switched] = np.inf
        dist = _distances(after, self.nominal_targets())
        improved = dist < self.best_distance - opt.progress_tolerance_steps * sc.max_speed * sc.dt
        self.best_distance = np.where(improved, dist, self.best_distance)
        progressed = improved | self._reached
        self.last_progress = np.where(progressed, self.step, self.last_progress)
        self.attempts[progressed & (self.detour_left == 0)] = 0
        moved = _distances(after, before)
        stalled = (moved < opt.stall_speed_fraction * sc.max_speed * sc.dt) & ~self._reached
        self.stall_count = np.where(stalled, self.stall_count + 1, 0)
        self.detour_left = np.maximum(self.detour_left - 1, 0)
        flagged = self.flagged
        self.deadlock_events += int((flagged & ~was_flagged).sum())
        self.ever_stuck |= flagged
        if not opt.right_hand:
            return
        trigger = flagged if opt.resolve_livelock else self.stuck
        idx = np.flatnonzero(trigger & (self.detour_left == 0))
        if len(idx):
            self.stall_count[idx] = 0
            self.attempts[idx] += 1
            k = np.minimum(self.attempts[idx], opt.max_escalation)
            self.detour_left[idx] = max(opt.detour_steps, 1) * k
            if opt.flip_after > 0:
                self.detour_side[idx] = np.where(((self.attempts[idx] - 1) // opt.flip_after) % 2 == 0, 1, -1)
