"""Bent one-lane corridors between two rooms, two-way traffic: with and without the bend token.

Usage::

    python benchmarks/bend_bench.py                    # L, zigzag, U; polygon, regions, obstacles; 3 and 4 r_s
    python benchmarks/bend_bench.py --only L polygon   # cases whose name contains every word
    python benchmarks/bend_bench.py --baseline         # also with passage_bends = false

Two 3 m rooms joined by a corridor ``w_rs r_s`` wide along an L (3 m east, 3 m
north), a zigzag (east, north-east, east) or a U (back into a room above the
first); ``per_side`` robots in each room swap rooms; r_s 0.2 m, geometric,
1500 steps. The free space is a non-convex workspace polygon, a union of convex
regions (rooms and one rectangle per leg) or obstacles in a box. Columns:
reached / N, makespan (s), colliding pair-steps, wall time.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
from shapely.geometry import LineString, Polygon, box
from shapely.ops import unary_union

from bvcnav import Scenario, simulate

RS = 0.2
AXES = {
    "L": ([(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)], "north"),
    "zig": ([(0.0, 0.0), (1.5, 0.0), (3.5, 1.5), (5.0, 1.5)], "east"),
    "U": ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.5), (0.4, 2.5)], "west"),
}


def _coords(poly) -> np.ndarray:
    return np.array(poly.exterior.coords)[:-1]


def bent(kind: str = "L", w_rs: float = 4.0, per_side: int = 3, form: str = "polygon", room: float = 3.0) -> Scenario:
    """Two rooms joined by a one-lane corridor along ``AXES[kind]``; ``per_side`` robots per room swap rooms."""
    w = w_rs * RS
    pts, exit_dir = AXES[kind]
    x1, y1 = pts[-1]
    west = box(-room, -room / 2, 0.0, room / 2)
    if exit_dir == "north":
        east = box(x1 - room / 2, y1, x1 + room / 2, y1 + room)
    elif exit_dir == "east":
        east = box(x1, y1 - room / 2, x1 + room, y1 + room / 2)
    else:
        east = box(-room, y1 - 0.6, x1, y1 + room - 0.6)
    corr = LineString(pts).buffer(w / 2, join_style=2, cap_style=2, mitre_limit=10.0)
    free = unary_union([west, east, corr]).simplify(1e-9)

    def grid(b, k):
        x0, y0, x1_, y1_ = b.bounds
        nx = int(np.ceil(np.sqrt(k)))
        xs, ys = np.linspace(x0 + 0.5, x1_ - 0.5, nx), np.linspace(y0 + 0.5, y1_ - 0.5, nx)
        return np.array([(x, y) for x in xs for y in ys])[:k]

    A, B = grid(west, per_side), grid(east, per_side)
    name = f"bent_{kind}_{form}_w{w_rs}_{per_side}x2"
    kw = dict(starts=np.r_[A, B], goals=np.r_[B, A], erode=True, max_steps=1500)
    if form == "polygon":
        return Scenario(name=name, workspace=_coords(free), **kw)
    if form == "obstacles":
        bx = box(*free.buffer(0.5, join_style=2).bounds)
        rest = bx.difference(free)
        X0, Y0, X1, Y1 = bx.bounds
        obs = []
        for q in (box(X0, Y0, X1, 0.0), box(X0, 0.0, X1, Y1)):  # two simple pieces (the scenario cuts them up)
            piece = rest.intersection(q)
            geoms = getattr(piece, "geoms", [piece])
            obs += [_coords(g) for g in geoms if g.geom_type == "Polygon" and g.area > 1e-9]
        return Scenario(name=name, workspace=_coords(bx), obstacles=tuple(obs), **kw)
    ext = [np.array(p, dtype=float) for p in pts]
    d0, d1 = ext[1] - ext[0], ext[-1] - ext[-2]
    ext[0] = ext[0] - 0.6 * d0 / np.hypot(*d0)
    ext[-1] = ext[-1] + 0.6 * d1 / np.hypot(*d1)
    legs = [LineString([p, q]).buffer(w / 2, cap_style=3, join_style=2) for p, q in itertools.pairwise(ext)]
    regions = tuple(_coords(Polygon(r).convex_hull) for r in [west, east, *legs])
    return Scenario(name=name, regions=regions, **kw)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", default=None, help="cases whose name contains every word")
    ap.add_argument("--baseline", action="store_true", help="also run with passage_bends = false")
    args = ap.parse_args(argv)
    cases = [(k, w, 3, f) for k in AXES for f in ("polygon", "regions", "obstacles") for w in (3.0, 4.0)]
    cases += [("L", 4.0, 2, "polygon"), ("L", 5.0, 4, "regions"), ("zig", 4.0, 6, "regions"), ("L", 4.0, 6, "polygon")]
    print("| scene | bends | " + ("no bends |" if args.baseline else ""))
    print("|---|---|" + ("---|" if args.baseline else ""))
    for k, w, n, f in cases:
        sc = bent(k, w, n, f)
        if args.only and not all(word in sc.name for word in args.only):
            continue
        cells = []
        for dl in [None] + ([{"passage_bends": False}] if args.baseline else []):
            t = time.time()
            m = simulate(sc, "geometric", deadlock=dl).metrics
            ms = "-" if m["makespan_s"] is None else f"{m['makespan_s']:.1f}"
            cells.append(f"{m['reached']}/{m['n_robots']}, {ms}, c{m['collisions']} ({time.time() - t:.0f} s)")
        print(f"| {sc.name} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
