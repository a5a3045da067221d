"""Corridor family: two groups swap ends through a corridor two or three lanes wide.

Usage::

    python benchmarks/corridor_bench.py                       # every variant, geometric mpc ilqr + ORCA refs
    python benchmarks/corridor_bench.py --only closed_10_w6_L8 --controllers ilqr
    python benchmarks/corridor_bench.py --set arrival_order=true   # DeadlockOptions override
    python benchmarks/corridor_bench.py --no-refs --workers 2

Variants (``r_s = 0.2 m``, ``v = 1 m/s``, ``dt = 0.2 s``, 3000-step cap):

``closed_K_wW_LL``
    A closed corridor: the workspace is one rectangular region ``L`` m long and
    ``W r_s`` wide (``erode=True``); ``K`` robots at each end stand in as many
    lanes as fit (pitch ``2 r_s + 0.05 m``, rows 0.5 m apart) and the two groups
    swap ends, each robot to the mirror slot of its own (its goal is a start of
    the other group). Goals fill the width, so robots parked at goals close
    lanes: the robot deepest in its group goes deepest.
``deadend_K_wW_LL``
    The left group of ``closed_K_wW_LL`` alone (``K`` robots) enters the far
    end of the closed corridor, each robot to the mirror slot of its start:
    the arrival-order problem without oncoming robots (1500-step cap).
``open_K_wW``
    The two-room dumbbell: two 5 m rooms joined by a 4 m corridor ``W r_s``
    wide, a non-convex workspace polygon; ``K`` robots per room swap rooms.

Seeds (``_sS``) perturb the starts by up to ``0.02 m`` (along a closed corridor; goals unchanged).
Printed per variant x controller: robots arrived, makespan (s), and the
straight-line bound; ORCA (plain, with its collisions) and ``orca+shield``
as references in the same run.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from bvcnav import DeadlockOptions, Scenario, simulate
from liveness_suite import parse_set  # the script's directory is on sys.path

RS = 0.2
CAP = 3000


def closed(per_side: int, width_rs: float, length: float, seed: int = 0) -> Scenario:
    """A closed corridor ``length`` m long, ``width_rs * r_s`` wide; the end groups swap."""
    w = width_rs * RS
    lanes = max(1, int((w - 2 * RS) / (2 * RS + 0.05)) + 1)
    ys = np.linspace(-(w / 2 - RS - 0.01), w / 2 - RS - 0.01, lanes) if lanes > 1 else np.zeros(1)
    a = [[-length / 2 + 0.3 + 0.5 * (i // lanes), ys[i % lanes]] for i in range(per_side)]
    b = [[length / 2 - 0.3 - 0.5 * (i // lanes), ys[i % lanes]] for i in range(per_side)]
    starts, goals = np.array(a + b), np.array(b + a)
    if seed:  # along the corridor only: the outer lanes are 0.01 m from the eroded walls
        starts[:, 0] += np.random.default_rng(seed).uniform(-0.02, 0.02, len(starts))
    h, x = w / 2, length / 2
    return Scenario(
        name=f"closed_{per_side}_w{width_rs:g}_L{length:g}" + (f"_s{seed}" if seed else ""),
        starts=starts,
        goals=goals,
        regions=[[[-x, -h], [x, -h], [x, h], [-x, h]]],
        erode=True,
        safety_radius=RS,
        max_steps=CAP,
    )


def dead_end(per_side: int, width_rs: float, length: float, seed: int = 0) -> Scenario:
    """The left group of :func:`closed` alone enters the corridor's far end (1500-step cap)."""
    sc = closed(per_side, width_rs, length, seed)
    n = sc.n_robots // 2
    return Scenario(
        name=f"deadend_{per_side}_w{width_rs:g}_L{length:g}" + (f"_s{seed}" if seed else ""),
        starts=np.asarray(sc.starts)[:n],
        goals=np.asarray(sc.goals)[:n],
        regions=sc.regions,
        erode=True,
        safety_radius=RS,
        max_steps=CAP // 2,
    )


def dumbbell(per_side: int, width_rs: float, seed: int = 0, clen: float = 4.0, room: float = 5.0) -> Scenario:
    """Two ``room`` m square rooms joined by a corridor ``clen`` m long; the groups swap rooms."""
    w, h = width_rs * RS, room
    poly = [[0, 0], [room, 0], [room, h / 2 - w / 2], [room + clen, h / 2 - w / 2], [room + clen, 0],
            [2 * room + clen, 0], [2 * room + clen, h], [room + clen, h], [room + clen, h / 2 + w / 2],
            [room, h / 2 + w / 2], [room, h], [0, h]]  # fmt: skip
    a = [[0.8 + 0.7 * (i // 4), 1.0 + 1.0 * (i % 4)] for i in range(per_side)]
    b = [[2 * room + clen - 0.8 - 0.7 * (i // 4), 1.0 + 1.0 * (i % 4)] for i in range(per_side)]
    starts, goals = np.array(a + b), np.array(b + a)
    if seed:
        starts = starts + np.random.default_rng(seed).uniform(-0.02, 0.02, starts.shape)
    return Scenario(
        name=f"open_{per_side}_w{width_rs:g}" + (f"_s{seed}" if seed else ""),
        starts=starts,
        goals=goals,
        workspace=poly,
        erode=True,
        safety_radius=RS,
        max_steps=CAP,
    )


def variants(full: bool = False) -> dict[str, Scenario]:
    """The family by name (``full``: seeds 1 and 2 of every variant too)."""
    out = []
    for seed in (0, 1, 2) if full else (0,):
        for k, w, length in (
            (4, 6.0, 4.0),
            (6, 6.0, 4.0),
            (6, 6.0, 6.0),
            (8, 6.0, 6.0),
            (10, 6.0, 8.0),
            (8, 5.5, 8.0),
            (10, 6.5, 8.0),
            (10, 7.0, 8.0),
            (6, 8.0, 4.0),
            (10, 8.0, 6.0),
            (10, 10.0, 6.0),
        ):
            out.append(closed(k, w, length, seed))
        for k, w, length in ((4, 6.0, 4.0), (6, 6.0, 4.0), (8, 6.0, 6.0), (8, 5.5, 8.0), (10, 6.5, 8.0),
                             (10, 8.0, 6.0), (10, 10.0, 6.0)):  # fmt: skip
            out.append(dead_end(k, w, length, seed))
        for k, w in ((5, 4.0), (6, 6.0), (10, 6.0), (10, 8.0), (10, 10.0)):
            out.append(dumbbell(k, w, seed))
    return {s.name: s for s in out}


def straight_bound(sc: Scenario) -> float:
    """Longest straight start-goal distance over ``max_speed`` (s)."""
    return float(np.hypot(*(np.asarray(sc.goals) - np.asarray(sc.starts)).T).max() / sc.max_speed)


def run_one(job):
    name, controller, overrides = job
    sc = variants(full=True)[name]
    t0 = time.perf_counter()
    kw = {}
    if controller in ("geometric", "mpc", "ilqr") and overrides:
        kw["deadlock"] = DeadlockOptions(**overrides)
    m = simulate(sc, controller, **kw).metrics
    wall = time.perf_counter() - t0
    return name, controller, int(m["reached"]), sc.n_robots, float(m["steps"] * sc.dt), int(m["collisions"]), wall


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", help="variant names (default: all)")
    ap.add_argument("--full", action="store_true", help="seeds 1 and 2 too")
    ap.add_argument("--controllers", nargs="*", default=["geometric", "mpc", "ilqr"])
    ap.add_argument("--no-refs", action="store_true", help="skip orca and orca+shield")
    ap.add_argument("--set", nargs="*", default=[], help="DeadlockOptions overrides key=value")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    overrides = parse_set(args.set)
    names = args.only or list(variants(args.full))
    ctrls = list(args.controllers) + ([] if args.no_refs else ["orca", "orca+shield"])
    jobs = [(n, c, overrides) for n in names for c in ctrls]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as ex:
            rows = list(ex.map(run_one, jobs))
    else:
        rows = [run_one(j) for j in jobs]
    res = {(r[0], r[1]): r for r in rows}
    print("| variant | N | bound s | " + " | ".join(ctrls) + " |")
    print("|---|---:|---:|" + "---|" * len(ctrls))
    totals = {c: [0, 0] for c in ctrls}
    for n in names:
        sc = variants(full=True)[n]
        cells = []
        for c in ctrls:
            _, _, reached, total, t, coll, _ = res[(n, c)]
            totals[c][0] += reached
            totals[c][1] += total
            cell = f"{t:.1f}" if reached == total else f"FAIL {reached}/{total}"
            cells.append(cell + (f" c{coll}" if coll else ""))
        print(f"| {n} | {sc.n_robots} | {straight_bound(sc):.1f} | " + " | ".join(cells) + " |", flush=True)
    print("| arrived | | | " + " | ".join(f"{a}/{b}" for a, b in totals.values()) + " |")
    wall = sum(r[6] for r in rows)
    print(f"\nwall {wall:.0f} s summed over runs")


if __name__ == "__main__":
    main()
