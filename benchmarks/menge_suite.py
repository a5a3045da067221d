"""Menge's core examples (:mod:`bvcnav.scenarios.menge`) with every BVC controller against ORCA.

Usage::

    python benchmarks/menge_suite.py                     # every scene, geometric / mpc / ilqr / orca
    python benchmarks/menge_suite.py --only menge_concave --controllers geometric orca
    python benchmarks/menge_suite.py --seeds 0 1 2       # seeded scenes (swap, concave) over seeds
    python benchmarks/menge_suite.py --only menge_maze --controllers geometric orca   # slow: not in the default set
    python benchmarks/menge_suite.py --build-times --repeat 3   # scene + roadmap build, numba kernel vs array form

Each scene runs with the geometric, MPC and iLQR BVC controllers (default
:class:`bvcnav.DeadlockOptions`) and with ORCA (RVO2's C++ core through
``pyrvo``, ``controller="orca"``: it sees the scene's obstacles and the
workspace boundary as walls, deadlock resolution off, so it is plain ORCA
following the same roadmap waypoints; its parameters in units of ``r_s`` and
``r_s / v`` as in ``liveness_suite.py``). Columns: success (every robot
arrived within the time limit), makespan (s), makespan / ORCA's on the same
scene, min over pairs of ``d_ij / (r_i + r_j)`` (>= 1 is collision-free),
collisions, workspace violations (steps with a disc centre outside the eroded
free space) and wall time. Exit status 1 when a BVC run fails or collides.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import sys
import time

from bvcnav import scenarios, simulate
from liveness_suite import NO_RESOLUTION, orca_options  # the script's directory is on sys.path

CONTROLLERS = ("geometric", "mpc", "ilqr", "orca")
#: Scenes with a random draw (the others are fixed and take no seed).
SEEDED = {"menge_swap", "menge_concave"}
#: Scenes run only when named with --only (menge_maze: a minute to build, many minutes per controller).
SLOW = {"menge_maze"}


def scenes(names, seeds) -> list:
    out = []
    for name in names:
        gen = scenarios.MENGE_BUILTINS[name]
        if name in SEEDED:
            out += [gen(seed=s).replace(name=f"{name}_s{s}") for s in seeds]
        else:
            out.append(gen())
    return out


def run_one(job) -> dict:
    sc, controller = job
    t0 = time.perf_counter()
    if controller == "orca":
        res = simulate(sc, controller="orca", deadlock=NO_RESOLUTION, **orca_options(sc.name, sc))
    else:
        res = simulate(sc, controller=controller)
    m = res.metrics
    return {
        "name": sc.name,
        "controller": controller,
        "n": sc.n_robots,
        "success": bool(m["success"]),
        "reached": int(m["reached"]),
        "makespan": m["makespan_s"] if m["success"] else None,
        "min_normalised": float(m["min_normalised_distance"]),
        "collisions": int(m["collisions"]),
        "violations": int(m["workspace_violations"]),
        "wall_s": time.perf_counter() - t0,
    }


def _f(x, fmt="{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def markdown(rows: list[dict]) -> str:
    orca = {r["name"]: r for r in rows if r["controller"] == "orca"}
    lines = [
        "| scene | controller | N | arrived | makespan (s) | / ORCA | min d/(r_i+r_j) "
        "| collisions | violations | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        o = orca.get(r["name"])
        ratio = r["makespan"] / o["makespan"] if r["makespan"] and o and o["makespan"] else None
        lines.append(
            f"| {r['name']} | {r['controller']} | {r['n']} | {r['reached']}/{r['n']} | {_f(r['makespan'], '{:.1f}')} "
            f"| {_f(ratio)} | {r['min_normalised']:.3f} | {r['collisions']} | {r['violations']} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def _clear_route_caches() -> None:
    from bvcnav.navigation import routing

    routing._PLANS.clear()
    routing._ROADMAPS.clear()


def build_times(names, repeat: int) -> str:
    """Median wall times of building each scene (validation builds its roadmaps) and then a
    :class:`bvcnav.Simulator` on it (the navigator's router, other options: the same roadmaps), s;
    the segment tests of :func:`bvcnav.geometry.convex.segments_clear` in the numba kernel against the
    array form (one scene build)."""
    from bvcnav import Simulator
    from bvcnav.geometry import convex

    Simulator(scenarios.MENGE_BUILTINS["menge_swap"](), "geometric")  # compile the kernels first
    lines = [
        "| scene | obstacles | scene (s, median) | + Simulator (s, median) | array form (s) | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for name in names:
        gen = scenarios.MENGE_BUILTINS[name]
        times, sims = [], []
        for _ in range(repeat):
            _clear_route_caches()
            t0 = time.perf_counter()
            sc = gen()
            t1 = time.perf_counter()
            Simulator(sc, "geometric")
            times.append(t1 - t0)
            sims.append(time.perf_counter() - t1)
        kernel, size = sorted(times)[len(times) // 2], convex._KERNEL_SIZE
        sim = sorted(sims)[len(sims) // 2]
        _clear_route_caches()
        convex._KERNEL_SIZE = 10**18  # the array form everywhere
        try:
            t0 = time.perf_counter()
            gen()
            array = time.perf_counter() - t0
        finally:
            convex._KERNEL_SIZE = size
        n_obs = len(sc.obstacles or ())
        lines.append(f"| {name} | {n_obs} | {kernel:.2f} | {sim:.2f} | {array:.1f} | {array / kernel:.0f}x |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", choices=sorted(scenarios.MENGE_BUILTINS), help="scenes to run")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds of the seeded scenes")
    ap.add_argument("--workers", type=int, default=1, help="worker processes (at most 2)")
    ap.add_argument("--build-times", action="store_true", help="only time building the scenes (see build_times)")
    ap.add_argument("--repeat", type=int, default=3, help="builds per scene for --build-times")
    args = ap.parse_args(argv)
    if args.build_times:
        print(build_times(args.only or ["menge_maze", "menge_stadium", "menge_bottleneck"], args.repeat))
        machine = platform.processor() or platform.machine()
        print(f"\n{machine}, {mp.cpu_count()} cores, Python {sys.version.split()[0]}")
        return 0
    scs = scenes(args.only or [k for k in scenarios.MENGE_BUILTINS if k not in SLOW], args.seeds)
    jobs = [(sc, c) for sc in scs for c in args.controllers]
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
