"""Per-step time at scale: the whole bvcnav simulator step vs ORCA (RVO2's C++ core through pyrvo).

For each N and scene (circle: Guo & Zuo's circle scaled to keep its spacing;
random: 2 m^2 per robot in a box) it times, in the same process and
interleaved step by step (so a change of machine load hits every column):

* ``whole step``: :meth:`bvcnav.Simulator.step` (navigation targets with the
  predictive right offset and via points, deadlock detection / resolution,
  cells with the kinetic Delaunay neighbours, the geometric controller,
  separation and workspace checks, recording), median over consecutive steps
  of a moving run after 3 warm steps, on 2 threads and on 1 thread
  (:func:`bvcnav.set_threads`), two simulators of the same scene;
* ``cells + geometric``: the kernels alone (kinetic neighbours, 2 threads);
* ``ORCA do_step``: ``RVOSimulator.do_step()`` alone (preferred velocities
  set beforehand, untimed; pyrvo's RVO2 is single-threaded) for several
  parameter sets a user would pick for these robots (:data:`ORCA_SETS`),
  and the ratio of bvcnav's whole step to the *fastest* of them.

The machine is shared: wall times of the 2-thread step suffer most from other
processes (a thread that loses its core stalls the whole kernel), so the
table also gives the ratio of CPU times of the serial step and ORCA (both
single-threaded: what each costs on a core of its own), and the load average.

``--parts`` also prints where the serial step's time goes (main-thread CPU
time of each part of :meth:`bvcnav.Simulator.step`, one thread).

``--million`` also times one step of 1,000,000 robots on a jittered grid
(fresh triangulation, cells, geometric step, separation and workspace checks)
and the peak RSS.

Usage::

    python benchmarks/scaling.py [--sizes 100 10000 100000] [--steps 15] [--parts] [--million] [--plot docs/scaling.png]

Needs the ``orca`` extra (``pip install bvcnav[orca]``) for the ORCA columns.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import time

# libgomp (numba's OpenMP threading layer) spins idle workers by default: on a shared
# machine a spinning worker takes the core the main thread's serial work needs (10,000
# robots: 95 ms a step on 2 threads instead of 15 ms at load 4). Passive waiting, unless
# the caller chose otherwise; it must be set before the layer starts.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba
import numpy as np

from bvcnav import Simulator, compute_cells, scenarios
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.kinetic import KineticDelaunay
from bvcnav.geometry.neighbours import default_backend
from bvcnav.metrics import separation, workspace_violations
from bvcnav.threads import set_threads

#: ORCA parameter sets (neighbour distance in r_s, max neighbours, time horizons in r_s / v):
#: a tight and a wide set, RVO2's Circle example (radius 1.5, speed 2: neighbour distance
#: 15 = 10 radii, time horizon 10 s = 13.3 radius / speed) scaled to these robots, and
#: the set earlier versions of this benchmark used (8 r_s, 10, 2 s at r_s = 0.2, v = 1).
ORCA_SETS = {
    "4r/10/5": (4.0, 10, 5.0),
    "10r/15/10": (10.0, 15, 10.0),
    "RVO2 Circle": (10.0, 10, 10.0 / 0.75),
    "8r/10/10": (8.0, 10, 10.0),
}


def scene(kind, n):
    if kind == "circle":
        return scenarios.circle(n, radius=20.0 * max(1.0, n / 100), seed=0)
    return scenarios.random(n, seed=0)


class Orca:
    """One RVO2 simulator of a scene; :meth:`step` times ``do_step`` alone."""

    def __init__(self, sc, params):
        import pyrvo

        rs, v = sc.safety_radius, sc.max_speed
        dist, k, horizon = params
        t = horizon * rs / v
        self.sim = pyrvo.RVOSimulator(sc.dt, dist * rs, k, t, t, rs, v)
        for x, y in sc.starts:
            self.sim.add_agent((float(x), float(y)))
        self.goals, self.v, self.dt, self.n = np.asarray(sc.goals), v, sc.dt, sc.n_robots

    def step(self) -> float:
        q = np.array([self.sim.get_agent_position(k).to_tuple() for k in range(self.n)], dtype=float)
        d = self.goals - q
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        pref = d / np.maximum(dist, 1e-12) * np.minimum(self.v, dist / self.dt)  # stop at the goal
        for k in range(self.n):
            self.sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))
        t0, c0 = time.perf_counter(), time.thread_time()
        self.sim.do_step()
        return time.perf_counter() - t0, time.thread_time() - c0


class Kernels:
    """Cells (kinetic neighbours) + geometric step of a moving run, without the simulator around them."""

    def __init__(self, sc):
        self.sc, self.p, self.kd = sc, np.array(sc.starts), KineticDelaunay()

    def step(self) -> float:
        sc, p = self.sc, self.p
        t0 = time.perf_counter()
        region = sc.workspace if sc.workspace is not None else open_plane_bounds(p, sc.goals)
        bounds = None if sc.workspace is not None else region
        graph = self.kd.neighbours(p, region.min(axis=0), region.max(axis=0), sc.safety_radius)
        cells = compute_cells(p, sc.safety_radius, sc.workspace, bounds=bounds, neighbour_graph=graph)
        self.p, _ = geometric_step(cells, p, sc.goals, sc.max_speed * sc.dt)
        return time.perf_counter() - t0


def timed_step(sim, threads) -> tuple[float, float]:
    """Wall and CPU time of one step (the main thread's CPU time: for a serial step, what it costs on an idle core)."""
    set_threads(threads)
    t0, c0 = time.perf_counter(), time.thread_time()
    sim.step()
    return time.perf_counter() - t0, time.thread_time() - c0


def measure(sc, steps, have_orca):
    """Medians (s) of interleaved steps: whole step on 2 / 1 threads, kernels, each ORCA set.

    Keys ``"2"``, ``"1"``, ``"kernels"`` and the ORCA set names hold wall
    times; ``"1 cpu"`` and ``"<set> cpu"`` the CPU times of the serial runs.
    """
    sims = {2: Simulator(sc), 1: Simulator(sc)}
    kern = Kernels(sc)
    orcas = {name: Orca(sc, p) for name, p in ORCA_SETS.items()} if have_orca else {}
    times: dict = {key: [] for key in ("2", "1", "1 cpu", "kernels")}
    for k in range(steps + 3):
        t2, _ = timed_step(sims[2], None)
        t1, c1 = timed_step(sims[1], 1)
        set_threads(None)
        tk = kern.step()
        to = {name: o.step() for name, o in orcas.items()}
        if k >= 3:  # the first steps build the triangulation and load the repair kernels
            for key, t in (("2", t2), ("1", t1), ("1 cpu", c1), ("kernels", tk)):
                times[key].append(t)
            for name, (t, c) in to.items():
                times.setdefault(name, []).append(t)
                times.setdefault(f"{name} cpu", []).append(c)
    set_threads(None)
    return {key: float(np.median(v)) for key, v in times.items()}


#: Parts of Simulator.step timed by ``--parts``: (object attribute path, label).
PARTS = (
    ("nav.targets", "navigation targets"),
    ("sim._fused_step", "cells + geometric, one pass"),
    ("sim._compute_cells", "cells"),
    ("sim._graph", "cells: kinetic neighbours"),
    ("sim.controller.step", "controller"),
    ("sim._separation", "separation check"),
    ("sim.world.violations", "workspace check"),
    ("nav.update", "navigation update"),
    ("nav._update_make_way", "update: make way"),
    ("nav._advance_paths", "update: roundabout paths"),
    ("nav._start_resolution", "update: deadlock resolution"),
)


def step_parts(sc, steps):
    """Mean main-thread CPU time (s) per step of each part of :data:`PARTS`, one thread, after 3 warm steps.

    Each part is wrapped on its instance (the wrappers add about a microsecond
    a call); ``"step"`` is the median whole step.
    """
    set_threads(1)
    sim = Simulator(sc)
    owners = {"sim": sim, "nav": sim._nav}
    acc: dict = {}

    def timed(f, label):
        def g(*a, **k):
            c0 = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                acc[label] = acc.get(label, 0.0) + time.thread_time() - c0

        return g

    for path, label in PARTS:
        head, *mid, name = path.split(".")
        obj = owners[head]
        for m in mid:
            obj = getattr(obj, m)
        if hasattr(obj, name):  # (parts of other versions of the step are skipped)
            setattr(obj, name, timed(getattr(obj, name), label))
    for _ in range(3):
        sim.step()
    acc.clear()
    total = []
    for _ in range(steps):
        c0 = time.thread_time()
        sim.step()
        total.append(time.thread_time() - c0)
    set_threads(None)
    out = {label: acc.get(label, 0.0) / steps for _, label in PARTS}
    out["step"] = float(np.median(total))
    return out


def million(side=1000):
    """One step of side^2 robots on a jittered unit grid: (wall seconds per part, CPU seconds, peak RSS in GB)."""
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(float(side)), np.arange(float(side))), -1).reshape(-1, 2)
    p = grid + rng.uniform(-0.1, 0.1, grid.shape)
    goals = p[::-1].copy()
    rs, step = 0.2, 0.2
    parts = {}
    c1 = time.process_time()
    t0 = time.perf_counter()
    cells = compute_cells(p, rs, bounds=open_plane_bounds(p, goals))
    parts["cells (fresh triangulation)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    q, _ = geometric_step(cells, p, goals, step)
    parts["geometric step"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    d, c = separation(p, 2 * rs - 1e-9, cells.neighbour_ptr, cells.neighbour_idx)
    workspace_violations(q, None)
    parts["checks"] = time.perf_counter() - t0
    cpu = time.process_time() - c1
    assert d >= 2 * rs and c == 0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB -> GB (Linux)
    return parts, cpu, rss


def plot(rows, path):
    """Step time against N, one panel per scene, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, kind in zip(axes, ("circle", "random")):
        sel = [r for r in rows if r[0] == kind]
        n = [r[1] for r in sel]
        ax.loglog(n, [r[2]["2"] * 1e3 for r in sel], "-", color="C0", marker="o", ms=3, label="bvcnav step, 2 threads")
        ax.loglog(n, [r[2]["1"] * 1e3 for r in sel], "--", color="C0", marker="o", ms=3, label="bvcnav step, 1 thread")
        ax.loglog(n, [r[2]["kernels"] * 1e3 for r in sel], ":", color="C2", marker="o", ms=3, label="cells + geometric")
        for c, name in enumerate(ORCA_SETS):
            if name in sel[0][2]:
                t = [r[2][name] * 1e3 for r in sel]
                ax.loglog(n, t, "-", color=f"C{3 + c}", marker="s", ms=3, label=f"ORCA {name}")
        ax.set_title(f"{kind}: time per step")
        ax.set_xlabel("robots N")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("ms per step (median)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 10000, 100000])
    ap.add_argument("--steps", type=int, default=15, help="consecutive steps timed per scene (a third at 100,000+)")
    ap.add_argument("--million", action="store_true", help="also one step of 1,000,000 robots")
    ap.add_argument("--parts", action="store_true", help="also the CPU time of each part of the serial step")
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
    print(
        f"machine: {cpu or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numba {numba.__version__}, neighbour backend: {default_backend()}"
    )
    print(f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}, NUMBA_THREADING_LAYER={numba.config.THREADING_LAYER}")
    print(f"load before: {os.getloadavg()}")
    rows = []
    for kind in ("circle", "random"):
        for n in args.sizes:
            sc = scene(kind, n)
            steps = args.steps if n <= 10000 else max(3, args.steps // 3)
            m = measure(sc, steps, have_orca)
            rows.append((kind, n, m))
            orca = " ".join(f"{name} {m[name] * 1e3:.3f}" for name in ORCA_SETS if name in m)
            print(
                f"{kind} N={n}: whole step {m['2'] * 1e3:.3f} ms (2 threads), {m['1'] * 1e3:.3f} ms (1 thread), "
                f"cells+geometric {m['kernels'] * 1e3:.3f} ms; ORCA do_step ms: {orca}; load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
    names = [name for name in ORCA_SETS if have_orca]
    print()
    print(
        "| scene | N | whole step, 2 threads (ms) | whole step, 1 thread (ms) | cells + geometric (ms) | "
        + " | ".join(f"ORCA {name} (ms)" for name in names)
        + " | 2 threads / fastest ORCA | 1 thread / fastest ORCA | 1 thread / fastest ORCA, CPU time |"
    )
    print("|---|---:|" + "---:|" * (3 + len(names) + 3))
    for kind, n, m in rows:
        fastest = min((m[name] for name in names), default=float("nan"))
        fastest_cpu = min((m[f"{name} cpu"] for name in names), default=float("nan"))
        print(
            f"| {kind} | {n:,} | {m['2'] * 1e3:.3f} | {m['1'] * 1e3:.3f} | {m['kernels'] * 1e3:.3f} | "
            + " | ".join(f"{m[name] * 1e3:.3f}" for name in names)
            + f" | {m['2'] / fastest:.2f} | {m['1'] / fastest:.2f} | {m['1 cpu'] / fastest_cpu:.2f} |"
        )
    print(f"load after: {os.getloadavg()}")
    if args.parts:
        labels = [label for _, label in PARTS] + ["step"]
        print("\nCPU time per step (ms), one thread, mean of each part, median whole step:\n")
        print("| scene | N | " + " | ".join(labels) + " |")
        print("|---|---:|" + "---:|" * len(labels))
        for kind in ("circle", "random"):
            for n in args.sizes:
                steps = args.steps if n <= 10000 else max(3, args.steps // 3)
                m = step_parts(scene(kind, n), steps)
                print(f"| {kind} | {n:,} | " + " | ".join(f"{m[k] * 1e3:.3f}" for k in labels) + " |", flush=True)
        print(f"load: {os.getloadavg()}")
    if args.million:
        million(side=64)  # kernels loaded
        parts, cpu, rss = million()
        total = sum(parts.values())
        detail = ", ".join(f"{k} {v:.2f} s" for k, v in parts.items())
        print(
            f"\n1,000,000 robots, jittered grid, one step: {total:.2f} s wall ({detail}), {cpu:.2f} s CPU "
            f"(all threads); peak RSS {rss:.2f} GB; load {os.getloadavg()[0]:.2f}"
        )
    if args.plot:
        plot(rows, args.plot)
    try:
        print(f"threading layer used: {numba.threading_layer()}")
    except ValueError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
