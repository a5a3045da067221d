"""Noisy, delayed sensing: collision rate, min true distance and makespan, compensated vs plain BVC.

``python benchmarks/sensing_bench.py [--quick]``: circle(100) and a dense random
crowd (60 robots), Gaussian noise sigma in {0, 0.02, 0.05, 0.1} m, delta in
{1e-2, 1e-3}, delay 0 or 2 steps; ``plain`` is buffered Voronoi cells built from
the same estimates without the buffer growth (``compensate = false``).
Prints a markdown table. Not timed; not part of the test suite.
"""

from __future__ import annotations

import argparse
import itertools

import bvcnav
from bvcnav import scenarios
from bvcnav.sensing import SensingModel


def _row(name, sc, model, label, max_steps):
    m = bvcnav.simulate(sc, sensing=model, max_steps=max_steps).metrics
    span = f"{m['makespan_s']:.1f}" if m["makespan_s"] is not None else f"- ({m['reached']}/{m['n_robots']})"
    return (
        f"| {name} | {label} | {model.noise_std:g} | {model.delay_steps} | {m['collision_rate']:.2e} "
        f"| {m['collision_rate_near']:.2e} | {m['collision_pair_steps']} | {m['min_distance']:.3f} | {span} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="sigma in {0, 0.05}, delay 0 only")
    ap.add_argument("--max-steps", type=int, default=2000)
    args = ap.parse_args()
    sigmas = (0.0, 0.05) if args.quick else (0.0, 0.02, 0.05, 0.1)
    delays = (0,) if args.quick else (0, 2)
    scenes = {"circle(100)": scenarios.circle(n=100), "random(60, dense)": scenarios.random(60, seed=0)}
    print(
        "| scene | cells | sigma (m) | delay | collision rate (in range) | rate (near pairs) "
        "| colliding pair-steps | min true distance (m) | makespan (s) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for (name, sc), sigma, delay in itertools.product(scenes.items(), sigmas, delays):
        base = {"noise_std": sigma, "delay_steps": delay, "range": 4.0}
        print(_row(name, sc, SensingModel(**base, compensate=False), "plain BVC", args.max_steps), flush=True)
        for delta in (1e-2, 1e-3) if sigma > 0 else (1e-2,):
            model = SensingModel(**base, collision_probability=delta)
            print(_row(name, sc, model, f"chance, delta={delta:g}", args.max_steps), flush=True)


if __name__ == "__main__":
    main()
