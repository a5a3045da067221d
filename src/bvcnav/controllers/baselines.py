"""Baseline controllers to compare BVC against: ``orca``, ``cbf``, ``apf``, ``straight``.

Notation (all robots at once, single integrator ``p+ = p + u dt``):

* ``p`` (N, 2) positions, m; ``g`` (N, 2) current target points, m;
* ``r_s`` safety radius, ``D = 2 r_s`` the required separation, m;
* ``v_max`` maximum speed, m/s; ``dt`` step, s;
* the *goal-seeking velocity* ``u_goal_i = (g_i - p_i) / dt`` capped at
  ``v_max``: full speed toward the target, slowing in the last step so the robot
  stops on it (``u_goal`` below).

None of these controllers uses the buffered Voronoi cells (``uses_cells =
False``); the simulator still checks separation every step and counts every
collision. Each one can be wrapped by the BVC shield (``"NAME+shield"``, see
:mod:`bvcnav.controllers.shield`), which projects its next positions into the cells.

``straight``
    ``u = u_goal``; no avoidance at all (a negative control for the checks).
``apf``
    Artificial potential field: ``u = u_goal + k_rep sum_j (1/s_ij - 1/rho) / s_ij^2 n_ji``
    over neighbours with surface gap ``s_ij = ||p_i - p_j|| - D < rho``
    (``n_ji`` the unit vector from j to i), capped at ``v_max``.
``cbf``
    Control-barrier-function QP (the Robotarium safety certificate): with
    ``h_ij = ||p_i - p_j||^2 - D^2`` and ``dh_ij/dt = 2 (p_i - p_j)^T (u_i - u_j)``,
    solve one sparse QP over all robots::

        min  sum_i ||u_i - u_goal_i||^2
        s.t. -2 (p_i - p_j)^T (u_i - u_j) <= gamma h_ij    for pairs closer than `range`
             u_i in the regular octagon inscribed in the disc ||u|| <= v_max

    Discretisation: ``h`` is convex in ``p``, so one Euler step gives
    ``h(p+) >= h + dt dh/dt >= (1 - gamma dt) h``. For ``gamma dt <= 1`` and
    every pair that could meet within a step inside ``range``, the discrete step
    keeps ``h >= 0`` up to the solver tolerance (OSQP, ``eps = 1e-7`` here).
    Nothing is clipped afterwards; whatever the simulator measures is reported.
    If OSQP does not solve, the robots stop (``u = 0`` is always feasible in a
    collision-free configuration) and the step counts as solver failures.
``orca``
    Optimal reciprocal collision avoidance via RVO2's C++ core (``pyrvo``,
    optional extra ``bvcnav[orca]``). Agents get the scenario's radius
    ``r_s`` and ``v_max`` and the goal-seeking velocity as preferred velocity;
    a workspace polygon is added as an RVO2 bounding obstacle and static
    obstacles as RVO2 obstacles; the boundary of a union of regions is not
    modelled (the router's waypoints keep robots inside; any violation is
    counted). RVO2 computes in single precision.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .base import Controller, StepInput, StepOutput
from .orca_params import orca_defaults, wall_rings

__all__ = [
    "u_goal",
    "StraightController",
    "APFController",
    "CBFController",
    "ORCAController",
    "BASELINES",
]


def u_goal(positions: np.ndarray, targets: np.ndarray, max_speed, dt: float) -> np.ndarray:
    """Goal-seeking velocity of every robot.

    Parameters
    ----------
    positions, targets : (N, 2) arrays, m
    max_speed : float or (N,) array, m/s
    dt : float, s

    Returns
    -------
    (N, 2) array, m/s
        ``(targets - positions) / dt`` with its norm capped at ``max_speed``.
    """
    v = (targets - positions) / dt
    speed = np.linalg.norm(v, axis=1)
    scale = np.where(speed > max_speed, max_speed / np.maximum(speed, 1e-300), 1.0)
    return v * scale[:, None]


def _cap(v: np.ndarray, max_speed: float) -> np.ndarray:
    speed = np.linalg.norm(v, axis=1)
    scale = np.where(speed > max_speed, max_speed / np.maximum(speed, 1e-300), 1.0)
    return v * scale[:, None]


class StraightController(Controller):
    """Straight to the target at ``max_speed``; no collision avoidance."""

    name = "straight"
    uses_cells = False

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        speeds = sc.robot_speeds if len(inp.positions) == sc.n_robots else sc.max_speed
        return StepOutput(inp.positions + u_goal(inp.positions, inp.targets, speeds, sc.dt) * sc.dt)


class APFController(Controller):
    """Attractive goal velocity plus repulsion from neighbours, capped at ``max_speed``.

    Parameters
    ----------
    repulsion : float, m^3/s
        ``k_rep`` of the repulsive term.
    influence : float, m
        ``rho``: neighbours whose surface gap ``||p_i - p_j|| - 2 r_s`` is below
        this push robot ``i`` away.
    """

    name = "apf"
    uses_cells = False

    def __init__(self, repulsion: float = 0.05, influence: float = 1.0):
        self.repulsion = repulsion
        self.influence = influence

    def reset(self, scenario) -> None:
        super().reset(scenario)
        for key in ("repulsion", "influence"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
                raise ValueError(f"controller 'apf': option {key}: expected a number > 0, got {value!r}")

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        p = inp.positions
        sep = 2 * sc.safety_radius
        v = u_goal(p, inp.targets, sc.max_speed, sc.dt)
        pairs = cKDTree(p).query_pairs(sep + self.influence, output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d = p[i] - p[j]
            dist = np.linalg.norm(d, axis=1)
            gap = np.maximum(dist - sep, 1e-3)  # touching robots: a strong but finite push
            mag = self.repulsion * (1.0 / gap - 1.0 / self.influence) / gap**2
            mag = np.maximum(mag, 0.0)
            f = (mag / np.maximum(dist, 1e-12))[:, None] * d  # from j toward i
            rep = np.zeros_like(p)
            np.add.at(rep, i, f)
            np.add.at(rep, j, -f)
            v = v + rep
        return StepOutput(p + _cap(v, sc.max_speed) * sc.dt)


#: Unit normals of the regular octagon inscribed in the unit disc (per-robot speed limit).
_OCT = np.array([[np.cos(a), np.sin(a)] for a in np.arange(4) * np.pi / 4])


class CBFController(Controller):
    """CBF-QP safety filter on the goal-seeking velocity (see the module docstring).

    Parameters
    ----------
    gamma : float, 1/s, optional
        Class-K gain of ``dh/dt >= -gamma h``; default ``1 / dt`` (the largest
        value for which the Euler step keeps ``h >= 0``).
    range : float, m, optional
        Pairs closer than this get a constraint; default
        ``2 r_s + 2 v_max dt + 0.5`` (every pair that could meet in one step, plus slack).
    margin : float, m
        Extra separation in the barrier, ``h = ||p_i - p_j||^2 - (2 r_s + margin)^2``.
        The default 0 is the textbook barrier: OSQP's tolerance then leaves
        violations of ~1e-8 m, which the simulator counts; 1e-6 absorbs them.
    """

    name = "cbf"
    uses_cells = False

    def __init__(
        self,
        gamma: float | None = None,
        range: float | None = None,
        margin: float = 0.0,
    ):
        self.gamma = gamma
        self.range = range
        self.margin = margin

    def reset(self, scenario) -> None:
        super().reset(scenario)
        for key in ("gamma", "range"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0):
                raise ValueError(f"controller 'cbf': option {key}: expected a number > 0, got {value!r}")
        if isinstance(self.margin, bool) or not isinstance(self.margin, (int, float)) or self.margin < 0:
            raise ValueError(f"controller 'cbf': option margin: expected a number >= 0, got {self.margin!r}")
        sc = scenario
        self._gamma = 1.0 / sc.dt if self.gamma is None else float(self.gamma)
        self._range = (
            (2 * sc.safety_radius + 2 * sc.max_speed * sc.dt + 0.5) if self.range is None else float(self.range)
        )
        import osqp  # noqa: F401 (fail early)

    def step(self, inp: StepInput) -> StepOutput:
        import osqp

        sc = self.scenario
        p = inp.positions
        n = len(p)
        u0 = u_goal(p, inp.targets, sc.max_speed, sc.dt)
        pairs = cKDTree(p).query_pairs(self._range, output_type="ndarray")
        if len(pairs) == 0:
            return StepOutput(p + u0 * sc.dt)
        i, j = pairs[:, 0], pairs[:, 1]
        m = len(pairs)
        d = p[i] - p[j]
        h = (d**2).sum(axis=1) - (2 * sc.safety_radius + self.margin) ** 2
        # Pair rows: -2 d^T u_i + 2 d^T u_j <= gamma h.
        rows = np.repeat(np.arange(m), 4)
        cols = np.stack([2 * i, 2 * i + 1, 2 * j, 2 * j + 1], axis=1).ravel()
        vals = np.concatenate([-2 * d, 2 * d], axis=1).ravel()
        a_pair = sp.csc_matrix((vals, (rows, cols)), shape=(m, 2 * n))
        # Speed rows: |n_k . u_i| <= v_max cos(pi/8) for the 4 octagon normals.
        a_speed = sp.kron(sp.eye(n), sp.csc_matrix(_OCT), format="csc")
        vlim = sc.max_speed * np.cos(np.pi / 8)
        a = sp.vstack([a_pair, a_speed], format="csc")
        lower = np.concatenate([np.full(m, -np.inf), np.full(4 * n, -vlim)])
        upper = np.concatenate([self._gamma * h, np.full(4 * n, vlim)])
        solver = osqp.OSQP()
        solver.setup(
            P=sp.eye(2 * n, format="csc"),
            q=-u0.ravel(),
            A=a,
            l=lower,
            u=upper,
            eps_abs=1e-7,
            eps_rel=1e-7,
            polishing=True,
            verbose=False,
            max_iter=20000,
        )
        solver.warm_start(x=np.zeros(2 * n))
        res = solver.solve(raise_error=False)
        status = res.info.status_val
        ok = res.x is not None and np.all(np.isfinite(res.x)) and status in (1, 2)  # solved / solved inaccurate
        if not ok:
            return StepOutput(p.copy(), solver_failures=n)
        return StepOutput(p + res.x.reshape(n, 2) * sc.dt)


class ORCAController(Controller):
    """ORCA through RVO2's C++ core (``pyrvo``; ``pip install bvcnav[orca]``).

    Parameters
    ----------
    neighbor_dist : float, m, optional
        Agents within this distance are considered; default
        ``max(15 r_s, 2 v_max dt + 2 r_s)`` (:func:`.orca_params.orca_defaults`).
    time_horizon : float, s, optional
        Horizon of the velocity obstacles of other agents; default ``max(10 r_s / v_max, dt)``.
    time_horizon_obst : float, s, optional
        Horizon for the workspace walls; default ``max(5 r_s / v_max, dt)``.
    max_neighbors : int
        At most this many nearest agents are considered.

    The defaults are RVO2's 3 m, 2 s and 1 s at ``r_s = 0.2 m``, ``v_max = 1 m/s``
    and scale with the scene. In an ``erode = false`` scene RVO2's walls are
    moved ``r_s`` outward (:func:`.orca_params.wall_rings`): only the centre must
    stay in the free space, so a goal may lie on a wall.
    """

    name = "orca"
    uses_cells = False

    def __init__(
        self,
        neighbor_dist: float | None = None,
        time_horizon: float | None = None,
        time_horizon_obst: float | None = None,
        max_neighbors: int = 10,
    ):
        self.neighbor_dist = neighbor_dist
        self.time_horizon = time_horizon
        self.time_horizon_obst = time_horizon_obst
        self.max_neighbors = max_neighbors

    def reset(self, scenario) -> None:
        super().reset(scenario)
        try:
            import pyrvo
        except ImportError:
            raise ImportError("controller 'orca' needs the optional extra: pip install bvcnav[orca]") from None
        for key in ("neighbor_dist", "time_horizon", "time_horizon_obst"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0):
                raise ValueError(f"controller 'orca': option {key}: expected a number > 0, got {value!r}")
        if isinstance(self.max_neighbors, bool) or not isinstance(self.max_neighbors, int) or self.max_neighbors < 1:
            raise ValueError(
                f"controller 'orca': option max_neighbors: expected an integer >= 1, got {self.max_neighbors!r}"
            )
        sc = scenario
        # r_s of the scene (a mixed fleet may state safety_radius 0 and per-robot radii)
        rs = float(sc.safety_radius) if sc.safety_radius > 0 else float(np.min(sc.robot_radii))
        opts = orca_defaults(rs, sc.max_speed, sc.dt)
        opts.update({k: float(v) for k in opts if (v := getattr(self, k)) is not None})
        sim = pyrvo.RVOSimulator(
            sc.dt,
            opts["neighbor_dist"],
            int(self.max_neighbors),
            opts["time_horizon"],
            opts["time_horizon_obst"],
            sc.safety_radius,
            sc.max_speed,
        )
        for k, (x, y) in enumerate(sc.starts):
            sim.add_agent((float(x), float(y)))
            if sc.radii is not None or sc.speeds is not None:  # mixed fleets: RVO2's per-agent radius and speed
                sim.set_agent_radius(k, float(sc.robot_radii[k]))
                sim.set_agent_max_speed(k, float(sc.robot_speeds[k]))
        walls = False
        if not sc.erode and (sc.workspace is not None or sc.regions is not None or getattr(sc, "obstacles", None)):
            # centres-only free space: RVO2's walls one agent radius beyond it
            for ring in wall_rings(sc, float(np.min(sc.robot_radii))):
                sim.add_obstacle([(float(x), float(y)) for x, y in ring])
            walls = True
        elif sc.workspace is not None:
            # RVO2: vertices in clockwise order make a bounding ("negative") obstacle.
            sim.add_obstacle([(float(x), float(y)) for x, y in sc.workspace[::-1]])
            walls = True
        if sc.erode and sc.regions is not None:
            _add_region_walls(sim, sc.regions)
            walls = True
        for poly in (getattr(sc, "obstacles", None) or ()) if sc.erode else ():
            # Static obstacles are stored CCW, RVO2's order for a solid obstacle.
            sim.add_obstacle([(float(x), float(y)) for x, y in poly])
            walls = True
        if walls:
            sim.process_obstacles()
        self._sim = sim
        self._last: np.ndarray | None = None

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        sim = self._sim
        p = inp.positions
        pref = u_goal(p, inp.targets, sc.robot_speeds if len(p) == sc.n_robots else sc.max_speed, sc.dt)
        # RVO2 has no batch setter; the actual last velocity is fed back so a
        # wrapper (the shield) that changed the step is seen by ORCA.
        vel = np.zeros_like(p) if self._last is None else (p - self._last) / sc.dt
        for k in range(len(p)):
            sim.set_agent_position(k, (float(p[k, 0]), float(p[k, 1])))
            sim.set_agent_velocity(k, (float(vel[k, 0]), float(vel[k, 1])))
            sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))
        sim.do_step()
        # Apply RVO2's velocity in double precision from our own position.
        new_v = np.array([sim.get_agent_velocity(k).to_tuple() for k in range(len(p))], dtype=float)
        self._last = p.copy()
        return StepOutput(p + new_v * sc.dt)


def _add_region_walls(sim, regions) -> None:
    """Give RVO2 the walls of a workspace made of convex regions (their union's boundary).

    The union's outer rings become bounding obstacles (clockwise vertices) and its
    holes solid ones (counter-clockwise), so ORCA agents stay in the free space as
    BVC robots must (without walls they cut through the corners of a crossing). Each
    part of a disconnected union gets its own bounding ring (agents cannot cross between
    parts anyway).
    """
    try:
        from shapely.geometry import Polygon
        from shapely.geometry.polygon import orient
        from shapely.ops import unary_union
    except ImportError:
        raise ImportError(
            "controller 'orca' in a workspace of regions needs shapely: pip install bvcnav[orca]"
        ) from None

    free = unary_union([Polygon(np.asarray(r, dtype=float)) for r in regions])
    for part in getattr(free, "geoms", [free]):
        part = orient(part, 1.0)  # exterior counter-clockwise, holes clockwise
        outer = np.asarray(part.exterior.coords)[:-1]
        sim.add_obstacle([(float(x), float(y)) for x, y in outer[::-1]])
        for hole in part.interiors:
            ring = np.asarray(hole.coords)[:-1]
            sim.add_obstacle([(float(x), float(y)) for x, y in ring[::-1]])


#: Baseline controllers by name (registered by :mod:`bvcnav.controllers`).
BASELINES = {
    "straight": StraightController,
    "apf": APFController,
    "cbf": CBFController,
    "orca": ORCAController,
}


def _register() -> None:
    from . import register_controller
    from .shield import shielded

    for name, cls in BASELINES.items():
        register_controller(name, cls)
        register_controller(f"{name}+shield", shielded(cls))


_register()
