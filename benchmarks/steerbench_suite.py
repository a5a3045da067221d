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

import argparse
import multiprocessing as mp
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bvcnav import simulate
from bvcnav.scenarios import STEERBENCH_BUILTINS
from bvcnav.scenarios.steerbench import SEEDED
from liveness_suite import NO_RESOLUTION

CONTROLLERS = ("geometric", "mpc", "ilqr")
#: Menge's ORCA agent profile of the SteerBench scenes (``tauObst`` 0.1 s in doorwayTwoway).
MENGE_ORCA = dict(neighbor_dist=5.0, max_neighbors=10, time_horizon=3.0, time_horizon_obst=0.15)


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
    sc = STEERBENCH_BUILTINS[name](seed=seed) if seed is not None else STEERBENCH_BUILTINS[name]()
    t0 = time.perf_counter()
    if controller == "orca_menge":
        out = menge_orca_run(sc, orca_options(name))
        return {
            "name": name,
            "seed": seed,
            "controller": controller,
            "n": sc.n_robots,
            **out,
            "collisions": -1,
            "violations": -1,
            "wall_s": time.perf_counter() - t0,
        }
    if controller == "orca":
        res = simulate(sc, controller="orca", deadlock=NO_RESOLUTION, **orca_options(name))
    else:
        res = simulate(sc, controller=controller)
    m = res.metrics
    return {
        "name": name,
        "seed": seed,
        "controller": controller,
        "n": sc.n_robots,
        "success": bool(m["success"]),
        "reached": int(m["reached"]),
        "makespan": m["makespan_s"],
        "min_normalised": float(m["min_normalised_distance"]),
        "collisions": int(m["collisions"]),
        "violations": int(m["workspace_violations"]),
        "wall_s": time.perf_counter() - t0,
    }


def _f(x, fmt="{:.2f}") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def _ratio(r: dict, o: dict | None):
    if r["controller"].startswith("orca") or not (o and o["success"] and r["success"]):
        return None
    return r["makespan"] / o["makespan"]


def markdown(rows: list[dict]) -> str:
    orca = {(r["name"], r["seed"]): r for r in rows if r["controller"] == "orca"}
    menge = {(r["name"], r["seed"]): r for r in rows if r["controller"] == "orca_menge"}
    head = (
        "| scene | seed | N | controller | success | makespan s | makespan / ORCA (Menge) | makespan / ORCA (routes) "
        "| min d / (r_i + r_j) | collisions | workspace violations | wall s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    order = {c: k for k, c in enumerate((*CONTROLLERS, "orca", "orca_menge"))}
    for r in sorted(rows, key=lambda r: (r["name"], r["seed"], order.get(r["controller"], 9))):
        key = (r["name"], r["seed"])
        ok = "yes" if r["success"] else f"NO {r['reached']}/{r['n']}"
        unmeasured = r["collisions"] < 0
        seed = "-" if r["seed"] is None else r["seed"]
        lines.append(
            f"| {r['name'].removeprefix('steerbench_')} | {seed} | {r['n']} | {r['controller']} | {ok} "
            f"| {_f(r['makespan'], '{:.1f}')} | {_f(_ratio(r, menge.get(key)))} | {_f(_ratio(r, orca.get(key)))} "
            f"| {_f(r['min_normalised'], '{:.3f}')} | {'-' if unmeasured else r['collisions']} "
            f"| {'-' if unmeasured else r['violations']} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", choices=sorted(STEERBENCH_BUILTINS), help="scenes to run")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds of the displaced starts")
    ap.add_argument("--no-orca", action="store_true", help="skip the ORCA runs")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (at most 2)")
    args = ap.parse_args(argv)
    names = args.only or list(STEERBENCH_BUILTINS)
    labels = list(args.controllers) + ([] if args.no_orca else ["orca", "orca_menge"])
    seeds_of = {name: args.seeds if name in SEEDED else [None] for name in names}  # fixed scenes run once
    jobs = [(name, seed, c) for name in names for seed in seeds_of[name] for c in labels]
    t0 = time.perf_counter()
    if args.workers <= 1:
        rows = [run_one(j) for j in jobs]
    else:
        with mp.get_context("fork").Pool(min(args.workers, 2)) as pool:
            rows = pool.map(run_one, jobs, chunksize=1)
    print(markdown(rows))
    print(
        f"\nwall {time.perf_counter() - t0:.0f} s, {platform.processor() or platform.machine()}, "
        f"{mp.cpu_count()} cores, Python {sys.version.split()[0]}"
    )
    bvc = [r for r in rows if not r["controller"].startswith("orca")]
    return 0 if all(r["success"] and r["collisions"] == 0 and r["violations"] == 0 for r in bvc) else 1


if __name__ == "__main__":
    raise SystemExit(main())
