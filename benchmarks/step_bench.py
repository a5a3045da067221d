"""Time one simulation step (cells + geometric controller) against the spec's method.

The spec's method (section IV-B) builds each robot's cell with shapely by
intersecting the workspace with all N-1 buffered half-planes, O(N^2) per step.
At N >= 1,000 that takes seconds per step, so it is timed on a random sample of
robots and scaled up to N (the per-robot cost is the same for every robot).

Usage::

    python benchmarks/step_bench.py [--sizes 100 1000 10000] [--repeats 7]

Prints a markdown table: median per-step time of bvcnav and of the spec's
method, and their ratio, measured in the same run.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points

from bvcnav import compute_cells, scenarios
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.neighbours import default_backend


def scene(kind: str, n: int):
    if kind == "circle":
        sc = scenarios.circle(n, radius=20.0 * max(1.0, n / 100), seed=0)
    else:
        sc = scenarios.random(n, seed=0)
    return sc


def bvcnav_step(sc, p, neighbours="auto"):
    bounds = None if sc.workspace is not None else open_plane_bounds(p, sc.goals)
    cells = compute_cells(p, sc.safety_radius, sc.workspace, bounds=bounds, neighbours=neighbours)
    nxt, _ = geometric_step(cells, p, sc.goals, sc.max_speed * sc.dt)
    return nxt


def spec_robot(i, p, goals, rs, region):
    """The spec's cell + closest point for robot i: shapely, all N-1 half-planes."""
    cell = region
    big = 1e7
    pi = p[i]
    for j in range(len(p)):
        if j == i:
            continue
        d = p[j] - pi
        dist = np.hypot(*d)
        nrm = d / dist
        c = nrm @ pi + 0.5 * dist - rs
        t = np.array([-nrm[1], nrm[0]])
        b = nrm * c
        cell = cell.intersection(Polygon([b + big * t, b - big * t, b - big * t - big * nrm, b + big * t - big * nrm]))
    target = Point(goals[i])
    if cell.contains(target):
        return goals[i]
    return np.array(nearest_points(cell, target)[0].coords[0])


def time_median(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), float(np.percentile(ts, 75) - np.percentile(ts, 25))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--spec-sample", type=int, default=20, help="robots timed for the spec method when N > 100")
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"python {platform.python_version()}, shapely {shapely.__version__}"
    )
    rows = []
    for kind in ("circle", "random"):
        for n in args.sizes:
            sc = scene(kind, n)
            p = np.array(sc.starts)
            bvcnav_step(sc, p)  # compile / warm up
            med, iqr = time_median(lambda sc=sc, p=p: bvcnav_step(sc, p), args.repeats)
            qhull, _ = time_median(lambda sc=sc, p=p: bvcnav_step(sc, p, "qhull"), args.repeats)
            region = Polygon(sc.workspace if sc.workspace is not None else open_plane_bounds(p, sc.goals))
            sample = np.arange(n) if n <= 100 else np.random.default_rng(0).choice(n, args.spec_sample, replace=False)
            t0 = time.perf_counter()
            for i in sample:
                spec_robot(i, p, sc.goals, sc.safety_radius, region)
            spec = (time.perf_counter() - t0) * n / len(sample)
            note = "" if n <= 100 else f" (sample of {len(sample)}, scaled)"
            rows.append((kind, n, med * 1e3, iqr * 1e3, qhull * 1e3, spec * 1e3, spec / med, note))
            print(
                f"{kind:7s} N={n:6d}: bvcnav {med * 1e3:9.3f} ms (IQR {iqr * 1e3:.3f}), "
                f"spec {spec * 1e3:12.1f} ms{note}, ratio {spec / med:9.0f}x",
                flush=True,
            )
    print()
    print(
        f"| scene | N | bvcnav step, median ms (IQR), {default_backend()} | bvcnav, qhull backend, ms "
        "| spec's method (shapely, all pairs) ms | speed-up |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for kind, n, med, iqr, qhull, spec, ratio, note in rows:
        print(f"| {kind} | {n:,} | {med:.2f} ({iqr:.2f}) | {qhull:.2f} | {spec:,.0f}{note} | {ratio:,.0f}x |")


if __name__ == "__main__":
    main()
