"""Junction benchmark: crossing traffic at a 4-way intersection of two corridors.

Usage::

    python benchmarks/junction_bench.py         # 10 per arm, 3 m; geometric mpc ilqr orca+shield orca
    python benchmarks/junction_bench.py --per-arm 6 12 --width 1.6 4 --seeds 0 1 --turning 0 0.3
    python benchmarks/junction_bench.py --controllers geometric orca --deadlock crossing_yield=true

The scene (:func:`intersection`): two bars ``width`` wide and ``2 arm`` long
(46 m by default) cross at the origin as ``workspace.regions``. Each arm holds
``per_arm`` robots in two files, the first row ``first`` m from the centre,
rows ``row`` m apart, jittered by U[-0.05, 0.05] m (``seed``); each robot goes
straight across to the mirror image of its start in the opposite arm, or, with
probability ``turning``, to the arm on its left or right, half a row further out
(straight on where that goal would touch one drawn before).
``r_s`` 0.3 m, ``max_speed`` 1 m/s, ``dt`` 0.2 s.

Columns: success, makespan (s), makespan / orca+shield and / plain ORCA in the
same run, min ``d_ij / 2 r_s``, robots ever stuck, wall time. Plain ORCA is
RVO2 with the navigation rules off (it collides: the c column).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bvcnav import Scenario, simulate
from liveness_suite import NO_RESOLUTION


def intersection(
    per_arm: int = 10,
    width: float = 3.0,
    *,
    arm: float = 23.0,
    seed: int = 0,
    turning: float = 0.0,
    first: float = 5.0,
    row: float = 1.5,
    safety_radius: float = 0.3,
) -> Scenario:
    """Two crossing corridors with ``per_arm`` robots per arm going across (module docstring)."""
    rng = np.random.default_rng(seed)
    h = width / 2
    bars = (
        np.array([[-arm, -h], [arm, -h], [arm, h], [-arm, h]]),
        np.array([[-h, -arm], [h, -arm], [h, arm], [-h, arm]]),
    )
    files = 2 if width >= 6 * safety_radius + 0.4 else 1
    lat = np.linspace(-1, 1, files) * (h - safety_radius - 0.2) * (files > 1)
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    starts, goals = [], []
    for a in range(4):
        d, p = dirs[a], np.array([-dirs[a][1], dirs[a][0]])
        for k in range(per_arm):
            along, side = first + row * (k // files), lat[k % files]
            s = d * along + p * side + rng.uniform(-0.05, 0.05, 2)
            b = (a + 2) % 4
            goal = dirs[b] * along - np.array([-dirs[b][1], dirs[b][0]]) * side
            if rng.uniform() < turning:  # half a row further out on the arm to the left or right
                b = (a + int(rng.choice([1, 3]))) % 4
                turned = dirs[b] * (along + 0.5 * row) - np.array([-dirs[b][1], dirs[b][0]]) * side
                if all(np.hypot(*(turned - g)) >= 2 * safety_radius + 0.1 for g in goals):
                    goal = turned
            goals.append(goal)
            starts.append(s)
    return Scenario(
        name=f"intersection_{per_arm}_{width:g}_s{seed}",
        starts=np.array(starts),
        goals=np.array(goals),
        dt=0.2,
        safety_radius=safety_radius,
        max_speed=1.0,
        goal_tolerance=0.05,
        max_steps=1500,
        regions=bars,
    )


#: Baselines of the ratio columns.
BASELINES = ("orca+shield", "orca")


def run(sc: Scenario, controller: str, deadlock: dict) -> dict:
    if controller == "orca":
        res = simulate(sc, controller="orca", deadlock=NO_RESOLUTION)
    else:
        res = simulate(sc, controller=controller, deadlock=deadlock or None)
    m = res.metrics
    return {
        "success": bool(m["success"]),
        "makespan": m["makespan_s"],
        "reached": m["reached"],
        "min": m["min_normalised_distance"],
        "stuck": m.get("robots_ever_stuck", 0),
        "collisions": m["collisions"],
    }


def _value(s: str):
    low = s.lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(s)
    except ValueError:
        return float(s)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-arm", nargs="+", type=int, default=[10])
    ap.add_argument("--width", nargs="+", type=float, default=[3.0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--turning", nargs="+", type=float, default=[0.0])
    ap.add_argument("--controllers", nargs="+", default=["geometric", "mpc", "ilqr", "orca+shield", "orca"])
    ap.add_argument("--deadlock", nargs="*", default=[], help="KEY=VALUE DeadlockOptions for the BVC controllers")
    args = ap.parse_args(argv)
    deadlock = {k: _value(v) for k, v in (kv.split("=", 1) for kv in args.deadlock)}
    print("| scene | controller | reached | makespan s | / orca+shield | / orca | min d / 2 r_s | collisions | stuck |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    ratios: dict[str, list[float]] = {}
    for n in args.per_arm:
        for w in args.width:
            for seed in args.seeds:
                for turn in args.turning:
                    sc = intersection(n, w, seed=seed, turning=turn)
                    rows = {c: run(sc, c, deadlock) for c in args.controllers}
                    ref = {b: rows[b]["makespan"] if b in rows and rows[b]["success"] else None for b in BASELINES}
                    for c, r in rows.items():
                        rs = [r["makespan"] / ref[b] if ref[b] and r["success"] else float("nan") for b in BASELINES]
                        if not c.startswith("orca"):
                            ratios.setdefault(c, []).append(rs[1])
                        span = "-" if r["makespan"] is None else f"{r['makespan']:.1f}"
                        print(
                            f"| {sc.name}_t{turn:g} | {c} | {r['reached']}/{sc.n_robots} | {span} | {rs[0]:.2f} |"
                            f" {rs[1]:.2f} | {r['min']:.4f} | {r['collisions']} | {r['stuck']} |",
                            flush=True,
                        )
    for c, v in ratios.items():
        v = [x for x in v if x == x] or [float("nan")]
        print(f"{c}: makespan / plain ORCA worst {max(v):.2f}, median {statistics.median(v):.2f} ({len(v)} scenes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
