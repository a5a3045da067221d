"""Mixed fleets: runs against ORCA with per-agent radii, and the cost of exact mixed cells.

Two tables, measured in the same run:

1. Runs (``mixed`` and ``mixed_circle``, 60 robots of radii 0.15 / 0.3 / 0.6 m
   at 1.5 / 1.0 / 0.5 m/s): success, makespan, minimum distance normalised by
   ``r_i + r_j``, pair-steps overlapping (``d_ij < r_i + r_j``), ms per step,
   for the geometric BVC controller and for ORCA (RVO2 through ``pyrvo``)
   with each agent's own radius and top speed.
2. One step (cells + geometric controller) at N = 1,000 and 10,000 on a
   jittered grid, mixed radii vs every robot at one radius (the same
   positions): the overhead of completing the candidate neighbours
   (:func:`bvcnav.geometry.neighbours.binding_candidates`). Also ORCA's bare
   ``do_step`` with per-agent radii on the same positions.

Usage::

    python benchmarks/mixed_bench.py [--sizes 1000 10000] [--repeats 7] [--robots 60]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from bvcnav import compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.base import StepInput, StepOutput
from bvcnav.controllers.baselines import ORCAController, u_goal
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.neighbours import default_backend

CLASSES = np.array([0.15, 0.3, 0.6])
SPEEDS = np.array([1.5, 1.0, 0.5])


class MixedORCA(ORCAController):
    """RVO2's ORCA with each agent's own radius and top speed."""

    name = "orca(per-agent)"

    def reset(self, scenario) -> None:
        super().reset(scenario)
        for k, (r, v) in enumerate(zip(scenario.robot_radii, scenario.robot_speeds)):
            self._sim.set_agent_radius(k, float(r))
            self._sim.set_agent_max_speed(k, float(v))

    def step(self, inp: StepInput) -> StepOutput:
        sc = self.scenario
        sim = self._sim
        p = inp.positions
        pref = u_goal(p, inp.targets, sc.robot_speeds, sc.dt)
        vel = np.zeros_like(p) if self._last is None else (p - self._last) / sc.dt
        for k in range(len(p)):
            sim.set_agent_position(k, (float(p[k, 0]), float(p[k, 1])))
            sim.set_agent_velocity(k, (float(vel[k, 0]), float(vel[k, 1])))
            sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))
        sim.do_step()
        new_v = np.array([sim.get_agent_velocity(k).to_tuple() for k in range(len(p))], dtype=float)
        self._last = p.copy()
        return StepOutput(p + new_v * sc.dt)


def runs_table(n: int) -> list[str]:
    rows = [
        "| scenario | controller | success | reached | makespan (s) | min d/(r_i+r_j) | overlapping pair-steps "
        "| ms/step |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for sc in (scenarios.mixed(n, seed=0), scenarios.mixed_circle(n)):
        for name, ctrl in (("bvc geometric", "geometric"), ("orca, per-agent radii", MixedORCA())):
            m = simulate(sc, ctrl, max_steps=3000).metrics
            mk = f"{m['makespan_s']:.1f}" if m["makespan_s"] is not None else "-"
            rows.append(
                f"| {sc.name}({n}) | {name} | {'yes' if m['success'] else 'no'} | {m['reached']}/{n} | {mk} | "
                f"{m['min_normalised_distance']:.4f} | {m['collisions']} | {m['mean_step_ms']:.2f} |"
            )
    return rows


def grid_scene(n: int, rng: np.random.Generator):
    """n robots on a jittered grid of pitch 1.3 m (pairs >= 1.22 m: any two classes fit)."""
    side = int(np.ceil(np.sqrt(n)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.3
    p = g + rng.uniform(-0.04, 0.04, g.shape)
    k = rng.integers(0, 3, n)
    goals = p + rng.normal(0, 2.0, p.shape)
    return p, CLASSES[k], SPEEDS[k], goals


def step_ms(p, radii, speeds, goals, dt, repeats):
    bounds = open_plane_bounds(p, goals)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cells = compute_cells(p, radii, bounds=bounds)
        geometric_step(cells, p, goals, speeds * dt)
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), len(cells.neighbour_idx)


def orca_ms(p, radii, speeds, goals, dt, repeats):
    import pyrvo

    sim = pyrvo.RVOSimulator(dt, 3.0, 10, 2.0, 1.0, 0.3, 1.0)
    for k, (x, y) in enumerate(p):
        sim.add_agent((float(x), float(y)))
        sim.set_agent_radius(k, float(radii[k]))
        sim.set_agent_max_speed(k, float(speeds[k]))
    pref = u_goal(p, goals, speeds, dt)
    for k in range(len(p)):
        sim.set_agent_pref_velocity(k, (float(pref[k, 0]), float(pref[k, 1])))
    times = []
    for _ in range(repeats):
        for k in range(len(p)):  # same snapshot every repeat
            sim.set_agent_position(k, (float(p[k, 0]), float(p[k, 1])))
        t0 = time.perf_counter()
        sim.do_step()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def scaling_table(sizes, repeats) -> list[str]:
    rows = [
        "| N | one radius (ms) | mixed radii (ms) | ratio | candidates one / mixed | ORCA per-agent do_step (ms) |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    rng = np.random.default_rng(0)
    for n in sizes:
        p, r, v, goals = grid_scene(n, rng)
        step_ms(p, r, v, goals, 0.2, 1)  # warm caches
        equal, e_edges = step_ms(p, np.full(n, 0.3), v, goals, 0.2, repeats)
        mixed, m_edges = step_ms(p, r, v, goals, 0.2, repeats)
        orca = orca_ms(p, r, v, goals, 0.2, max(3, repeats // 2))
        rows.append(
            f"| {n:,} | {equal:.1f} | {mixed:.1f} | {mixed / equal:.2f} | {e_edges:,} / {m_edges:,} | {orca:.1f} |"
        )
    return rows


def weights_table(n: int, seeds=(0, 1, 2)) -> list[str]:
    """Egoistic vs altruistic robots (Pierson et al. 2020): weight 3 vs 1 in the same crowd.

    A robot's weight is its share of each pair's free gap, so heavier robots get
    larger cells. Every second robot of ``scenarios.circle(n)`` (no center region)
    is egoistic; path length ratio and arrival time per class, over seeds.
    """
    rows = [
        "| robots | class | weight | path length ratio (mean over robots) | mean arrival time s | collisions |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    stats: dict[str, list] = {"egoistic": [], "altruistic": []}
    arrivals: dict[str, list] = {"egoistic": [], "altruistic": []}
    collisions = 0
    for seed in seeds:
        base = scenarios.circle(n=n, center_radius=None, seed=seed)
        w = np.where(np.arange(n) % 2 == 0, 3.0, 1.0)
        res = simulate(base.replace(weights=w))
        collisions += res.metrics["collisions"]
        p = res.positions
        length = np.linalg.norm(np.diff(p, axis=0), axis=2).sum(axis=0)
        straight = np.linalg.norm(base.goals - base.starts, axis=1)
        near = np.linalg.norm(p - base.goals[None], axis=2) <= base.goal_tolerance
        first = np.where(near.any(axis=0), near.argmax(axis=0), len(p) - 1) * base.dt
        for name, mask in (("egoistic", w > 1), ("altruistic", w == 1)):
            stats[name].extend((length / straight)[mask])
            arrivals[name].extend(first[mask])
    for name, weight in (("egoistic", 3.0), ("altruistic", 1.0)):
        rows.append(
            f"| {n} | {name} | {weight:g} | {np.mean(stats[name]):.3f} | {np.mean(arrivals[name]):.1f} | {collisions} |"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--robots", type=int, default=60)
    args = ap.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, neighbours backend {default_backend()}")
    print()
    print("\n".join(runs_table(args.robots)))
    print()
    print("\n".join(weights_table(args.robots)))
    print()
    print("\n".join(scaling_table(args.sizes, args.repeats)))


if __name__ == "__main__":
    main()
