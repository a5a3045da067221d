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
from liveness_suite import NO_RESOLUTION

CONTROLLERS = ("geometric", "mpc", "ilqr")
#: Menge's ORCA agent profile of the SteerBench scenes (``tauObst`` 0.1 s in doorwayTwoway).
MENGE_ORCA = dict(neighbor_dist=5.0, max_neighbors=10, time_horizon=3.0, time_horizon_obst=0.15)


def orca_options(name: str) -> dict:
    opts = dict(MENGE_ORCA)
    if name == "steerbench_doorway_twoway":
        opts["time_horizon_obst"] = 0.1
    return opts


def run_one(job) -> dict:
    name, seed, controller = job
    sc = STEERBENCH_BUILTINS[name](seed=seed)
    t0 = time.perf_counter()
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


def markdown(rows: list[dict]) -> str:
    orca = {(r["name"], r["seed"]): r for r in rows if r["controller"] == "orca"}
    head = (
        "| scene | seed | N | controller | success | makespan s | makespan / ORCA | min d / (r_i + r_j) "
        "| collisions | workspace violations | wall s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    order = {c: k for k, c in enumerate((*CONTROLLERS, "orca"))}
    for r in sorted(rows, key=lambda r: (r["name"], r["seed"], order.get(r["controller"], 9))):
        o = orca.get((r["name"], r["seed"]))
        ratio = None
        if r["controller"] != "orca" and o and o["success"] and r["success"]:
            ratio = r["makespan"] / o["makespan"]
        ok = "yes" if r["success"] else f"NO {r['reached']}/{r['n']}"
        lines.append(
            f"| {r['name'].removeprefix('steerbench_')} | {r['seed']} | {r['n']} | {r['controller']} | {ok} "
            f"| {_f(r['makespan'], '{:.1f}')} | {_f(ratio)} | {_f(r['min_normalised'], '{:.3f}')} "
            f"| {r['collisions']} | {r['violations']} | {r['wall_s']:.1f} |"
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
    labels = list(args.controllers) + ([] if args.no_orca else ["orca"])
    jobs = [(name, seed, c) for name in names for seed in args.seeds for c in labels]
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
    bvc = [r for r in rows if r["controller"] != "orca"]
    return 0 if all(r["success"] and r["collisions"] == 0 and r["violations"] == 0 for r in bvc) else 1


if __name__ == "__main__":
    raise SystemExit(main())
