"""Labelled vs unlabelled goals, and lifelong throughput against ORCA with the same task stream.

Usage::

    python benchmarks/goals_bench.py                 # the README tables
    python benchmarks/goals_bench.py --quick         # small sizes only

Labelled vs unlabelled (geometric controller): the same starts and the same goal
set; labelled keeps the scenario's order (robot i -> goal i), unlabelled uses
CAPT's assignment plus goal swaps between stuck neighbours. Circles without a
center region (with one, every robot must pass the centre whatever its goal). Lifelong: the
``warehouse`` built-in (shelves as obstacles, stations along the aisles),
bvcnav geometric vs ORCA (pyrvo) and ORCA+shield, same seeded task stream.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from bvcnav import Scenario, scenarios, simulate
from bvcnav.goals import hexagonal_slots


def packing(n: int, seed: int = 0) -> Scenario:
    """Robots on a ring go to a hexagonal packing (spacing 2.1 r_s) at its centre, goals in shuffled order."""
    rs = 0.2
    goals = hexagonal_slots(n, 2.1 * rs, center=[0.0, 0.0])
    radius = max(3.0 * float(np.abs(goals).max()), n * 4 * rs / (2 * np.pi))
    th = 2 * np.pi * np.arange(n) / n
    starts = radius * np.stack([np.cos(th), np.sin(th)], 1)
    goals = goals[np.random.default_rng(seed).permutation(n)]
    return Scenario(name=f"packing_{n}", starts=starts, goals=goals, safety_radius=rs, max_steps=4000)


def row(label: str, sc: Scenario, assignment: str, max_steps: int) -> dict:
    t0 = time.perf_counter()
    res = simulate(sc.replace(assignment=assignment), max_steps=max_steps)
    m = res.metrics
    return {
        "scene": label,
        "assignment": assignment,
        "success": f"{m['reached']}/{m['n_robots']}",
        "makespan_s": m["makespan_s"],
        "steps": m["steps"],
        "ever_stuck": m["robots_ever_stuck"],
        "min_distance": m["min_distance"],
        "collisions": m["collisions"],
        "swaps": m.get("goal_swaps", 0),
        "wall_s": time.perf_counter() - t0,
    }


def lifelong_row(n: int, controller: str, duration: float) -> dict:
    sc = scenarios.warehouse(n=n, duration_s=duration, seed=0)
    t0 = time.perf_counter()
    res = simulate(sc, controller)
    m = res.metrics
    return {
        "n": n,
        "controller": controller,
        "tasks": m["tasks_completed"],
        "throughput_per_min": m["throughput_per_min"],
        "mean_task_time_s": m["mean_task_time_s"],
        "collisions": m["collisions"],
        "min_distance": m["min_distance"],
        "wall_s": time.perf_counter() - t0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    scenes = [
        ("circle_100", scenarios.circle(n=100, center_radius=None), 3000),
        ("packing_61", packing(61), 3000),
        ("formation_500", scenarios.formation(n=500), 3000),
    ]
    if not args.quick:
        scenes.insert(1, ("circle_1000", scenarios.circle(n=1000, radius=200.0, center_radius=None), 6000))
    print(
        "| scene | assignment | arrived | makespan s | robots ever stuck | min distance m | collisions | goal swaps |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for label, sc, steps in scenes:
        for assignment in ("labelled", "unlabelled"):
            r = row(label, sc, assignment, steps)
            mk = f"{r['makespan_s']:.1f}" if r["makespan_s"] is not None else "-"
            print(
                f"| {label} | {assignment} | {r['success']} | {mk} | {r['ever_stuck']} | {r['min_distance']:.4f} "
                f"| {r['collisions']} | {r['swaps'] or 0} |",
                flush=True,
            )
    print()
    print("| robots | controller | tasks in 120 s | throughput /min | mean task time s | collisions | min distance m |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    sizes = (50,) if args.quick else (50, 500)
    for n in sizes:
        for controller in ("geometric", "orca", "orca+shield"):
            try:
                r = lifelong_row(n, controller, 120.0)
            except ImportError as exc:  # the orca extra is not installed
                print(f"| {n} | {controller} | (skipped: {exc}) |")
                continue
            print(
                f"| {n} | {controller} | {r['tasks']} | {r['throughput_per_min']:.1f} | {r['mean_task_time_s']:.1f} "
                f"| {r['collisions']} | {r['min_distance']:.3f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
