"""SteerBench suite: Menge's nine SteerBench scenes with every BVC controller against ORCA.

Usage::

    python benchmarks/steerbench_suite.py                     # every scene, seed 0
    python benchmarks/steerbench_suite.py --seeds 0 1 2       # displaced starts drawn three ways
    python benchmarks/steerbench_suite.py --only steerbench_curves --controllers geometric

Every scene of :data:`bvcnav.scenarios.STEERBENCH_BUILTINS` (Menge's
``examples/core/steerbench``, see :mod:`bvcnav.scenarios.steerbench`) runs with
the geometric, MPC and iLQR BVC controllers (default
:class:`bvcnav.DeadlockOptions`) and with ORCA (RVO2's C++ core through
``pyrvo``, ``controller="orca"``, the scene's obstacles as RVO2 obstacles, the
navigation rules off as in ``liveness_suite.py``: plain ORCA following the same
waypoints) with Menge's ORCA parameters of the scene (``neighbor_dist`` 5 m,
``max_neighbors`` 10, ``tau`` 3 s, ``tauObst`` 0.15 s, 0.1 s in doorwayTwoway).

Columns: success (every robot arrived within the scene's tolerance before
``max_steps``); makespan (s, the last arrival); makespan / ORCA's on the same
scene and seed (where both succeed); the smallest ``d_ij / (r_i + r_j)`` over
the run (>= 1: no collision); collisions (pair-steps below ``r_i + r_j``);
workspace violations (robot-steps with the disc off the free space); wall time
of the run (s). The exit status is 0 when every BVC run succeeds with no
collision and no violation.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _port_suite import (
    BVC_CONTROLLERS,
    MENGE_ORCA,
    common_arguments,
    jobs_of,
    report,
    run_jobs,
    scenario_of,
    simulate_row,
)
from bvcnav.scenarios import STEERBENCH_BUILTINS
from bvcnav.scenarios.steerbench import SEEDED

CONTROLLERS = BVC_CONTROLLERS


def orca_options(name: str) -> dict:
    opts = dict(MENGE_ORCA)
    if name == "steerbench_doorway_twoway":
        opts["time_horizon_obst"] = 0.1
    return opts


def menge_orca_run(sc, opts: dict) -> dict:
    """ORCA as Menge runs the scene: RVO2 agents walk the shortest route at ``pref_speed`` and stop on arrival.

    Menge's behaviours send agents straight at their goal (``VelComponent type="goal"``) or along
    a roadmap (curves, oncomingObstacle); here every agent follows its shortest route on the
    router's roadmap without congestion weights (the straight line when it is clear), moving
    on within one radius of a roadmap corner and within ``goal_tolerance`` of the goal and of
    each waypoint (Menge's ``goal_reached`` distance), and stops (preferred velocity 0, Menge's final state)
    within ``goal_tolerance`` of its goal, then its waypoints.

    Returns
    -------
    dict with ``success``, ``reached``, ``makespan`` (s or None), ``min_normalised`` (min d_ij / 2 r)
    """
    import pyrvo

    from bvcnav.navigation.routing import Router

    r, v, dt = sc.safety_radius, sc.max_speed, sc.dt
    routes = Router(sc, congestion=0.0).routes if sc.obstacles else [g[None] for g in sc.goals]
    # moving on: within r at a roadmap corner, within the goal tolerance at the goal and each waypoint
    # (Menge's goal_reached distance of the state)
    switch = [np.r_[np.full(len(rt) - 1, r), sc.goal_tolerance] for rt in routes]
    if sc.waypoints is not None:
        switch = [np.r_[sw, np.full(len(w), sc.goal_tolerance)] for sw, w in zip(switch, sc.waypoints)]
        routes = [np.vstack([rt, w]) for rt, w in zip(routes, sc.waypoints)]
    ends = np.array([len(rt) - 1 for rt in routes])
    sim = pyrvo.RVOSimulator(
        dt, opts["neighbor_dist"], opts["max_neighbors"], opts["time_horizon"], opts["time_horizon_obst"], r, v
    )
    for x, y in sc.starts:
        sim.add_agent((float(x), float(y)))
    for poly in sc.obstacles or ():
        sim.add_obstacle([(float(x), float(y)) for x, y in poly])  # CCW: a solid RVO2 obstacle
    if sc.obstacles:
        sim.process_obstacles()
    n = sc.n_robots
    leg = np.zeros(n, dtype=np.int64)
    done = np.zeros(n, dtype=bool)
    min_d = np.inf
    makespan = None
    for t in range(1, sc.max_steps + 1):
        p = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)])
        target = np.array([routes[k][leg[k]] for k in range(n)])
        gap = np.linalg.norm(target - p, axis=1)
        is_last = leg == ends
        corner = ~is_last & (gap <= np.array([switch[k][leg[k]] for k in range(n)]))
        leg[corner] += 1
        arrived = is_last & (gap <= sc.goal_tolerance) & (leg == ends)
        # a waypoint reached within the tolerance: on to the next one (Menge's Walk -> Walk2)
        done |= arrived
        target = np.array([routes[k][leg[k]] for k in range(n)])
        d = target - p
        norm = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        pref = d * (np.minimum(norm, v * dt) / (dt * norm))[:, None]
        pref[done] = 0.0
        if done.all():
            makespan = (t - 1) * dt
            break
        for k in range(n):
            sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))
        sim.do_step()
        if n > 1:
            q = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)])
            dd = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(n, 1)]
            min_d = min(min_d, float(dd.min()) / (2 * r))
    return {"success": bool(done.all()), "reached": int(done.sum()), "makespan": makespan, "min_normalised": min_d}


def run_one(job) -> dict:
    name, seed, controller = job
    sc = scenario_of(STEERBENCH_BUILTINS, name, seed)
    if controller != "orca_menge":
        return simulate_row(sc, name, seed, controller, orca_options(name))
    t0 = time.perf_counter()
    out = menge_orca_run(sc, orca_options(name))
    wall = time.perf_counter() - t0
    # collisions and violations are not measured for Menge's ORCA run (-1)
    return {"name": name, "seed": seed, "controller": controller, "n": sc.n_robots, **out} | {
        "collisions": -1,
        "violations": -1,
        "wall_s": wall,
    }


def main(argv=None) -> int:
    ap = common_arguments(__doc__, STEERBENCH_BUILTINS, CONTROLLERS)
    ap.add_argument("--no-orca", action="store_true", help="skip the ORCA runs")
    args = ap.parse_args(argv)
    labels = list(args.controllers) + ([] if args.no_orca else ["orca", "orca_menge"])
    t0 = time.perf_counter()
    rows = run_jobs(run_one, jobs_of(args.only or list(STEERBENCH_BUILTINS), SEEDED, args.seeds, labels), args.workers)
    baselines = {"orca_menge": "ORCA (Menge)", "orca": "ORCA (routes)"}
    return report(rows, t0, baselines, (*CONTROLLERS, "orca", "orca_menge"), prefix="steerbench_")


if __name__ == "__main__":
    raise SystemExit(main())
