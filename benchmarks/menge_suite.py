"""Menge's core examples (:mod:`bvcnav.scenarios.menge`) with every BVC controller against ORCA.

Usage::

    python benchmarks/menge_suite.py                     # every scene, geometric / mpc / ilqr / orca
    python benchmarks/menge_suite.py --only menge_concave --controllers geometric orca
    python benchmarks/menge_suite.py --seeds 0 1 2       # seeded scenes (swap, concave) over seeds
    python benchmarks/menge_suite.py --only menge_maze --controllers geometric orca   # slow: not in the default set
    python benchmarks/menge_suite.py --build-times --repeat 3   # scene + roadmap build, numba kernel vs array form
    python benchmarks/menge_suite.py --build-times --no-array   # the same without the array form (minutes of it)

Each scene runs with the geometric, MPC and iLQR BVC controllers (default
:class:`bvcnav.DeadlockOptions`) and with ORCA (RVO2's C++ core through
``pyrvo``, ``controller="orca"``: it sees the scene's obstacles and the
workspace boundary as walls, deadlock resolution off, so it is plain ORCA
following the same roadmap waypoints) with Menge's own ORCA parameters of these
examples (``neighbor_dist`` 5 m, ``max_neighbors`` 10, ``tau`` 3 s, ``tauObst``
0.15 s; ``_port_suite.MENGE_ORCA``), keeping its CAPT goal slots as Menge's
agents keep their goals (the BVC runs swap goals between stuck robots,
:class:`bvcnav.missions.GoalSwapMission`). Columns: success (every robot arrived
within the time limit), makespan (s), makespan / ORCA's on the same scene and
seed, min over pairs of ``d_ij / (r_i + r_j)`` (>= 1 is collision-free),
collisions, workspace violations (steps with a disc centre outside the eroded
free space) and wall time. Exit status 1 when a BVC run fails or collides.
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
    machine,
    report,
    run_jobs,
    scenario_of,
    simulate_row,
)
from bvcnav import scenarios

CONTROLLERS = (*BVC_CONTROLLERS, "orca")
#: Scenes with a random draw (the others are fixed and take no seed).
SEEDED = {"menge_swap", "menge_concave"}
#: Scenes run only when named with --only (menge_maze: many minutes per controller).
SLOW = {"menge_maze"}


def run_one(job) -> dict:
    name, seed, controller = job
    sc = scenario_of(scenarios.MENGE_BUILTINS, name, seed)
    if controller == "orca" and sc.assignment == "unlabelled":
        # Menge's agents keep their goals: ORCA keeps the CAPT slots (no goal swaps between stuck robots,
        # which also fail once ORCA has pushed a robot off the free space: no route from there)
        sc = sc.replace(group=np.full(sc.n_robots, -1))
    return simulate_row(sc, name, seed, controller, MENGE_ORCA)


def _clear_route_caches() -> None:
    from bvcnav.navigation import routing

    routing._PLANS.clear()
    routing._ROADMAPS.clear()


def build_times(names, repeat: int, array: bool = True) -> str:
    """Median wall times of building each scene (validation builds its roadmaps) and then a
    :class:`bvcnav.Simulator` on it (the navigator's router, other options: the same roadmaps), s;
    the segment tests of :func:`bvcnav.geometry.convex.segments_clear` in the numba kernel against the
    array form (one scene build; ``array=False``: not timed, ``-``)."""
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
        n_obs = len(sc.obstacles or ())
        if not array:
            lines.append(f"| {name} | {n_obs} | {kernel:.2f} | {sim:.2f} | - | - |")
            continue
        _clear_route_caches()
        convex._KERNEL_SIZE = 10**18  # the array form everywhere
        try:
            t0 = time.perf_counter()
            gen()
            dense = time.perf_counter() - t0
        finally:
            convex._KERNEL_SIZE = size
        lines.append(f"| {name} | {n_obs} | {kernel:.2f} | {sim:.2f} | {dense:.1f} | {dense / kernel:.0f}x |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = common_arguments(__doc__, scenarios.MENGE_BUILTINS, CONTROLLERS)
    ap.set_defaults(controllers=list(CONTROLLERS))
    ap.add_argument("--build-times", action="store_true", help="only time building the scenes (see build_times)")
    ap.add_argument("--repeat", type=int, default=3, help="builds per scene for --build-times")
    ap.add_argument("--no-array", action="store_true", help="--build-times without the (slow) array form")
    args = ap.parse_args(argv)
    if args.build_times:
        names = args.only or ["menge_maze", "menge_stadium", "menge_bottleneck"]
        print(build_times(names, args.repeat, array=not args.no_array))
        print(f"\n{machine()}")
        return 0
    names = args.only or [k for k in scenarios.MENGE_BUILTINS if k not in SLOW]
    t0 = time.perf_counter()
    rows = run_jobs(run_one, jobs_of(names, SEEDED, args.seeds, args.controllers), args.workers)
    return report(rows, t0, {"orca": "ORCA"}, CONTROLLERS, prefix="menge_")


if __name__ == "__main__":
    raise SystemExit(main())
