"""Set-up time of obstacle-heavy scenes: validation (the reachability check's roadmap) and Simulator.

Grid maps in the style of the MovingAI multi-agent path-finding benchmarks (1 m cells,
blocked cells merged into horizontal runs) and Menge's maze. Each scene is built with
the grid-binned segment kernel (``bvcnav.geometry.segment_kernels.segments_clear_grid_kernel``,
the default from ``convex._GRID_MIN_POLYGONS`` obstacles) and with the all-polygons kernel,
alternately, in the same process; the first 20 steps' positions are compared (identical).

    python benchmarks/setup_bench.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import hashlib
import time

import numpy as np

from bvcnav import Scenario, Simulator, scenarios
from bvcnav.geometry import convex
from bvcnav.navigation import routing


def grid_map(size: int, density: float, n: int, seed: int, rs: float = 0.3) -> Scenario:
    """Random grid map: ``size`` x ``size`` cells of 1 m, ``density`` blocked, ``n`` robots on free cell centres."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size)) < density
    obstacles = []
    for y in range(size):
        x = 0
        while x < size:
            if not blocked[y, x]:
                x += 1
                continue
            x0 = x
            while x < size and blocked[y, x]:
                x += 1
            obstacles.append(np.array([[x0, y], [x, y], [x, y + 1], [x0, y + 1]], dtype=float))
    free = np.argwhere(~blocked)[rng.permutation(int((~blocked).sum()))[: 2 * n]][:, ::-1] + 0.5
    box = np.array([[0, 0], [size, 0], [size, size], [0, size]], dtype=float)
    return Scenario(
        name=f"grid{size}_{density}_{n}_s{seed}", starts=free[:n], goals=free[n:], safety_radius=rs,
        dt=0.2, workspace=box, obstacles=obstacles,
    )  # fmt: skip


SCENES = {
    "menge_maze": scenarios.menge_maze,
    "grid32 (density 0.15, 30 robots)": lambda: grid_map(32, 0.15, 30, 1),
    "grid48 (density 0.15, 40 robots)": lambda: grid_map(48, 0.15, 40, 1),
}


def _once(make) -> tuple[float, float, str]:
    routing._ROADMAPS.clear()  # no roadmap kept from the previous build
    t = time.perf_counter()
    sc = make()
    t_validate = time.perf_counter() - t
    t = time.perf_counter()
    sim = Simulator(sc)
    t_sim = time.perf_counter() - t
    for _ in range(20):
        sim.step()
    return t_validate, t_sim, hashlib.sha1(sim.positions.tobytes()).hexdigest()[:12]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    default = convex._GRID_MIN_POLYGONS
    print(
        "| scene | obstacles | validation, grid kernel (s) | all polygons (s) | ratio "
        "| Simulator, grid (s) | all polygons (s) | same run |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for name, make in SCENES.items():
        runs: dict[str, list] = {"grid": [], "plain": []}
        for _ in range(args.repeats):
            for mode in ("grid", "plain"):
                convex._GRID_MIN_POLYGONS = default if mode == "grid" else 10**9
                runs[mode].append(_once(make))
        convex._GRID_MIN_POLYGONS = default
        med = {m: np.median(np.array([r[:2] for r in v]), axis=0) for m, v in runs.items()}
        same = len({r[2] for v in runs.values() for r in v}) == 1
        k = len(make().obstacles)
        g, p = med["grid"], med["plain"]
        verdict = "identical" if same else "DIFFERENT"
        print(f"| {name} | {k} | {g[0]:.2f} | {p[0]:.2f} | {p[0] / g[0]:.2f}x | {g[1]:.2f} | {p[1]:.2f} | {verdict} |")


if __name__ == "__main__":
    main()
