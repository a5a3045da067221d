"""Fixed per-step costs at small N: the whole bvcnav simulator step vs ORCA's ``do_step``.

For N = 50, 100, 300 (default) on the circle and the random crowd of
``benchmarks/scaling.py`` it steps, in the same process and interleaved step
by step, a :class:`bvcnav.Simulator` (geometric controller, every navigation
rule a run uses, recording; one thread) and RVO2's C++ ``do_step`` through
pyrvo for the parameter sets of ``scaling.py`` (preferred velocities set
beforehand, untimed), and prints the median main-thread CPU time and wall
time per step over ``--steps`` consecutive steps after ``--warm`` steps, and
the ratio to the fastest ORCA set. At these sizes a step is mostly fixed
per-call costs (Python, numba dispatch, small numpy calls), so many steps are
timed and CPU time is the measure (the machine is shared).

``--warm 3 --steps 15`` times the window ``benchmarks/scaling.py`` times
(the first steps of a run, robots spread out); the default window covers the
crowded middle of the circle too.

``--mpc`` also times the MPC controller (batch solver) on the 100-robot
circle: per robot, whole step and the solver's own share
(``controller.diagnostics``).

``--calls`` prints instead a call-count profile of the whole step
(``sys.setprofile``, counts only: the hook's own cost makes its times
meaningless): Python-level calls, calls into C (numpy, builtins) and calls of
compiled kernels (numba dispatchers) per step, grouped by module, so the
fixed costs can be traced to the code that makes them.

Usage::

    python benchmarks/small_step.py [--sizes 50 100 300] [--steps 200] [--warm 20] [--mpc] [--calls]

Needs the ``orca`` extra (``pip install bvcnav[orca]``) for the ORCA columns.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bvcnav import Simulator
from bvcnav.threads import set_threads
from scaling import ORCA_SETS, Orca, scene


def measure(sc, steps: int, warm: int, have_orca: bool) -> dict:
    """Median CPU / wall seconds of the whole serial step and of each ORCA set's ``do_step``."""
    set_threads(1)
    sim = Simulator(sc)
    orcas = {name: Orca(sc, p) for name, p in ORCA_SETS.items()} if have_orca else {}
    times: dict = {}
    for k in range(steps + warm):
        t0, c0 = time.perf_counter(), time.thread_time()
        sim.step()
        t, c = time.perf_counter() - t0, time.thread_time() - c0
        to = {name: o.step() for name, o in orcas.items()}
        if k >= warm:
            times.setdefault("step", []).append(t)
            times.setdefault("step cpu", []).append(c)
            for name, (t, c) in to.items():
                times.setdefault(name, []).append(t)
                times.setdefault(f"{name} cpu", []).append(c)
    set_threads(None)
    return {key: float(np.median(v)) for key, v in times.items()}


def call_counts(sc, steps: int, warm: int) -> dict:
    """Calls per step of the serial whole step, ``{(kind, group): count}``.

    ``kind`` is ``python`` (a Python function, grouped by its module or, outside
    bvcnav, its package), ``kernel`` (a compiled numba kernel, grouped by the
    module defining it: numba reports a call of compiled code to an active
    profiler as a call of its Python function) or ``c`` (any other call into
    C: numpy functions and methods, builtins). A run of the scene is stepped
    first, untimed, so that no kernel is compiled or loaded from the cache
    inside the profile.
    """
    from numba.core.registry import CPUDispatcher

    set_threads(1)
    warm_sim = Simulator(sc)
    for _ in range(300):  # every rule the run uses fires (and loads its kernels) here
        warm_sim.step()
    sim = Simulator(sc)
    for _ in range(warm):
        sim.step()
    where = lambda code: (code.co_filename, code.co_firstlineno, code.co_name)  # noqa: E731
    kernels = {
        where(value.py_func.__code__): value.py_func.__module__
        for name, mod in list(sys.modules.items())
        if name.startswith("bvcnav")
        for value in list(vars(mod).values())
        if isinstance(value, CPUDispatcher)
    }
    root = os.path.dirname(os.path.abspath(sys.modules["bvcnav"].__file__))
    counts: dict = {}

    def group(filename: str) -> str:
        if filename.startswith(root):
            return "bvcnav" + filename[len(root) :].replace(os.sep, ".").removesuffix(".py")
        parts = filename.split(os.sep)
        if "site-packages" in parts:
            return parts[parts.index("site-packages") + 1]
        return "python stdlib" if filename.endswith(".py") else filename  # e.g. <string>: dataclass __init__

    def hook(frame, event, arg):
        if event == "call":
            code = frame.f_code
            k = kernels.get(where(code))
            key = ("kernel", k) if k is not None else ("python", group(code.co_filename))
        elif event == "c_call":
            key = ("c", getattr(arg, "__module__", None) or type(arg).__name__)
        else:
            return
        counts[key] = counts.get(key, 0) + 1

    sys.setprofile(hook)
    try:
        for _ in range(steps):
            sim.step()
    finally:
        sys.setprofile(None)
        set_threads(None)
    return {key: c / steps for key, c in counts.items()}


def print_call_counts(kind: str, n: int, counts: dict, top: int = 16) -> None:
    """The call-count profile of one scene: totals per kind, then the largest groups."""
    totals = {k: sum(c for (kk, _), c in counts.items() if kk == k) for k in ("python", "c", "kernel")}
    print(
        f"\n{kind} {n}: {sum(totals.values()):.0f} calls a step: {totals['python']:.0f} Python, "
        f"{totals['c']:.0f} into C (numpy, builtins), {totals['kernel']:.1f} compiled kernels"
    )
    print("| kind | module | calls per step |")
    print("|---|---|---:|")
    for (k, g), c in sorted(counts.items(), key=lambda kv: -kv[1])[:top]:
        print(f"| {k} | {g} | {c:.1f} |")


def mpc(steps: int, warm: int) -> dict:
    """MPC (batch solver) on the 100-robot circle: median whole step, solver and the rest, wall s."""
    set_threads(1)
    sc = scene("circle", 100)
    sim = Simulator(sc, "mpc")
    whole, solver, outside = [], [], []
    for k in range(steps + warm):
        c0 = time.perf_counter()
        sim.step()
        t = time.perf_counter() - c0
        if k >= warm:
            s = sim.controller.diagnostics.solve_times[-1]  # wall time of the solver call
            whole.append(t)
            solver.append(s)
            outside.append(t - s)
    set_threads(None)
    return {key: float(np.median(v)) for key, v in (("step", whole), ("solver", solver), ("outside", outside))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 300])
    ap.add_argument("--steps", type=int, default=200, help="consecutive steps timed per scene")
    ap.add_argument("--warm", type=int, default=20, help="steps run first, untimed")
    ap.add_argument("--mpc", action="store_true", help="also the MPC controller on the 100-robot circle")
    ap.add_argument("--calls", action="store_true", help="print a call-count profile per step instead of timings")
    args = ap.parse_args()
    if args.calls:
        for kind in ("circle", "random"):
            for n in args.sizes:
                print_call_counts(kind, n, call_counts(scene(kind, n), args.steps, args.warm))
        return 0
    try:
        import pyrvo  # noqa: F401

        have_orca = True
    except ImportError:
        have_orca = False
    print(f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; load {os.getloadavg()}")
    names = [name for name in ORCA_SETS if have_orca]
    rows = []
    for kind in ("circle", "random"):
        for n in args.sizes:
            rows.append((kind, n, measure(scene(kind, n), args.steps, args.warm, have_orca)))
    print(
        "\n| scene | N | whole step, CPU (ms) | wall (ms) | fastest ORCA, CPU (ms) | set | ratio (CPU) | ratio (wall) |"
    )
    print("|---|---:|---:|---:|---:|---|---:|---:|")
    for kind, n, m in rows:
        if names:
            best = min(names, key=lambda s: m[f"{s} cpu"])
            oc, ow = m[f"{best} cpu"], m[best]
        else:
            best, oc, ow = "-", float("nan"), float("nan")
        print(
            f"| {kind} | {n} | {m['step cpu'] * 1e3:.3f} | {m['step'] * 1e3:.3f} | {oc * 1e3:.3f} | {best} | "
            f"{m['step cpu'] / oc:.1f} | {m['step'] / ow:.1f} |"
        )
    print(f"load after: {os.getloadavg()}")
    if args.mpc:
        m = mpc(max(20, args.steps // 5), args.warm)
        print(
            f"\nmpc (batch), circle 100: whole step {m['step'] * 1e3:.2f} ms ({m['step'] * 1e4:.1f} us per robot), "
            f"solver {m['solver'] * 1e3:.2f} ms, outside the solver {m['outside'] * 1e3:.2f} ms (medians, wall time)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
