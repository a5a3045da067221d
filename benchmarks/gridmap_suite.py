"""Grid-map suite: MovingAI-style maps (random, rooms, warehouse) as continuous obstacles.

Usage::

    python benchmarks/gridmap_suite.py --quick                 # a small subset (~2 min)
    python benchmarks/gridmap_suite.py                         # every map, seeds 0-2
    python benchmarks/gridmap_suite.py --set passage_goal_slots=false   # DeadlockOptions override
    python benchmarks/gridmap_suite.py --controllers geometric mpc --no-orca

The multi-agent path-finding benchmark maps of Stern et al. (2019, "Multi-Agent
Pathfinding: Definitions, Variants, and Benchmarks"): ``random-S-S-D`` (an
``S x S`` grid, each cell blocked with probability ``D``), ``room-32-32-4``
(rooms of ``3 x 3`` cells behind one-cell walls, one one-cell door in each
wall between two rooms) and ``warehouse`` (shelf blocks two cells thick in
rows joined by one-cell aisles, two-cell cross aisles and border). Cells are
1 m; blocked cells of a row are merged into one obstacle rectangle per run.
Robots start and end at distinct free cell centres of the largest
4-connected free component (every goal reachable), dt 0.2 s, v 1 m/s,
``r_s`` 0.25 or 0.35 m. A cell one robot wide between two blocked ones is a
one-lane passage (free width 1 m, eroded ``1 - 2 r_s < 4 r_s``); goals in such
slots are common (:mod:`bvcnav.navigation.goal_slots`).

Every scene runs with the BVC controllers (default
:class:`bvcnav.DeadlockOptions`, overridable with ``--set``) and with
``orca+shield`` (RVO2's ORCA, navigation rules off, following the same
waypoints, with the BVC safety shield). Columns per scene: success (every
robot arrived before ``max_steps``), reached, makespan (s, last arrival),
makespan / the straight-line bound (``max_i |g_i - s_i| / v``), makespan /
orca+shield's, collisions, workspace violations, the rules holding the robots
that did not arrive, wall time. Exit status 0 when every BVC run succeeds
with no collision and no violation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter

import numpy as np

from bvcnav import DeadlockOptions, Scenario, Simulator
from liveness_suite import parse_set  # the script's directory is on sys.path

#: ORCA parameters in units of r_s and r_s / v (as liveness_suite.py).
ORCA_SCALED = dict(neighbor_dist=15.0, time_horizon=10.0, time_horizon_obst=5.0)
#: Navigation rules off for ORCA (it follows the same waypoints, as in liveness_suite.py).
ORCA_NAV = dict(
    right_hand=False, vertex_rule=False, yield_parked=False, priority=False, right_offset=False,
    via_offset=False, packing=False, corridor_lanes=False, make_way=False, route_recover=False,
    route_carrot_steps=0.0, give_way=False, passage_rule=False,
)  # fmt: skip


# ----------------------------------------------------------------- maps


def random_map(size: int, density: float, rng: np.random.Generator) -> np.ndarray:
    """(size, size) bool, blocked cells (row y, column x) drawn with probability ``density``."""
    return rng.random((size, size)) < density


def room_map(size: int = 32, room: int = 3, rng: np.random.Generator | None = None) -> np.ndarray:
    """Rooms of ``room x room`` cells behind one-cell walls, one random door per wall between two rooms."""
    rng = np.random.default_rng(rng)
    pitch = room + 1
    blocked = np.zeros((size, size), dtype=bool)
    walls = np.arange(room, size, pitch)
    walls = walls[walls < size - 1]
    blocked[walls, :] = True
    blocked[:, walls] = True
    lo = np.concatenate([[0], walls + 1])  # first cell of each band
    hi = np.concatenate([walls, [size]])
    for w in walls:  # a door in each wall segment between two rooms, both orientations
        for a, b in zip(lo, hi):
            k = int(rng.integers(a, b))
            blocked[w, k] = False
            k = int(rng.integers(a, b))
            blocked[k, w] = False
    return blocked


def warehouse_map(shelf: int = 6, rows: int = 5, blocks: int = 3, border: int = 2, cross: int = 2) -> np.ndarray:
    """Shelf blocks ``shelf x 2`` cells in ``rows`` rows (one-cell aisles between rows), ``blocks`` per row
    (``cross``-cell cross aisles), a ``border``-cell free border."""
    w = 2 * border + blocks * shelf + (blocks - 1) * cross
    h = 2 * border + rows * 2 + (rows - 1)
    blocked = np.zeros((h, w), dtype=bool)
    for r in range(rows):
        y = border + 3 * r
        for b in range(blocks):
            x = border + b * (shelf + cross)
            blocked[y : y + 2, x : x + shelf] = True
    return blocked


def _largest_component(free: np.ndarray) -> np.ndarray:
    """(H, W) bool, the largest 4-connected component of ``free``."""
    label = -np.ones(free.shape, dtype=np.int64)
    best, best_size, cur = -1, 0, 0
    for y0, x0 in zip(*np.nonzero(free)):
        if label[y0, x0] >= 0:
            continue
        stack, size = [(y0, x0)], 0
        label[y0, x0] = cur
        while stack:
            y, x = stack.pop()
            size += 1
            for yy, xx in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                if 0 <= yy < free.shape[0] and 0 <= xx < free.shape[1] and free[yy, xx] and label[yy, xx] < 0:
                    label[yy, xx] = cur
                    stack.append((yy, xx))
        if size > best_size:
            best, best_size = cur, size
        cur += 1
    return label == best


def map_obstacles(blocked: np.ndarray) -> list[np.ndarray]:
    """Obstacle rectangles ``(4, 2)`` (m, CCW): the blocked cells of each row merged into runs."""
    out = []
    for y in range(blocked.shape[0]):
        row = np.concatenate([[False], blocked[y], [False]])
        d = np.diff(row.astype(np.int8))
        for x0, x1 in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            out.append(np.array([[x0, y], [x1, y], [x1, y + 1], [x0, y + 1]], dtype=float))
    return out


def gridmap_scenario(name: str, blocked: np.ndarray, n: int, rs: float, rng: np.random.Generator) -> Scenario:
    """Robots at distinct free cell centres of the largest component of ``blocked`` (starts, then goals)."""
    cells = np.argwhere(_largest_component(~blocked))[:, ::-1] + 0.5  # (x, y) centres, row by row
    if len(cells) < 2 * n:
        raise ValueError(f"{name}: {len(cells)} free cells, need {2 * n}")
    pick = cells[rng.permutation(len(cells))[: 2 * n]]
    h, w = blocked.shape
    return Scenario(
        name=name, starts=pick[:n], goals=pick[n:], safety_radius=rs, dt=0.2, max_speed=1.0,
        max_steps=3000, workspace=np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float),
        obstacles=map_obstacles(blocked),
    )  # fmt: skip


def random_scenario(size: int, density: float, n: int, rs: float, seed: int) -> Scenario:
    """``random-size-size-density``: the map, then the robots, drawn from one generator seeded ``seed``."""
    rng = np.random.default_rng(seed)
    blocked = random_map(size, density, rng)
    return gridmap_scenario(f"random-{size}-{density}-n{n}-rs{rs}-s{seed}", blocked, n, rs, rng)


#: (size, density, robots, seeds) of the random maps per r_s; 32 x 32 / 0.15 / 40 seeds 11, 15, 17 (r_s 0.25) and
#: 0.2 / 40 seed 4 (r_s 0.35) are scenes where goals in one-cell slots jammed before goal slots (38, 38, 37, 39
#: of 40 arrived).
RANDOM_QUICK = {
    0.25: [(16, 0.2, 10, (0,)), (24, 0.2, 20, (0,)), (32, 0.15, 40, (11, 15, 17))],
    0.35: [(16, 0.2, 10, (0,)), (32, 0.2, 40, (4,))],
}
RANDOM_FULL = [
    (16, 0.1, 10), (16, 0.2, 20), (24, 0.15, 20), (24, 0.25, 20), (32, 0.15, 40), (32, 0.2, 40), (32, 0.1, 60),
]  # fmt: skip


def scenes(quick: bool, seeds) -> list[Scenario]:
    out = []
    for rs in (0.25, 0.35):
        if quick:
            cases = [(size, dens, n, s) for size, dens, n, ss in RANDOM_QUICK[rs] for s in ss]
        else:
            cases = [(size, dens, n, s) for size, dens, n in RANDOM_FULL for s in seeds]
            cases += [(size, dens, n, s) for size, dens, n, ss in RANDOM_QUICK[rs] for s in ss if s not in seeds]
        out += [random_scenario(size, dens, n, rs, s) for size, dens, n, s in cases]
        n = 20 if quick else 30
        for s in seeds:
            rng = np.random.default_rng(s)
            out.append(gridmap_scenario(f"room-32-32-4-n{n}-rs{rs}-s{s}", room_map(32, 3, rng), n, rs, rng))
            rng = np.random.default_rng(s)
            out.append(gridmap_scenario(f"warehouse-n{n}-rs{rs}-s{s}", warehouse_map(), n, rs, rng))
    return out


# ----------------------------------------------------------------- running


def run(sc: Scenario, controller: str, deadlock) -> dict:
    t0 = time.perf_counter()
    if controller == "orca+shield":
        rs, v = sc.safety_radius, sc.max_speed
        opts = dict(
            neighbor_dist=ORCA_SCALED["neighbor_dist"] * rs, time_horizon=ORCA_SCALED["time_horizon"] * rs / v,
            time_horizon_obst=ORCA_SCALED["time_horizon_obst"] * rs / v, max_neighbors=10,
        )  # fmt: skip
        sim = Simulator(sc, controller=controller, deadlock=ORCA_NAV, **opts)
    else:
        sim = Simulator(sc, controller=controller, deadlock=deadlock)
    res = sim.run()
    m = res.metrics
    bound = float((np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1) / sc.max_speed).max())
    held = Counter(str(h) for h, st in zip(res.held_by, res.status) if st != "reached" and h)
    return {
        "name": sc.name, "controller": controller, "n": sc.n_robots, "success": bool(m["success"]),
        "reached": int(m["reached"]), "makespan": m["makespan_s"], "bound": bound,
        "collisions": int(m["collisions"]), "violations": int(m["workspace_violations"]),
        "held": dict(held), "wall_s": time.perf_counter() - t0,
    }  # fmt: skip


def _f(x, fmt="{:.2f}") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def table(rows: list[dict], controllers) -> str:
    by = {(r["name"], r["controller"]): r for r in rows}
    names = list(dict.fromkeys(r["name"] for r in rows))
    out = ["| scene | controller | reached | makespan s | / straight | / orca+shield | coll | ws | held | wall s |"]
    out.append("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        orca = by.get((name, "orca+shield"))
        for c in controllers:
            r = by.get((name, c))
            if r is None:
                continue
            ms = r["makespan"] if r["success"] else None
            vs = ms / orca["makespan"] if ms and orca and orca["success"] and c != "orca+shield" else None
            out.append(
                f"| {name} | {c} | {r['reached']}/{r['n']} | {_f(ms, '{:.1f}')} | {_f(ms and ms / r['bound'])} "
                f"| {_f(vs)} | {r['collisions']} | {r['violations']} | {r['held'] or ''} | {r['wall_s']:.1f} |"
            )
    return "\n".join(out)


def summary(rows: list[dict], controllers) -> str:
    out = ["| controller | runs | success | robots arrived | median makespan / straight | collisions |"]
    out.append("|---|---|---|---|---|---|")
    for c in controllers:
        rs = [r for r in rows if r["controller"] == c]
        if not rs:
            continue
        ratio = [r["makespan"] / r["bound"] for r in rs if r["success"]]
        out.append(
            f"| {c} | {len(rs)} | {sum(r['success'] for r in rs)}/{len(rs)} "
            f"| {sum(r['reached'] for r in rs)}/{sum(r['n'] for r in rs)} "
            f"| {_f(float(np.median(ratio)) if ratio else None)} | {sum(r['collisions'] for r in rs)} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="three random maps, one room and one warehouse map")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default 0 1 2; --quick: 0)")
    ap.add_argument("--controllers", nargs="+", default=["geometric"], help="BVC controllers (default geometric)")
    ap.add_argument("--no-orca", action="store_true", help="skip the orca+shield runs")
    ap.add_argument("--only", nargs="+", default=None, help="scene names containing any of these strings")
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="DeadlockOptions overrides")
    ap.add_argument("--json", default=None, help="write the rows here")
    args = ap.parse_args(argv)
    seeds = args.seeds if args.seeds is not None else ([0] if args.quick else [0, 1, 2])
    overrides = parse_set(args.set)
    deadlock = DeadlockOptions(**overrides)
    scs = scenes(args.quick, seeds)
    if args.only:
        scs = [sc for sc in scs if any(o in sc.name for o in args.only)]
    controllers = list(args.controllers) + ([] if args.no_orca else ["orca+shield"])
    rows = []
    for sc in scs:
        for c in controllers:
            rows.append(run(sc, c, deadlock))
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(table(rows, controllers))
    print()
    print(summary(rows, controllers))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    bad = [r for r in rows if r["controller"] != "orca+shield" and not (r["success"] and not r["collisions"])]
    bad += [r for r in rows if r["controller"] != "orca+shield" and r["violations"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
