"""A geometric BVC controller for differential-drive (unicycle) robots.

Each step robot i aims at ``g*_i``, the point of its buffered Voronoi cell
closest to its target (Zhou et al. 2017, Algorithm 1), with a feedback law on
the heading error ``alpha = wrap(atan2(g* - p) - theta)``:

* ``|alpha| > turn_angle``: turn in place, ``v = 0``,
  ``omega = clip(alpha / dt, +-max_turn_rate)``;
* otherwise drive the circular arc tangent to the heading that passes through
  ``g*``: curvature ``kappa = 2 sin(alpha) / d``, length
  ``L = d alpha / sin(alpha)`` (``d = |g* - p|``), so ``v = min(v_max, L / dt)``,
  ``omega = kappa v``, both scaled down together if ``|omega| > max_turn_rate``
  (same arc, slower).

**Safety.** The step is accepted only if the whole swept arc lies in the
convex cell, tested exactly against every edge
(:func:`bvcnav.unicycle.arc_cell_violation`: endpoints and the point whose
tangent is parallel to the edge). Otherwise ``(v, omega)`` are scaled by
the largest ``tau`` in ``[0, 1]`` whose arc (a prefix of the nominal one)
is inside, found by bisection (inside-ness is monotone in ``tau``). Turning
in place never moves the centre, so a robot that cannot move safely, or has
an empty cell, turns or stops. Every point of every arc is then in the
robot's cell, so pairs stay ``>= 2 r_s`` apart at every instant of the step
(Lemma 1 of Zhou et al., applied along the arc).

Acceleration limits (optional) shape the nominal command; the safety scaling
may brake harder than ``max_accel`` (counted in ``diagnostics``): a hard
acceleration limit together with a hard cell constraint needs a stopping
distance, which one-step cells do not provide (Zhou et al., Sec. V).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..cells import checked_cells, closest_points
from ..scenarios.model import Scenario
from ..tolerances import INSIDE_TOL
from ..unicycle import UnicycleLimits, _chord, arc_violation_one, clip_commands, wrap_angle
from .base import Controller, StepInput, StepOutput

__all__ = ["DiffDriveController", "diffdrive_commands", "first_headings", "safe_arcs"]

#: Bisection steps on the arc scale: 2^-40 of one step's arc length.
_BISECTIONS = 40


@njit(cache=True)
def _safe_arcs_kernel(vertices, offsets, p, theta, v, w, dt, tol, out_p, out_theta, out_v, out_w):
    """Scale (v, w) per robot to the longest safe arc prefix; returns the number of robots shortened."""
    shortened = 0
    for i in range(p.shape[0]):
        a = offsets[i]
        k = offsets[i + 1] - a
        vi = v[i]
        wi = w[i]
        if k < 3:  # empty cell: only turning in place keeps the centre where it is
            vi = 0.0
        elif vi != 0.0:
            px = p[i, 0]
            py = p[i, 1]
            # never further out than the robot already is (rounding can leave it a hair outside)
            allowed = max(0.0, arc_violation_one(vertices, a, k, px, py, theta[i], 0.0, 0.0, dt))
            if arc_violation_one(vertices, a, k, px, py, theta[i], vi, wi, dt) > allowed:
                shortened += 1
                if allowed > tol:
                    vi = 0.0  # the robot itself is outside (a measured position): turn only
                else:
                    lo = 0.0
                    hi = 1.0
                    for _ in range(_BISECTIONS):
                        mid = 0.5 * (lo + hi)
                        if arc_violation_one(vertices, a, k, px, py, theta[i], mid * vi, mid * wi, dt) <= allowed:
                            lo = mid
                        else:
                            hi = mid
                    vi *= lo
                    wi *= lo
        dx, dy = _chord(theta[i], vi, wi, dt)
        out_p[i, 0] = p[i, 0] + dx
        out_p[i, 1] = p[i, 1] + dy
        out_theta[i] = theta[i] + wi * dt
        out_v[i] = vi
        out_w[i] = wi
    return shortened


def safe_arcs(cells, positions, headings, v, omega, dt: float):
    """Shorten each robot's arc until all of it lies in its cell, then integrate it exactly.

    Parameters
    ----------
    cells : Cells
        Cells of ``positions``.
    positions : (N, 2) array_like, m
    headings : (N,) array_like, rad
    v, omega : (N,) array_like, m/s and rad/s
        Wanted commands (already within the robot's limits).
    dt : float, s

    Returns
    -------
    positions : (N, 2) float64 array, m
    headings : (N,) float64 array, rad, in ``[-pi, pi)``
    v, omega : (N,) float64 arrays, the executed commands
    shortened : int
        Robots whose arc was shortened.
    """
    from ..unicycle import _as_vector
    from ..validation import as_points

    p = as_points(positions, "positions")
    n = len(p)
    vertices, offsets = checked_cells(cells, "cells", n)
    th = _as_vector(headings, "headings", n)
    vv = _as_vector(v, "v", n)
    ww = _as_vector(omega, "omega", n)
    out_p, out_th, out_v, out_w = np.empty_like(p), np.empty(n), np.empty(n), np.empty(n)
    k = _safe_arcs_kernel(vertices, offsets, p, th, vv, ww, float(dt), INSIDE_TOL, out_p, out_th, out_v, out_w)
    return out_p, wrap_angle(out_th), out_v, out_w, int(k)


def diffdrive_commands(positions, headings, aims, limits: UnicycleLimits, dt: float, turn_angle: float):
    """The feedback law (module docstring): commands toward ``aims``, within the speed and turn limits.

    Parameters
    ----------
    positions : (N, 2) array, m
    headings : (N,) array, rad
    aims : (N, 2) array, m
        Points to drive to (the closest points of the cells to the targets).
    limits : UnicycleLimits
    dt : float, s
    turn_angle : float, rad
        Heading errors larger than this turn in place.

    Returns
    -------
    v, omega : (N,) float64 arrays, m/s and rad/s
    """
    e = np.asarray(aims, dtype=float) - np.asarray(positions, dtype=float)
    d = np.hypot(e[:, 0], e[:, 1])
    alpha = wrap_angle(np.arctan2(e[:, 1], e[:, 0]) - np.asarray(headings, dtype=float))
    vmax = np.broadcast_to(np.asarray(limits.max_speed, dtype=float), d.shape)
    wmax = float(limits.max_turn_rate)
    sin_a = np.sin(alpha)
    small = np.abs(alpha) < 1e-6
    length = np.where(small, d, d * alpha / np.where(small, 1.0, sin_a))  # arc length to the aim
    v = np.minimum(vmax, length / dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(d > 0, 2.0 * sin_a / np.where(d > 0, d, 1.0) * v, 0.0)
    over = np.abs(w) > wmax
    scale = np.where(over, wmax / np.where(over, np.abs(w), 1.0), 1.0)
    v, w = v * scale, w * scale
    turn = np.abs(alpha) > turn_angle
    v = np.where(turn, 0.0, v)
    w = np.where(turn, np.clip(alpha / dt, -wmax, wmax), w)
    # at the aim (to rounding of the step): stand still
    still = d <= 1e-12 * np.maximum(1.0, np.abs(np.asarray(positions, dtype=float)).max(axis=1))
    return np.where(still, 0.0, v), np.where(still, 0.0, w)


def first_headings(scenario: Scenario) -> np.ndarray:
    """(N,) rad: ``[[robots]] heading`` where given, else facing each robot's first navigation target."""
    from ..navigation import DeadlockOptions, Navigator
    from ..world import World

    starts = np.asarray(scenario.starts, dtype=float)
    targets = Navigator(scenario, DeadlockOptions(), world=World(scenario)).targets(starts)
    e = np.asarray(targets, dtype=float) - starts
    facing = np.arctan2(e[:, 1], e[:, 0])
    given = getattr(scenario, "headings", None)
    if given is not None:
        g = np.asarray(given, dtype=float)
        facing = np.where(np.isnan(g), facing, g)
    return wrap_angle(facing)


class DiffDriveController(Controller):
    """Geometric BVC controller for differential-drive robots (module docstring).

    Parameters
    ----------
    max_turn_rate : float, optional
        rad/s; default the scenario's ``max_turn_rate``.
    turn_angle : float
        rad in ``(0, pi/2)``; heading errors above it turn in place (default pi/8: measured
        best of pi/16..1.4 rad on the intersection, the 100-robot circle and random(50) crowds).
    max_accel, max_turn_accel : float, optional
        m/s^2 and rad/s^2 limits on the nominal command (None: unlimited).

    Attributes
    ----------
    headings : (N,) float array, rad
        Current heading of every robot (set it to feed measured headings).
    v, omega : (N,) float arrays
        Last executed commands.
    """

    name = "diffdrive"
    uses_cells = True

    def __init__(
        self,
        max_turn_rate: float | None = None,
        turn_angle: float = math.pi / 8,
        max_accel: float | None = None,
        max_turn_accel: float | None = None,
    ):
        limits = {"max_turn_rate": max_turn_rate, "max_accel": max_accel, "max_turn_accel": max_turn_accel}
        for key, val in limits.items():
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{key}: expected a number > 0, got {val!r}")
        if not (isinstance(turn_angle, (int, float)) and 0 < turn_angle < math.pi / 2):
            raise ValueError(f"turn_angle: expected a number in (0, pi/2) rad, got {turn_angle!r}")
        self.max_turn_rate = max_turn_rate
        self.turn_angle = float(turn_angle)
        self.max_accel = max_accel
        self.max_turn_accel = max_turn_accel
        self.headings: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # positions, headings when last stepped

    def reset(self, scenario: Scenario) -> None:
        super().reset(scenario)
        turn = self.max_turn_rate
        if turn is None:
            turn = getattr(scenario, "max_turn_rate", None) or default_turn_rate(scenario)
        self.limits = UnicycleLimits(scenario.robot_speeds, float(turn), self.max_accel, self.max_turn_accel)
        h = first_headings(scenario)
        if self._last is not None:  # the fleet changed: robots still where they were keep their headings
            where = {tuple(q): t for q, t in zip(*self._last)}
            h = np.array([where.get(tuple(q), t) for q, t in zip(np.asarray(scenario.starts).tolist(), h)])
        self.headings = h
        self.v = np.zeros(scenario.n_robots)
        self.omega = np.zeros(scenario.n_robots)
        self.diagnostics.shortened = 0  # type: ignore[attr-defined]
        self.diagnostics.accel_overrides = 0  # type: ignore[attr-defined]

    def step(self, inp: StepInput) -> StepOutput:
        cells = self.cells_of(inp)
        assert self.headings is not None
        sc = self.scenario
        p = np.asarray(inp.positions, dtype=float)
        aims, _ = closest_points(cells, inp.targets)
        aims = np.where(np.isfinite(aims), aims, p)  # empty cells: no aim
        v, w = diffdrive_commands(p, self.headings, aims, self.limits, sc.dt, self.turn_angle)
        v, w = clip_commands(v, w, self.limits, sc.dt, self.v, self.omega)
        nxt, th, v1, w1, k = safe_arcs(cells, p, self.headings, v, w, sc.dt)
        if self.max_accel is not None:
            self.diagnostics.accel_overrides += int(  # type: ignore[attr-defined]
                np.count_nonzero(v1 < self.v - self.max_accel * sc.dt - 1e-12)
            )
        self.diagnostics.shortened += k  # type: ignore[attr-defined]
        self.headings, self.v, self.omega = th, v1, w1
        self._last = (nxt, th)
        return StepOutput(nxt, headings=th.copy())


def default_turn_rate(scenario: Scenario) -> float:
    """``max_speed / safety_radius`` rad/s: wheels at the rim of a disc of radius ``r_s``.

    (Without a radius: one half turn per step, ``pi / dt``.)
    """
    rs = scenario.safety_radius
    return float(scenario.max_speed / rs) if rs > 0 else math.pi / scenario.dt
