"""Benchmark of the 3D buffered cells and controllers.

Part 1, step time (cells + geometric) at N = 100, 1,000, 10,000 robots: a
jittered cubic grid (spacing 1 m = 5 r_s, jitter +-0.2 m), each robot aiming
at its mirror image through the centre. Split into the neighbour search
(Qhull's 3D Delaunay), building the half-spaces, and the closest-point QP +
capped step; median of ``--repeats`` runs. Baseline in the same run: the 2D
step (``compute_cells`` with Qhull neighbours + ``geometric_step``) on the same
number of robots on a jittered square grid; all timed in turns.

Part 2, the sphere swap of 1,000 robots (geometric) to success: steps,
makespan, minimum (scaled) distance, collisions, wall time.

Part 3, a table of the built-ins for geometric and mpc: success, makespan,
minimum distance, collisions, path-length ratio, mean step time.

Run::

    python benchmarks/step3d_bench.py                 # all parts (several minutes)
    python benchmarks/step3d_bench.py --quick         # N <= 1,000, no sphere-1000 run
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bvcnav.space3d import builtin, simulate_3d
from bvcnav.space3d.cells import buffered_cells_3d
from bvcnav.space3d.geometric import geometric_step_3d
from bvcnav.space3d.neighbours import voronoi_neighbours_3d

R = 0.2


def _grid(n: int, dim: int, seed: int = 0) -> np.ndarray:
    side = int(np.ceil(n ** (1 / dim)))
    axes = [np.arange(side, dtype=float)] * dim
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)[:n]
    return g + np.random.default_rng(seed).uniform(-0.2, 0.2, g.shape)


def _interleaved_medians(fns: dict, repeats: int) -> dict:
    """Median wall time (s) of each function, timed in turns (A B C A B C ...) so load spikes hit all alike."""
    times: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def step_times(sizes, repeats: int) -> list[dict]:
    from bvcnav import compute_cells
    from bvcnav.controllers.geometric import geometric_step

    rows = []
    # warm up the kernels (numba compile / cache load) outside the timing
    w = _grid(64, 3)
    geometric_step_3d(buffered_cells_3d(w, R), w[::-1], 0.2)
    w2 = _grid(64, 2)
    geometric_step(compute_cells(w2, R), w2, w2[::-1], 0.2)
    for n in sizes:
        p = _grid(n, 3)
        targets = 2 * p.mean(axis=0) - p
        graph = voronoi_neighbours_3d(p)
        cells = buffered_cells_3d(p, R, neighbour_graph=graph)
        nxt, held = geometric_step_3d(cells, targets, 0.2)
        q = _grid(n, 2)
        tq = 2 * q.mean(axis=0) - q
        med = _interleaved_medians(
            {
                "nb": lambda p=p: voronoi_neighbours_3d(p),
                "hs": lambda p=p, g=graph: buffered_cells_3d(p, R, neighbour_graph=g),
                "qp": lambda c=cells, t=targets: geometric_step_3d(c, t, 0.2),
                "all": lambda p=p, t=targets: geometric_step_3d(buffered_cells_3d(p, R), t, 0.2),
                "2d": lambda q=q, t=tq: geometric_step(compute_cells(q, R, neighbours="qhull"), q, t, 0.2),
            },
            repeats,
        )
        t_nb, t_hs, t_qp, t_all, t_2d = (med[k] for k in ("nb", "hs", "qp", "all", "2d"))
        rows.append(
            {
                "N": n,
                "neighbours_ms": t_nb * 1e3,
                "halfspaces_ms": t_hs * 1e3,
                "qp_step_ms": t_qp * 1e3,
                "step_3d_ms": t_all * 1e3,
                "step_2d_ms": t_2d * 1e3,
                "ratio_3d_2d": t_all / t_2d,
                "mean_faces": float(np.diff(cells.ptr).mean()),
                "held": held,
                "inside": bool(cells.violation(nxt).max() <= 1e-9),
            }
        )
        print(rows[-1], flush=True)
    return rows


def _run(sc, controller: str) -> dict:
    t0 = time.perf_counter()
    r = simulate_3d(sc, controller)
    m = r.metrics
    return {
        "scenario": f"{sc.name}({sc.n_robots}, c={sc.downwash:g})",
        "controller": controller,
        "success": m["success"],
        "steps": m["steps"],
        "makespan_s": m["makespan_s"],
        "min_distance": m["min_distance"],
        "collisions": m["collisions"],
        "workspace_violations": m["workspace_violations"],
        "path_ratio": m["path_length_ratio"],
        "step_ms": m["mean_step_ms"],
        "solver_failures": m["solver_failures"],
        "wall_s": time.perf_counter() - t0,
    }


def _markdown(rows: list[dict]) -> str:
    keys = list(rows[0])
    out = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values()]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps-only", action="store_true", help="only part 1 (step times)")
    args = ap.parse_args()
    sizes = (100, 1000) if args.quick else (100, 1000, 10000)
    print("## step time (cells + geometric)\n")
    print(_markdown(step_times(sizes, args.repeats)), "\n", flush=True)
    if args.steps_only:
        return
    if not args.quick:
        print("## sphere swap, 1,000 robots\n")
        print(_markdown([_run(builtin.sphere(n=1000), "geometric")]), "\n", flush=True)
    print("## built-ins, geometric vs mpc\n")
    table = []
    for sc in (builtin.sphere(n=100), builtin.layers(), builtin.formation()):
        for ctrl in ("geometric", "mpc"):
            table.append(_run(sc, ctrl))
            print(table[-1], flush=True)
    print(_markdown(table))


if __name__ == "__main__":
    main()
