"""Deadlock suite: symmetric and dense scenes, with and without deadlock resolution.

Usage::

    python benchmarks/deadlock_suite.py --write-scenarios   # (re)generate benchmarks/scenarios/*.toml
    python benchmarks/deadlock_suite.py                     # run every scenario, print a markdown table
    python benchmarks/deadlock_suite.py --only head_on circle_sym_8

Each scenario runs twice with the geometric controller: with the default
:class:`bvcnav.DeadlockOptions` (resolution on) and with every resolution part
off (``right_hand=False, vertex_rule=False, yield_parked=False,
priority=False``; detection stays on). Two worker processes at most.

Columns: ``success`` (all robots within goal_tolerance), ``steps`` (steps run),
``makespan`` (steps * dt, s, successful runs only), ``min dist`` (smallest
pairwise centre distance over the run, m; must be >= 2 r_s = 0.4),
``collisions`` / ``ws viol`` (pair-steps below 2 r_s, robot-steps outside the
workspace), ``ever stuck`` (robots flagged at least once), and the steps of the
run without resolution, or ``fail (reached/N)``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bvcnav import DeadlockOptions, Scenario, load_scenario, scenarios, simulate

HERE = Path(__file__).resolve().parent
SCENARIO_DIR = HERE / "scenarios"

#: Options of the "without resolution" column: detection only.
NO_RESOLUTION = dict(
    right_hand=False,
    vertex_rule=False,
    yield_parked=False,
    priority=False,
    right_offset=False,
    via_offset=False,
    packing=False,
)


# ---------------------------------------------------------------- scenario generation


def _symmetric_circle(n: int) -> Scenario:
    # spacing 2 R sin(pi/N) >= 1.25 m for every N here (>= 2 r_s = 0.4 m).
    radius = max(4.0, n * 0.2)
    sc = scenarios.circle(n, radius=radius, perturbation=0.0, center_radius=None, max_steps=6000)
    return sc.replace(name=f"circle_sym_{n}")


def _head_on() -> Scenario:
    return Scenario(name="head_on", starts=[[-3.0, 0.0], [3.0, 0.0]], goals=[[3.0, 0.0], [-3.0, 0.0]], max_steps=2000)


def _crossing_4() -> Scenario:
    # Four arms of a crossing (square workspace), every robot to the opposite arm
    # through a shared center region (two-phase navigation, as the spec's intersection).
    w = 4.0
    starts = np.array([[-w, 0.0], [0.0, -w], [w, 0.0], [0.0, w]])
    b = w + 1.0
    return Scenario(
        name="crossing_4",
        starts=starts,
        goals=-starts,
        max_steps=3000,
        workspace=[[-b, -b], [b, -b], [b, b], [-b, b]],
        center=scenarios.CenterRegion([0.0, 0.0], 0.5),
    )


def _row_swap(k: int = 6) -> Scenario:
    # Two rows of k robots, 1 m apart within a row, 4 m between rows; each robot
    # goes straight to the slot opposite it (k exactly head-on pairs).
    x = np.arange(k) - (k - 1) / 2
    bottom = np.stack([x, np.full(k, -2.0)], axis=1)
    top = np.stack([x, np.full(k, 2.0)], axis=1)
    starts = np.concatenate([bottom, top])
    goals = np.concatenate([top, bottom])
    h = k / 2 + 2.0
    return Scenario(
        name=f"row_swap_{k}", starts=starts, goals=goals, max_steps=4000, workspace=[[-h, -h], [h, -h], [h, h], [-h, h]]
    )


def suite_scenarios() -> list[Scenario]:
    """Every scenario of the deadlock suite, in table order."""
    out = [_head_on(), _crossing_4(), _row_swap(6)]
    out += [_symmetric_circle(n) for n in (2, 3, 4, 8, 16, 32, 64, 128)]
    out += [scenarios.random(50, seed=s).replace(name=f"random_50_s{s}") for s in range(10)]
    out.append(scenarios.circle().replace(name="circle_100"))
    return out


def _toml_float(x: float) -> str:
    r = repr(float(x))
    return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"


def _toml_pair(v) -> str:
    return f"[{_toml_float(v[0])}, {_toml_float(v[1])}]"


def scenario_toml(sc: Scenario) -> str:
    """TOML text of ``sc`` (loader schema; floats written exactly with repr)."""
    lines = [
        f'name = "{sc.name}"',
        f"dt = {_toml_float(sc.dt)}",
        f"safety_radius = {_toml_float(sc.safety_radius)}",
        f"max_speed = {_toml_float(sc.max_speed)}",
        f"goal_tolerance = {_toml_float(sc.goal_tolerance)}",
        f"max_steps = {int(sc.max_steps)}",
    ]
    if sc.workspace is not None:
        lines += ["", "[workspace]", "polygon = [" + ", ".join(_toml_pair(v) for v in sc.workspace) + "]"]
    if sc.center is not None:
        lines += [
            "",
            "[center]",
            f"position = {_toml_pair(sc.center.position)}",
            f"radius = {_toml_float(sc.center.radius)}",
        ]
    for s, g in zip(sc.starts, sc.goals):
        lines += ["", "[[robots]]", f"start = {_toml_pair(s)}", f"goal = {_toml_pair(g)}"]
    return "\n".join(lines) + "\n"


def write_scenarios(directory: Path = SCENARIO_DIR) -> list[Path]:
    """Write every suite scenario to ``directory/<name>.toml``; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for sc in suite_scenarios():
        path = directory / f"{sc.name}.toml"
        path.write_text(scenario_toml(sc))
        back = load_scenario(path)
        assert np.array_equal(back.starts, sc.starts) and np.array_equal(back.goals, sc.goals), path
        paths.append(path)
    return paths


def load_suite(directory: Path = SCENARIO_DIR, only: list[str] | None = None) -> list[Scenario]:
    """The suite as committed (TOML files), in table order."""
    order = [sc.name for sc in suite_scenarios()]
    found = {p.stem: p for p in directory.glob("*.toml")}
    names = [n for n in order if n in found] + sorted(set(found) - set(order))
    if only:
        missing = sorted(set(only) - set(names))
        if missing:
            raise SystemExit(f"--only: unknown scenario {missing[0]!r} (known: {', '.join(names)})")
        names = [n for n in names if n in only]
    return [load_scenario(found[n]) for n in names]


# ---------------------------------------------------------------- running


def run_one(job):
    """Run one (scenario, label, deadlock-options) job; returns a summary dict."""
    sc, label, options = job
    t0 = time.perf_counter()
    res = simulate(sc, deadlock=options)
    m = res.metrics
    return {
        "name": sc.name,
        "label": label,
        "n": sc.n_robots,
        "success": m["success"],
        "steps": m["steps"],
        "makespan": m["makespan_s"],
        "min_distance": m["min_distance"],
        "collisions": m["collisions"],
        "violations": m["workspace_violations"],
        "ever_stuck": m["robots_ever_stuck"],
        "reached": m["reached"],
        "events": m["deadlock_events"],
        "deadlocked": m["deadlocked"],
        "wall_s": time.perf_counter() - t0,
    }


def run_suite(suite: list[Scenario], configs: dict[str, dict], workers: int = 2) -> dict:
    """Results keyed by (scenario name, config label)."""
    jobs = [(sc, label, opts) for sc in suite for label, opts in configs.items()]
    jobs.sort(key=lambda j: -j[0].n_robots * j[0].max_steps)  # long jobs first
    if workers <= 1:
        rows = [run_one(j) for j in jobs]
    else:
        with mp.get_context("fork").Pool(min(workers, 2)) as pool:
            rows = pool.map(run_one, jobs, chunksize=1)
    return {(r["name"], r["label"]): r for r in rows}


def markdown_table(suite: list[Scenario], results: dict, with_label: str = "on", without_label: str = "off") -> str:
    head = (
        "| scenario | N | success | steps | makespan (s) | min dist (m) | collisions | ws viol | ever stuck "
        "| without resolution |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for sc in suite:
        r = results[(sc.name, with_label)]
        o = results.get((sc.name, without_label))
        if o is None:
            other = "-"
        elif o["success"]:
            other = str(o["steps"])
        else:
            other = f"fail ({o['reached']}/{o['n']})"
        mk = f"{r['makespan']:.1f}" if r["makespan"] is not None else "-"
        ok = "yes" if r["success"] else f"NO ({r['reached']}/{r['n']})"
        lines.append(
            f"| {sc.name} | {sc.n_robots} | {ok} "
            f"| {r['steps']} | {mk} | {r['min_distance']:.4f} | {r['collisions']} | {r['violations']} "
            f"| {r['ever_stuck']} | {other} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write-scenarios", action="store_true", help="regenerate benchmarks/scenarios/*.toml and exit")
    ap.add_argument("--only", nargs="+", help="scenario names to run")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (at most 2)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the runs without resolution")
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="override DeadlockOptions of the resolution-on run, e.g. vertex_rule=false",
    )
    args = ap.parse_args(argv)
    if args.write_scenarios:
        for p in write_scenarios():
            print(p.relative_to(HERE.parent))
        return 0
    on = {}
    for kv in args.set:
        key, _, val = kv.partition("=")
        low = val.lower()
        on[key] = True if low == "true" else False if low == "false" else (float(val) if "." in val else int(val))
    DeadlockOptions(**on)  # validate early
    configs = {"on": on}
    if not args.no_baseline:
        configs["off"] = NO_RESOLUTION
    suite = load_suite(only=args.only)
    t0 = time.perf_counter()
    results = run_suite(suite, configs, workers=args.workers)
    print(markdown_table(suite, results))
    ok = all(
        results[(sc.name, "on")]["success"]
        and results[(sc.name, "on")]["collisions"] == 0
        and results[(sc.name, "on")]["violations"] == 0
        for sc in suite
    )
    print(
        f"\n{len(suite)} scenarios, all succeeded safely: {ok}; wall {time.perf_counter() - t0:.0f} s, "
        f"{platform.processor() or platform.machine()}, {mp.cpu_count()} cores, Python {sys.version.split()[0]}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
