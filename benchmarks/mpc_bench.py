"""Benchmark of the optimisation-based BVC controllers.

Part 0, the batched backend (``solver="batch"``, the default) against DAQP
(``solver="daqp"``) on identical snapshots of one run, at N = 100
(``circle(n=100)``) and N = 1,000 (``circle(n=1000, radius=200)``), steps
5-25, T = 20: median controller step, per-robot time (step / N), its CPU
time (all threads), the ratio DAQP / batch, on one thread and on all
threads; the double integrator (batch vs OSQP) at N = 100; and the compiled
iLQR against its batched numpy reference (``compiled=False``).

Part 1, solver timing on ``circle(n=100)`` (T = 20, single integrator): every
step of a run of the default MPC (``solver="daqp"``, condensed QP) is also
solved by the OSQP backend (``solver="osqp"``, per-robot layout; optionally the
batched layout too) and by the geometric controller on the *same* snapshot, so
the backends are compared on identical inputs. Reported, for the first
``--timing-steps`` steps and (with ``--timing-steps 0``) for the whole run: the
median (and IQR) time of one robot's QP update + solve, the 100-robot
controller step time of each, and ratios to the geometric step.

Part 2, a table on ``intersection()`` and ``circle(n=100)`` for geometric,
mpc, mpc (double integrator, intersection only by default) and ilqr: success,
collisions, makespan, path-length ratio, mean squared jerk (see
:func:`bvcnav.smoothness.smoothness`) and per-robot solve time (controller
time per step / N, median).

Run::

    python benchmarks/mpc_bench.py --batch-only  # part 0 only (about a minute)
    python benchmarks/mpc_bench.py --batch-only --large  # part 0 with 10,000 robots (a minute more)
    python benchmarks/mpc_bench.py               # all parts (several minutes)
    python benchmarks/mpc_bench.py --quick       # fewer steps, for a smoke run
    python benchmarks/mpc_bench.py --skip-table --timing-steps 0   # timing over a whole circle run
    python benchmarks/mpc_bench.py --markdown out.md
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bvcnav import scenarios, simulate
from bvcnav.controllers import Controller, StepInput, StepOutput, make_controller
from bvcnav.controllers.geometric import geometric_step
from bvcnav.smoothness import smoothness


def _stats(x):
    x = np.asarray(x, dtype=float)
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return med, q3 - q1


class _Timed(Controller):
    """Wraps a controller; times its step and, on the same input, the comparison controllers."""

    def __init__(self, inner, shadows=()):
        self.inner = inner
        self.shadows = list(shadows)
        self.name = inner.name
        self.uses_cells = True
        self.step_times: list[float] = []
        self.shadow_times: list[list[float]] = [[] for _ in self.shadows]
        self.geo_times: list[float] = []
        self.cpu_times: list[float] = []

    def reset(self, scenario):
        super().reset(scenario)
        self.inner.reset(scenario)
        for s in self.shadows:
            s.reset(scenario)

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        t0 = time.perf_counter()
        geometric_step(inp.cells, inp.positions, inp.targets, sc.max_speed * sc.dt)
        self.geo_times.append(time.perf_counter() - t0)
        for s, log in zip(self.shadows, self.shadow_times):
            t0 = time.perf_counter()
            s.step(inp)
            log.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.process_time()
        out = self.inner.step(inp)
        self.step_times.append(time.perf_counter() - t0)
        self.cpu_times.append(time.process_time() - c0)
        return out


def _timing_table(title, sl, geo, series):
    lines = [title, "", "| quantity | median | IQR | / geometric step |", "|---|---|---|---|"]
    g_med, _ = _stats(geo[sl])
    for label, data in series:
        med, iqr = _stats(data[sl] if data.ndim == 1 else data[sl].ravel())
        lines.append(f"| {label} | {med:.3f} | {iqr:.3f} | {med / g_med:.0f}x |")
    return lines


def solver_timing(max_steps: int | None, batched: bool = False, window: int = 60) -> list[str]:
    """Time the DAQP MPC and the OSQP backend on identical snapshots of one run."""
    sc = scenarios.circle(n=100)
    n = sc.n_robots
    mpc = make_controller("mpc", solver="daqp")
    shadows = {"osqp": make_controller("mpc", solver="osqp")}
    if batched:
        shadows["batched"] = make_controller("mpc", solver="osqp", layout="batched")
    timed = _Timed(mpc, list(shadows.values()))
    res = simulate(sc, timed, max_steps=max_steps)
    skip = 3  # first steps include setup
    steps = len(timed.step_times)

    def per_robot(ctrl):
        t = np.array(ctrl.diagnostics.robot_solve_times) * 1e3
        if len(t) == steps * n:  # every robot solved at every step: keep the step structure
            return t.reshape(steps, n)
        return None

    geo = np.array(timed.geo_times) * 1e3
    series = []
    pr = per_robot(mpc)
    pro = per_robot(shadows["osqp"])
    if pr is not None:
        series.append(("MPC one-robot DAQP update+solve (solver=daqp), ms", pr))
    if pro is not None:
        series.append(("MPC one-robot OSQP update+solve (solver=osqp, per_robot), ms", pro))
    series.append(("MPC 100-robot step, DAQP, ms", np.array(timed.step_times) * 1e3))
    series.append(("MPC 100-robot step, OSQP per_robot, ms", np.array(timed.shadow_times[0]) * 1e3))
    if batched:
        series.append(("MPC 100-robot step, OSQP batched block-diagonal, ms", np.array(timed.shadow_times[1]) * 1e3))
    series.append(("geometric 100-robot step, ms", geo))
    m = res.metrics
    lines = []
    windows = [(f"steps {skip}-{min(window, steps) - 1}", slice(skip, min(window, steps)))]
    if steps > window:
        windows.append((f"steps {skip}-{steps - 1} (whole run)", slice(skip, steps)))
    for label, sl in windows:
        lines += _timing_table(
            f"circle(n=100), T=20, single integrator, {label}, {sl.stop - sl.start} steps timed", sl, geo, series
        )
        lines.append("")
    for label, data in series[:2]:
        d = data[skip:].ravel()
        lines.append(f"{label}: p90 {np.percentile(d, 90):.3f} ms, max {d.max():.2f} ms")
    lines.append(
        f"run ({steps} steps, solver=daqp drives): success {m['success']}, collisions {m['collisions']}, "
        f"solver failures {m['solver_failures']}, projections {m['projections']}"
    )
    if mpc.backend == "daqp" and mpc.diagnostics.iterations:
        it = np.concatenate(mpc.diagnostics.iterations[skip:])
        it = it[it > 0]
        lines.append(
            f"DAQP active-set iterations per robot-solve (hot start): median {np.median(it):.0f}, "
            f"p90 {np.percentile(it, 90):.0f}, p99 {np.percentile(it, 99):.0f}, max {it.max()}"
        )
    return lines


def batch_timing(steps: int = 26, skip: int = 5, large: bool = False) -> list[str]:
    """Part 0: the batched backend vs DAQP (and OSQP for the double integrator) on the same snapshots.

    ``large``: also ``circle(n=10000, radius=2000)``, steps ``skip``-15, batch alone (a DAQP
    step there takes seconds).
    """
    from bvcnav.threads import set_threads

    lines = [
        f"batched condensed QP vs per-robot solves, T = 20, steps {skip}-{steps - 1}, same snapshots",
        "",
        "| case | threads | batch step (ms) | per robot (us) | batch CPU (ms) | baseline | baseline step (ms) "
        "| per robot (us) | baseline / batch |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    cases: list[tuple[str, scenarios.Scenario, str, str | None]] = [
        ("circle(n=100)", scenarios.circle(n=100), "single_integrator", "daqp"),
        ("circle(n=1000, radius=200)", scenarios.circle(n=1000, radius=200.0), "single_integrator", "daqp"),
        ("circle(n=100) double integrator", scenarios.circle(n=100), "double_integrator", "osqp"),
        ("circle(n=100) ilqr", scenarios.circle(n=100), "ilqr", "numpy"),
    ]
    if large:
        big = scenarios.circle(n=10000, radius=2000.0)
        cases.append(("circle(n=10000, radius=2000)", big, "single_integrator", None))
    for n_threads in (1, None):
        set_threads(n_threads)
        for label, sc, dyn, base in cases:
            if dyn == "ilqr":  # compiled iLQR vs its batched numpy reference (same iterates)
                batch, other = make_controller("ilqr"), make_controller("ilqr", compiled=False)
            else:
                batch = make_controller("mpc", dynamics=dyn)
                other = make_controller("mpc", dynamics=dyn, solver=base) if base else None
            timed = _Timed(batch, [other] if other is not None else [])
            simulate(sc, timed, max_steps=steps if base else min(steps, 16))
            b = np.median(timed.step_times[skip:]) * 1e3
            cpu = np.median(timed.cpu_times[skip:]) * 1e3
            n = sc.n_robots
            if other is None:
                row = f"| {label} | {n_threads or 'all'} | {b:.2f} | {b / n * 1e3:.1f} | {cpu:.2f} |"
                lines.append(row + " - | - | - | - |")
            else:
                o = np.median(timed.shadow_times[0][skip:]) * 1e3
                lines.append(
                    f"| {label} | {n_threads or 'all'} | {b:.2f} | {b / n * 1e3:.1f} | {cpu:.2f} | {base} | {o:.2f} | "
                    f"{o / n * 1e3:.1f} | {o / b:.1f}x |"
                )
            print(lines[-1], flush=True)
    set_threads(None)
    return lines


def _row(sc_name, sc, label, ctrl_name, opts, max_steps):
    ctrl = make_controller(ctrl_name, **opts)
    timed = _Timed(ctrl)
    t0 = time.perf_counter()
    res = simulate(sc, timed, max_steps=max_steps)
    wall = time.perf_counter() - t0
    m = res.metrics
    sm = smoothness(res.positions, sc.dt)
    per_robot_ms = np.median(timed.step_times) / sc.n_robots * 1e3
    mk = f"{m['makespan_s']:.1f}" if m["makespan_s"] is not None else f"- ({m['reached']}/{m['n_robots']} reached)"
    return (
        f"| {sc_name} | {label} | {m['success']} | {m['collisions']} | {m['min_distance']:.4f} | {mk} | "
        f"{m['path_length_ratio']:.3f} | {sm['mean_sq_jerk']:.2f} | {per_robot_ms:.3f} | "
        f"{m['solver_failures']} | {m['projections']} | {wall:.0f} |"
    )


def scenario_table(
    max_steps: int | None, circle_double: bool, circle_steps: int | None = None, only: str | None = None
) -> list[str]:
    lines = [
        "| scenario | controller | success | collisions | min distance (m) | makespan (s) | path length ratio | "
        "mean sq. jerk (m²/s⁶) | per-robot time (ms) | solver failures | projections | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    runs = [
        ("geometric", "geometric", {}),
        ("mpc", "mpc", {}),
        ("mpc solver=daqp", "mpc", {"solver": "daqp"}),
        ("mpc solver=osqp", "mpc", {"solver": "osqp"}),
        ("mpc double integrator", "mpc", {"dynamics": "double_integrator"}),
        ("ilqr", "ilqr", {}),
    ]
    for sc_name, sc in [("intersection", scenarios.intersection()), ("circle(n=100)", scenarios.circle(n=100))]:
        for label, name, opts in runs:
            if sc_name.startswith("circle") and "dynamics" in opts and not circle_double:
                continue
            if only is not None and f"{sc_name}:{label}" != only:
                continue
            cap = circle_steps if (sc_name.startswith("circle") and circle_steps) else max_steps
            lines.append(_row(sc_name, sc, label, name, opts, cap))
            print(lines[-1], flush=True)
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few steps (smoke run)")
    ap.add_argument("--timing-steps", type=int, default=60, help="circle(n=100) steps for part 1 (0: the whole run)")
    ap.add_argument("--batched", action="store_true", help="part 1: also time the OSQP batched layout")
    ap.add_argument("--circle-double", action="store_true", help="also run the double integrator on circle(n=100)")
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--batch-only", action="store_true", help="only part 0 (batched backend vs DAQP / OSQP)")
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--large", action="store_true", help="part 0: also the 10,000-robot circle (batch alone)")
    ap.add_argument(
        "--circle-steps", type=int, default=1500, help="step cap for circle(n=100) runs (the scenario allows 5000)"
    )
    ap.add_argument("--only", help='one table row, e.g. "circle(n=100):ilqr"')
    ap.add_argument("--markdown", help="also write the output to this file")
    args = ap.parse_args(argv)
    steps = 10 if args.quick else args.timing_steps
    out = batch_timing(12 if args.quick else 26, large=args.large)
    if args.batch_only:
        if args.markdown:
            with open(args.markdown, "w") as fh:
                fh.write("\n".join(out) + "\n")
        return
    if not args.skip_timing:
        out += solver_timing(steps or None, args.batched)
        print("\n".join(out), flush=True)
    if not args.skip_table:
        out += ["", *scenario_table(30 if args.quick else None, args.circle_double, args.circle_steps, args.only)]
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
