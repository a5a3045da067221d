"""Benchmark of the 3D MPC: one batched compiled solve for all robots vs one DAQP solve per robot.

Scenes: the sphere swap (``builtin.sphere(n=N)``, goals the antipodes) and a
random 3D crowd (N robots in a cube of 8 (2 r_s)^3 per robot, each aiming at a
random point of the cube). A simulator runs the batched MPC for ``--warm``
steps; on each of the next ``--steps`` snapshots (cells and targets) a batched
:class:`~bvcnav.space3d.mpc.MPC3D` that has followed the run (so its hot start
is the previous step's working set) and a DAQP one solve the same problem, one
thread, CPU time (``time.thread_time``), timed in turns. Reported: the median
controller step over the snapshots (the whole :meth:`MPC3D.step`: padding the
cells, the solve, the cell check, the geometric fallback), the compiled solve
alone, per robot, the largest difference of the executed steps (m) and the
mean active-set iterations.

Run::

    python benchmarks/mpc3d_bench.py                  # N = 100, 1,000 (a few minutes)
    python benchmarks/mpc3d_bench.py --sizes 100 1000 10000
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from bvcnav.space3d import Simulator3D, builtin
from bvcnav.space3d.mpc import MPC3D
from bvcnav.space3d.scenario import Scenario3D
from bvcnav.threads import set_threads
from step3d_bench import _markdown  # the script's directory is on sys.path

R = 0.2


def random_crowd(n: int, seed: int = 0) -> Scenario3D:
    """N robots on a jittered cubic lattice of spacing 4 r_s (8 (2 r_s)^3 per robot), goals a random permutation.

    The jitter (+-0.95 r_s per axis) keeps every pair >= 2 r_s + 1 cm apart; each robot
    flies to a random other site of a second jittered lattice, so the paths cross everywhere.
    """
    rng = np.random.default_rng(seed)
    spacing = 4 * R
    jitter = (spacing - 2 * R - 0.01) / 2 / np.sqrt(3)
    side = int(np.ceil(n ** (1 / 3)))
    axes = [np.arange(side) * spacing] * 3
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)[:n]
    starts = grid + rng.uniform(-jitter, jitter, grid.shape)
    goals = grid[rng.permutation(n)] + rng.uniform(-jitter, jitter, grid.shape)
    return Scenario3D(name=f"crowd{n}", starts=starts, goals=goals, dt=0.2, safety_radius=R, max_speed=1.0)


def _thread_time(fn):
    t0 = time.thread_time()
    out = fn()
    return out, time.thread_time() - t0


def measure(sc: Scenario3D, warm: int, steps: int) -> dict:
    sim = Simulator3D(sc, "mpc")
    for _ in range(warm):
        sim.step()
    batch, ref = MPC3D(), MPC3D(solver="daqp")
    kernel_times: list[float] = []
    orig = batch._solve_batch

    def timed_solve(*a):
        out, t = _thread_time(lambda: orig(*a))
        kernel_times.append(t)
        return out

    batch._solve_batch = timed_solve  # type: ignore[method-assign]
    v, d = sc.max_speed, sc.dt
    # the batched controller follows the run from the first snapshot on (its hot start)
    batch.step(sim.cells, sim.targets, v, d)
    kernel_times.clear()
    tb, td, diff, iters = [], [], 0.0, []
    for _ in range(steps):
        sim.step()
        cells, targets = sim.cells, sim.targets
        (xb, _), t1 = _thread_time(lambda c=cells, g=targets: batch.step(c, g, v, d))
        (xd, _), t2 = _thread_time(lambda c=cells, g=targets: ref.step(c, g, v, d))
        tb.append(t1)
        td.append(t2)
        iters.append(float(batch.iterations.mean()))
        diff = max(diff, float(np.abs(xb - xd).max()))
    n = sc.n_robots
    b, k, r = (float(np.median(x)) for x in (tb, kernel_times, td))
    return {
        "scene": f"{sc.name}",
        "N": n,
        "batch_step_ms": b * 1e3,
        "batch_us_per_robot": b / n * 1e6,
        "kernel_us_per_robot": k / n * 1e6,
        "daqp_step_ms": r * 1e3,
        "daqp_us_per_robot": r / n * 1e6,
        "daqp_over_batch": r / b,
        "max_step_diff_m": diff,
        "mean_iterations": float(np.mean(iters)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--warm", type=int, default=20, help="simulated steps before the timed snapshots")
    ap.add_argument("--steps", type=int, default=5, help="timed snapshots (the median is reported)")
    args = ap.parse_args()
    set_threads(1)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()}")
    rows = []
    for n in args.sizes:
        for sc in (builtin.sphere(n=n), random_crowd(n)):
            rows.append(measure(sc, args.warm, args.steps))
            print(rows[-1], flush=True)
    print(f"load after: {os.getloadavg()}")
    print(_markdown(rows))


if __name__ == "__main__":
    main()
