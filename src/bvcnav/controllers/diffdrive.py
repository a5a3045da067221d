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

Acceleration limits (optional) hold for every executed command: with
``max_accel`` the speed is capped at ``max_accel dt`` so that a stop (the
shortest shortening) is always one step away; one-step cells give no room for
a longer braking manoeuvre (Zhou et al., Sec. V: stopping distances can make
collisions unavoidable). With ``max_turn_accel`` the turn rate is first
limited, then only the speed is scaled (the arc shrunk about the robot's
position: still monotone, still inside).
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

__all__ = ["DiffDriveController", "diffdrive_commands", "first_headings", "safe_arcs", "scenario_limits"]

#: Bisection steps on the arc scale: 2^-40 of one step's arc length.
_BISECTIONS = 40
#: An arc shortened below this fraction of the wanted one counts as blocked by the heading
#: (the navigator's default stall fraction: such a step would count as a stall).
BLOCKED_FRACTION = 0.1


@njit(cache=True)
def _safe_arcs_kernel(vertices, offsets, p, theta, v, w, dt, tol, scale_turn, out_p, out_theta, out_v, out_w):
    """Scale (v, w) per robot to the longest safe arc; returns the number of robots shortened.

    ``scale_turn``: scale ``(v, w)`` together (a prefix of the arc); else scale
    ``v`` only (the arc shrunk about the robot's position, same heading change).
    """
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
                        wm = mid * wi if scale_turn else wi
                        if arc_violation_one(vertices, a, k, px, py, theta[i], mid * vi, wm, dt) <= allowed:
                            lo = mid
                        else:
                            hi = mid
                    vi *= lo
                    if scale_turn:
                        wi *= lo
        dx, dy = _chord(theta[i], vi, wi, dt)
        out_p[i, 0] = p[i, 0] + dx
        out_p[i, 1] = p[i, 1] + dy
        out_theta[i] = theta[i] + wi * dt
        out_v[i] = vi
        out_w[i] = wi
    return shortened


def safe_arcs(cells, positions, headings, v, omega, dt: float, scale_turn: bool = True):
    """Shorten each robot's arc until all of it lies in its cell, then integrate it exactly.

    Both ways of shortening are monotone, so a bisection finds the longest
    safe one: scaling ``(v, omega)`` together gives a prefix of the arc;
    scaling ``v`` alone shrinks the whole arc about the robot's position
    (``dp(s; c v, omega) = c dp(s; v, omega)``), and a convex cell containing
    the position and the arc contains the shrunk arc.

    Parameters
    ----------
    cells : Cells
        Cells of ``positions``.
    positions : (N, 2) array_like, m
    headings : (N,) array_like, rad
    v, omega : (N,) array_like, m/s and rad/s
        Wanted commands (already within the robot's limits).
    dt : float, s
    scale_turn : bool
        Shorten by scaling ``(v, omega)`` together (default), or ``v`` only
        (keeps ``omega``, so a turn-acceleration limit met by ``omega`` stays met).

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
    k = _safe_arcs_kernel(
        vertices, offsets, p, th, vv, ww, float(dt), INSIDE_TOL, bool(scale_turn), out_p, out_th, out_v, out_w
    )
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
    vmax = np.broadcast_to(np.asarray(limits.speed_cap(dt), dtype=float), d.shape)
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
    spin = alpha / dt
    if limits.max_turn_accel is not None:  # slow enough to stop turning at the heading: |w| <= sqrt(2 a |alpha|)
        spin = np.sign(alpha) * np.minimum(np.abs(spin), np.sqrt(2.0 * limits.max_turn_accel * np.abs(alpha)))
    w = np.where(turn, np.clip(spin, -wmax, wmax), w)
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
        m/s^2 and rad/s^2 acceleration limits; default the scenario's
        ``max_acceleration`` / ``max_turn_acceleration`` (None there: unlimited).
        With ``max_accel`` the speed is capped at ``max_accel dt`` (a stop is one
        step away, :meth:`~bvcnav.unicycle.UnicycleLimits.speed_cap`); with
        ``max_turn_accel`` an unsafe arc is shortened by its speed only, keeping
        ``omega``. Both limits then hold for every executed command.
    turn_when_blocked : bool
        A robot whose arc is cut below :data:`BLOCKED_FRACTION` of itself (it sits on
        its cell's boundary facing out) turns in place toward its aim instead of
        creeping (default True; ``diagnostics.heading_turns`` counts them).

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
        turn_when_blocked: bool = True,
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
        if not isinstance(turn_when_blocked, bool):
            raise ValueError(f"turn_when_blocked: expected true or false, got {turn_when_blocked!r}")
        self.turn_when_blocked = turn_when_blocked
        self.headings: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None  # positions, headings when last stepped

    def reset(self, scenario: Scenario) -> None:
        super().reset(scenario)
        self.limits = scenario_limits(scenario, self.max_turn_rate, self.max_accel, self.max_turn_accel)
        h = first_headings(scenario)
        if self._last is not None:  # the fleet changed: robots still where they were keep their headings
            where = {tuple(q): t for q, t in zip(*self._last)}
            h = np.array([where.get(tuple(q), t) for q, t in zip(np.asarray(scenario.starts).tolist(), h)])
        self.headings = h
        self.v = np.zeros(scenario.n_robots)
        self.omega = np.zeros(scenario.n_robots)
        self.diagnostics.shortened = 0  # type: ignore[attr-defined]
        self.diagnostics.heading_turns = 0  # type: ignore[attr-defined]

    def geometric_arcs(self, cells, positions, headings, aims, v_prev, omega_prev):
        """One step of the feedback law toward ``aims``, within the limits, shortened into the cells.

        Parameters
        ----------
        cells : Cells
        positions, aims : (N, 2) arrays, m
        headings, v_prev, omega_prev : (N,) arrays (rad, m/s, rad/s)

        Returns
        -------
        positions, headings, v, omega, shortened : as :func:`safe_arcs`
        """
        dt = self.scenario.dt
        v, w = diffdrive_commands(positions, headings, aims, self.limits, dt, self.turn_angle)
        v, w = clip_commands(v, w, self.limits, dt, v_prev, omega_prev)
        nxt, th, v1, w1, k = safe_arcs(cells, positions, headings, v, w, dt, self.limits.max_turn_accel is None)
        # Blocked by its heading: an arc cut to under BLOCKED_FRACTION of itself (the robot sits on
        # its cell's boundary facing out) turns in place toward the aim instead; the straight
        # segment to the aim lies in the convex cell, so the robot can drive once it faces it.
        blocked = (v > 0) & (v1 < BLOCKED_FRACTION * v)
        if self.turn_when_blocked and blocked.any():
            p = np.asarray(positions, dtype=float)
            e = np.asarray(aims, dtype=float) - p
            alpha = wrap_angle(np.arctan2(e[:, 1], e[:, 0]) - headings)
            _, turn = clip_commands(np.zeros_like(alpha), alpha / dt, self.limits, dt, v_prev, omega_prev)
            v1, w1 = np.where(blocked, 0.0, v1), np.where(blocked, turn, w1)
            nxt = np.where(blocked[:, None], p, nxt)
            th = np.where(blocked, wrap_angle(np.asarray(headings, dtype=float) + turn * dt), th)
            self.diagnostics.heading_turns += int(blocked.sum())
        return nxt, th, v1, w1, k

    def step(self, inp: StepInput) -> StepOutput:
        cells = self.cells_of(inp)
        assert self.headings is not None
        p = np.asarray(inp.positions, dtype=float)
        aims, _ = closest_points(cells, inp.targets)
        aims = np.where(np.isfinite(aims), aims, p)  # empty cells: no aim
        nxt, th, v1, w1, k = self.geometric_arcs(cells, p, self.headings, aims, self.v, self.omega)
        self.diagnostics.shortened += k  # type: ignore[attr-defined]
        self.headings, self.v, self.omega = th, v1, w1
        self._last = (nxt, th)
        return StepOutput(nxt, headings=th.copy())


def scenario_limits(scenario: Scenario, max_turn_rate=None, max_accel=None, max_turn_accel=None) -> UnicycleLimits:
    """The robots' :class:`~bvcnav.unicycle.UnicycleLimits`: the given values, else the scenario's, else defaults."""
    turn = max_turn_rate
    if turn is None:
        turn = getattr(scenario, "max_turn_rate", None) or default_turn_rate(scenario)
    acc = max_accel if max_accel is not None else getattr(scenario, "max_acceleration", None)
    tacc = max_turn_accel if max_turn_accel is not None else getattr(scenario, "max_turn_acceleration", None)
    return UnicycleLimits(scenario.robot_speeds, float(turn), acc, tacc)


def default_turn_rate(scenario: Scenario) -> float:
    """``max_speed / safety_radius`` rad/s: wheels at the rim of a disc of radius ``r_s``.

    (Without a radius: one half turn per step, ``pi / dt``.)
    """
    rs = scenario.safety_radius
    return float(scenario.max_speed / rs) if rs > 0 else math.pi / scenario.dt
