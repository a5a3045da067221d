"""Per-step time at scale: bvcnav vs ORCA (RVO2's C++ core through pyrvo).

For each N and scene (circle: the spec's circle scaled to keep its spacing;
random: 2 m^2 per robot in a box) it times, in the same process and run:

* ``bvcnav``: one step = exact buffered Voronoi cells + geometric controller
  (``compute_cells`` + ``geometric_step``), timed over consecutive steps of a
  real run from the start configuration (robots move every step): with the
  kinetic Delaunay neighbours (what ``simulate`` uses from 1,000 robots) on
  all cores and on one thread, and with a fresh triangulation every step;
* ``simulate``: the whole simulator's time per step (navigation, separation and
  workspace checks, recording), from 2 runs of different lengths;
* ``orca do_step``: ``RVOSimulator.do_step()`` alone (agents already added,
  preferred velocities set; pyrvo's build of RVO2 is single-threaded);
* ``orca + python``: what a Python user pays per step: set every agent's
  preferred velocity, ``do_step``, read every position back.

and the whole 100-robot circle (``simulate(circle())``, start to success,
numba compilation excluded and reported separately).

Usage::

    python benchmarks/scaling.py [--sizes 100 1000 10000 100000] [--steps 10] [--plot docs/scaling.png]

Needs the ``orca`` extra (``pip install bvcnav[orca]``) for the ORCA columns.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time

import numba
import numpy as np

from bvcnav import compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.neighbours import default_backend
from bvcnav.threads import set_threads


def scene(kind, n):
    if kind == "circle":
        return scenarios.circle(n, radius=20.0 * max(1.0, n / 100), seed=0)
    return scenarios.random(n, seed=0)


def median(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def bvcnav_step_times(sc, steps, kinetic, threads):
    """Median time of ``steps`` consecutive steps of a moving run.

    ``kinetic``: neighbours from :class:`KineticDelaunay` (repaired every step)
    instead of a fresh triangulation; ``threads``: kernel threads (1 = serial).
    """
    from bvcnav.geometry.kinetic import KineticDelaunay

    set_threads(threads)
    try:
        p = np.array(sc.starts)
        kd = KineticDelaunay() if kinetic else None
        ts = []
        for k in range(steps + 2):
            t0 = time.perf_counter()
            region = sc.workspace if sc.workspace is not None else open_plane_bounds(p, sc.goals)
            bounds = None if sc.workspace is not None else region
            graph = kd.neighbours(p, region.min(axis=0), region.max(axis=0), sc.safety_radius) if kd else None
            cells = compute_cells(p, sc.safety_radius, sc.workspace, bounds=bounds, neighbour_graph=graph)
            p, _ = geometric_step(cells, p, sc.goals, sc.max_speed * sc.dt)
            if k >= 2:  # step 0 builds the triangulation, step 1 loads the repair kernels
                ts.append(time.perf_counter() - t0)
    finally:
        set_threads(None)
    return float(np.median(ts))


def simulate_step_time(sc, steps):
    """Wall time per step of a whole ``simulate`` run of ``steps`` steps (navigation,
    checks and recording included; the setup, first steps and final metrics are
    amortised by timing ``steps + 2`` against 2 steps)."""
    simulate(sc, max_steps=2)  # kernels loaded
    t0 = time.perf_counter()
    simulate(sc, max_steps=2)
    t1 = time.perf_counter()
    simulate(sc, max_steps=steps + 2)
    t2 = time.perf_counter()
    return ((t2 - t1) - (t1 - t0)) / steps


def orca_times(sc, steps):
    """Median over consecutive steps of RVO2's do_step, alone and with the Python loop."""
    import pyrvo

    p = np.array(sc.starts)
    n = len(p)
    sim = pyrvo.RVOSimulator(sc.dt, 4 * sc.safety_radius * 2, 10, 2.0, 2.0, sc.safety_radius, sc.max_speed)
    for x, y in p:
        sim.add_agent((float(x), float(y)))

    def set_pref():
        q = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)], dtype=float)
        d = sc.goals - q
        pref = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12) * sc.max_speed
        for k in range(n):
            sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))

    set_pref()
    sim.do_step()
    bare, loop = [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        set_pref()
        t1 = time.perf_counter()
        sim.do_step()
        t2 = time.perf_counter()
        bare.append(t2 - t1)
        loop.append(t2 - t0)
    return float(np.median(bare)), float(np.median(loop))


def plot(rows, threads, path):
    """Step time against N, one panel per scene, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    series = [
        (2, f"bvcnav, {threads} threads", "C0", "-"),
        (3, "bvcnav, 1 thread", "C0", "--"),
        (4, "bvcnav, fresh triangulation", "C2", ":"),
        (7, "bvcnav, whole simulate step", "C1", "-."),
        (5, "ORCA do_step (C++)", "C3", "-"),
        (6, "ORCA + Python loop", "C3", "--"),
    ]
    for ax, kind in zip(axes, ("circle", "random")):
        sel = [r for r in rows if r[0] == kind]
        n = [r[1] for r in sel]
        for col, label, colour, style in series:
            ax.loglog(n, [r[col] * 1e3 for r in sel], style, color=colour, marker="o", ms=3, label=label)
        ax.set_title(f"{kind}: time per step")
        ax.set_xlabel("robots N")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("ms per step (median)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    ap.add_argument("--steps", type=int, default=10, help="consecutive steps timed per scene")
    ap.add_argument("--plot", metavar="PNG", help="also draw step time against N (e.g. docs/scaling.png)")
    args = ap.parse_args()
    try:
        import pyrvo  # noqa: F401

        have_orca = True
    except ImportError:
        have_orca = False
    cpu = subprocess.run(
        ["sh", "-c", "lscpu | grep 'Model name' | cut -d: -f2"], capture_output=True, text=True
    ).stdout.strip()
    print(f"machine: {cpu or platform.machine()}, {platform.python_version()}, neighbour backend: {default_backend()}")
    t0 = time.perf_counter()
    simulate(scenarios.circle(), max_steps=1)  # first call: loads (or compiles) the kernels
    warm = time.perf_counter() - t0
    threads = numba.config.NUMBA_NUM_THREADS
    rows = []
    for kind in ("circle", "random"):
        for n in args.sizes:
            sc = scene(kind, n)
            steps = args.steps if n <= 10000 else max(3, args.steps // 3)
            kin = bvcnav_step_times(sc, steps, kinetic=True, threads=threads)
            kin1 = bvcnav_step_times(sc, steps, kinetic=True, threads=1)
            fresh = bvcnav_step_times(sc, steps, kinetic=False, threads=threads)
            sim = simulate_step_time(sc, steps)
            bare = py = float("nan")
            if have_orca:
                bare, py = orca_times(sc, steps)
            rows.append((kind, n, kin, kin1, fresh, bare, py, sim))
            print(
                f"{kind} N={n}: kinetic {kin * 1e3:.2f} ms ({threads} threads), {kin1 * 1e3:.2f} ms (1 thread), "
                f"fresh {fresh * 1e3:.2f} ms, whole simulate {sim * 1e3:.2f} ms; orca do_step {bare * 1e3:.2f} ms, "
                f"orca+python {py * 1e3:.2f} ms",
                flush=True,
            )
    print()
    print(
        f"| scene | N | bvcnav, {threads} threads (ms) | bvcnav, 1 thread (ms) "
        "| fresh triangulation (ms) | whole `simulate` step (ms) | ORCA do_step (ms) | ORCA + Python loop (ms) "
        "| bvcnav / do_step | 1 thread / do_step | bvcnav / (ORCA + loop) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for kind, n, kin, kin1, fresh, bare, py, sim in rows:
        print(
            f"| {kind} | {n:,} | {kin * 1e3:.2f} | {kin1 * 1e3:.2f} | {fresh * 1e3:.2f} | {sim * 1e3:.2f} "
            f"| {bare * 1e3:.2f} | {py * 1e3:.2f} | {kin / bare:.2f} | {kin1 / bare:.2f} | {kin / py:.2f} |"
        )

    if args.plot:
        plot(rows, threads, args.plot)

    # whole 100-robot circle, compilation excluded (first call loads/compiles the kernels)
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate(scenarios.circle())
        runs.append(time.perf_counter() - t0)
    print()
    print(
        f"circle(n=100) start to success: median {np.median(runs):.3f} s over 3 runs "
        f"(success={res.metrics['success']}, steps={res.metrics['steps']}); first call incl. kernel load {warm:.3f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
