"""Noisy, delayed sensing: collision rate, min true distance, success and makespan.

``python benchmarks/sensing_bench.py [--quick] [--scene circle|random] [--sigmas 0,0.05] [--delays 0,2]``:
circle(100) and a dense random crowd (60 robots in a 11 m box), Gaussian noise
sigma in {0, 0.02, 0.05, 0.1} m, delta in {1e-2, 1e-3}, delay 0 to 2 steps,
sensing range 4 m. Rows: the chance-constrained cells (``compensate = true``),
plain BVC on the same estimates (``compensate = false``) and ORCA fed the
same noisy, delayed positions (:meth:`bvcnav.sensing.Sensor.snapshot`; needs
the ``orca`` extra). Every metric is on true positions. Prints a markdown
table. Not timed; not part of the test suite.
"""

from __future__ import annotations

import argparse
import itertools

import bvcnav
from bvcnav import scenarios
from bvcnav.sensing import SensingModel


def _row(name, sc, model, label, controller, max_steps):
    m = bvcnav.simulate(sc, controller, sensing=model, max_steps=max_steps).metrics
    span = f"{m['makespan_s']:.1f}" if m["makespan_s"] is not None else "-"
    return (
        f"| {name} | {label} | {model.noise_std:g} | {model.delay_steps} | {m['collision_rate']:.1e} "
        f"| {m['collision_pair_steps']} | {m['min_distance']:.3f} | {m['reached']}/{m['n_robots']} | {span} |"
    )


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="sigma in {0, 0.05}, delay 0 only")
    ap.add_argument("--scene", choices=("circle", "random", "both"), default="both")
    ap.add_argument("--sigmas", type=_floats, default=(0.0, 0.02, 0.05, 0.1))
    ap.add_argument("--delays", type=lambda t: tuple(int(x) for x in t.split(",")), default=(0, 1, 2))
    ap.add_argument("--no-orca", action="store_true")
    ap.add_argument("--max-steps", type=int, default=3000)
    args = ap.parse_args()
    sigmas, delays = ((0.0, 0.05), (0,)) if args.quick else (args.sigmas, args.delays)
    scenes = {}
    if args.scene in ("circle", "both"):
        scenes["circle(100)"] = scenarios.circle(n=100)
    if args.scene in ("random", "both"):
        scenes["random(60)"] = scenarios.random(60, seed=0)
    print(
        "| scene | controller | sigma (m) | delay (steps) | collision rate | colliding pair-steps "
        "| min true distance (m) | reached | makespan (s) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for (name, sc), sigma, delay in itertools.product(scenes.items(), sigmas, delays):
        base = {"noise_std": sigma, "delay_steps": delay, "range": 4.0}
        for delta in (1e-2, 1e-3) if sigma > 0 else (1e-2,):
            model = SensingModel(**base, collision_probability=delta)
            label = f"chance BVC, delta={delta:g}" if sigma > 0 else "chance BVC"
            print(_row(name, sc, model, label, "geometric", args.max_steps), flush=True)
        plain = SensingModel(**base, compensate=False)
        print(_row(name, sc, plain, "plain BVC", "geometric", args.max_steps), flush=True)
        if not args.no_orca:
            print(_row(name, sc, plain, "ORCA", "orca", args.max_steps), flush=True)


if __name__ == "__main__":
    main()
