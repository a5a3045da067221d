"""One-lane doors the liveness suite does not use: widths, depths, robot counts and seeds not tuned on.

Usage::

    python benchmarks/doors_extra.py                      # the whole grid (162 scenes), BVC and ORCA
    python benchmarks/doors_extra.py --width 2.5 --k 3 5   # a slice of it
    python benchmarks/doors_extra.py --save after.json --against before.json   # per-run before/after

Scene ``door_w{width}_d{depth}_{k}_s{seed}``: two 6 m rooms in a box joined by a door ``width`` r_s
wide (2.5, 3, 3.5: one lane, ``w - 2 r_s < 4 r_s``) and ``depth`` m deep (0.6, 1, 2) between two wall
obstacles; ``k`` = 1..6 robots each way start 3 m from the door (0.8 m apart across it) and swap sides;
seeds 3-5 perturb the starts by up to 0.01 m. ``r_s`` = 0.2 m, ``v dt`` = 0.1 m.

Every scene runs with the geometric BVC controller (default :class:`bvcnav.DeadlockOptions`) and with
plain ORCA (``liveness_suite.NO_RESOLUTION``: no door rule) in the same process. Columns: steps of each,
BVC / ORCA where both arrive, and with ``--against`` the BVC steps of a saved run (e.g. one saved with
``--set passage_door_deck=false``, the door rule without the on-deck waiter).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from itertools import product
from pathlib import Path

import numpy as np

from bvcnav import Scenario
from liveness_suite import _box, _parse_set, run_jobs  # the script's directory is on sys.path

RS = 0.2
WIDTHS_RS = (2.5, 3.0, 3.5)
DEPTHS_M = (0.6, 1.0, 2.0)
KS = tuple(range(1, 7))
SEEDS = (3, 4, 5)


def door_scene(k: int, width_rs: float, depth: float, seed: int, rs: float = RS) -> Scenario:
    """Two 6 m rooms joined by a door ``width_rs`` r_s wide and ``depth`` m deep; ``k`` robots each way."""
    h, d, w = 3.0, depth / 2, width_rs * rs
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -d - 3.0), ys])
    east = np.column_stack([np.full(k, d + 3.0), ys])
    starts = np.concatenate([west, east]) + np.random.default_rng(seed).uniform(-0.01, 0.01, (2 * k, 2))
    return Scenario(
        name=f"door_w{width_rs:g}_d{depth:g}_{k}_s{seed}",
        starts=starts,
        goals=np.concatenate([east, west]),
        safety_radius=rs,
        max_steps=1500,
        workspace=_box(-d - 6.0, -h, d + 6.0, h),
        obstacles=(_box(-d, -h, d, -w / 2), _box(-d, w / 2, d, h)),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--width", type=float, nargs="+", default=WIDTHS_RS, help="door widths, r_s")
    ap.add_argument("--depth", type=float, nargs="+", default=DEPTHS_M, help="door depths, m")
    ap.add_argument("--k", type=int, nargs="+", default=KS, help="robots each way")
    ap.add_argument("--seed", type=int, nargs="+", default=SEEDS)
    ap.add_argument("--no-orca", action="store_true", help="skip the ORCA runs")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (at most 2)")
    ap.add_argument("--save", help="write the per-run rows to this JSON file")
    ap.add_argument("--against", help="a JSON file of an earlier --save: its BVC steps as a 'before' column")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="DeadlockOptions of the BVC runs")
    args = ap.parse_args(argv)
    deadlock = _parse_set(args.set)
    scenes = [door_scene(k, w, d, s) for w, d, k, s in product(args.width, args.depth, args.k, args.seed)]
    jobs = [("doors_extra", sc, "bvc", deadlock) for sc in scenes]
    if not args.no_orca:
        jobs += [("doors_extra", sc, "orca", None) for sc in scenes]
    t0 = time.perf_counter()
    rows = run_jobs(jobs, args.workers)
    if args.save:
        Path(args.save).write_text(json.dumps(rows, indent=1))
    before = {}
    if args.against:
        before = {r["name"]: r for r in json.loads(Path(args.against).read_text()) if r["label"] == "bvc"}
    by = {(r["name"], r["label"]): r for r in rows}

    def steps(r) -> str:
        return "-" if r is None else (str(r["steps"]) if r["success"] else f"fail {r['reached']}/{r['n']}")

    head = "| scene | BVC before | BVC | ORCA | BVC / ORCA | BVC / before |"
    print(head + "\n" + "|---" * 6 + "|")
    vs_orca, vs_before, fails, unsafe = [], [], 0, 0
    for sc in scenes:
        b, o, pre = by[(sc.name, "bvc")], by.get((sc.name, "orca")), before.get(sc.name)
        fails += not b["success"]
        unsafe += b["collisions"] + b["violations"] + (b["min_distance"] < b["two_rs"] - 1e-9)
        r_o = b["steps"] / o["steps"] if o and o["success"] and b["success"] else None
        r_b = b["steps"] / pre["steps"] if pre and pre["success"] and b["success"] else None
        vs_orca += [r_o] if r_o else []
        vs_before += [r_b] if r_b else []
        print(
            f"| {sc.name} | {steps(pre)} | {steps(b)} | {steps(o)} "
            f"| {'-' if r_o is None else f'{r_o:.2f}'} | {'-' if r_b is None else f'{r_b:.2f}'} |"
        )
    n_orca = sum(bool(by.get((sc.name, "orca"), {}).get("success")) for sc in scenes)
    n = len(scenes)
    print(f"\nBVC success {n - fails}/{n}, unsafe runs {unsafe}; ORCA success {n_orca}/{n}")
    for label, v in (("BVC / ORCA", vs_orca), ("BVC / before", vs_before)):
        if v:
            print(f"{label}: worst {max(v):.2f}, median {np.median(v):.2f}, best {min(v):.2f} over {len(v)} runs")
    print(f"wall {time.perf_counter() - t0:.0f} s, {platform.processor() or platform.machine()}, 2 workers")
    return 0 if fails == 0 and unsafe == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
