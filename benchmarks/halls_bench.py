"""Walls, doors and shelves: geometric vs mpc / ilqr / ORCA / ORCA + shield.

Scenes (rebuilt from an unseen-scene probe; each builder returns a Scenario):

* ``wall_one_door_nonconvex(n)``: a 10 x 11 m room split by one non-convex obstacle, a wall with a
  1.3 m fin at y = -0.5, 0.5 m gaps at both ends; two groups swap sides,
* ``l_hall(n, w)``: an L-shaped hall (non-convex workspace polygon), robots swap ends,
* ``door_wall(n, doors)``: a wall across a 12 x 10 room with 1.2 m doors,
* ``u_shelves(n)``: three U-shaped shelves open to the right, robots cross left <-> right,
* ``mixed_obstacles(n, seed)``: :func:`bvcnav.scenarios.obstacles` with mixed radii and speeds.

Columns: reached / N, makespan (s) per controller, ``geo/best``: geometric makespan over the better of
ORCA and ORCA + shield (plain ORCA collides in most of these; ``cK`` = K colliding pair-steps).
The baselines run without re-routing (``route_reroute_steps = 0``), as in the probe.

Usage::

    python benchmarks/halls_bench.py [--controllers geometric orca orca+shield mpc ilqr] [--only NAME]
        [--deadlock key=value ...]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bvcnav import Scenario, simulate
from bvcnav import scenarios as S


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def l_hall(n: int = 10, w: float = 2.0, L: float = 10.0) -> Scenario:
    """An L-shaped hall of arm width ``w`` and length ``L`` (m); the robots of the two ends swap."""
    hall = [[0, 0], [L, 0], [L, w], [w, w], [w, L], [0, L]]
    ys = np.linspace(0.4, w - 0.4, max(1, int((w - 0.8) / 0.5) + 1))
    a = [[L - 0.5 - 0.6 * (k // len(ys)), ys[k % len(ys)]] for k in range(n // 2)]
    b = [[ys[k % len(ys)], L - 0.5 - 0.6 * (k // len(ys))] for k in range(n - n // 2)]
    st = np.array(a + b, float)
    g = np.array(b + a, float)
    return Scenario(name=f"l_hall_{n}_w{w}", starts=st, goals=g, workspace=hall, erode=True, max_steps=1500)


def u_shelves(n: int = 10) -> Scenario:
    """Three U-shaped shelves (non-convex obstacles) open to the right; robots cross left <-> right."""
    obs = []
    for cy in (-3.0, 0.0, 3.0):
        obs.append(
            [
                [-1, cy - 1],
                [1, cy - 1],
                [1, cy - 0.7],
                [-0.7, cy - 0.7],
                [-0.7, cy + 0.7],
                [1, cy + 0.7],
                [1, cy + 1],
                [-1, cy + 1],
            ]
        )
    ys = np.linspace(-4.5, 4.5, n // 2)
    st = [[-5, y] for y in ys] + [[5, y] for y in ys]
    g = [[5, y] for y in ys[::-1]] + [[-5, y] for y in ys[::-1]]
    return Scenario(
        name=f"u_shelves_{n}",
        starts=np.array(st),
        goals=np.array(g),
        obstacles=obs,
        workspace=_rect(-7, -6, 7, 6),
        erode=True,
        max_steps=2000,
    )


def door_wall(n: int = 20, doors: int = 2, door_w: float = 1.2) -> Scenario:
    """A wall across a 12 x 10 m room with ``doors`` doors of width ``door_w`` (m); the halves swap."""
    cs = np.linspace(-5, 5, doors + 2)[1:-1]
    edges = [-5.0, *[e for c in cs for e in (c - door_w / 2, c + door_w / 2)], 5.0]
    obs = [_rect(-0.2, edges[k], 0.2, edges[k + 1]) for k in range(0, len(edges), 2) if edges[k + 1] - edges[k] > 1e-6]
    ys = np.linspace(-4.4, 4.4, (n // 2 + 1) // 2)
    a = [[-5.2 + 0.8 * (i // len(ys)), ys[i % len(ys)]] for i in range(n // 2)]
    b = [[5.2 - 0.8 * (i // len(ys)), ys[i % len(ys)]] for i in range(n // 2)]
    st = np.array(a + b, float)
    g = np.array(b + a, float)
    return Scenario(
        name=f"door_wall_{n}_d{doors}",
        starts=st,
        goals=g,
        workspace=_rect(-6, -5, 6, 5),
        obstacles=obs,
        erode=True,
        max_steps=3000,
    )


def wall_one_door_nonconvex(n: int = 10) -> Scenario:
    """A wall with a fin (one non-convex obstacle) splitting a room; the two groups swap sides."""
    obs = [[[-0.2, -5], [0.2, -5], [0.2, -0.6], [1.5, -0.6], [1.5, -0.4], [0.2, -0.4], [0.2, 5], [-0.2, 5]]]
    ys = np.linspace(-3, 3, n // 2)
    st = [[-4, y] for y in ys] + [[4, y] for y in ys]
    g = [[4, y] for y in ys] + [[-4, y] for y in ys]
    return Scenario(
        name=f"notched_wall_{n}",
        starts=np.array(st),
        goals=np.array(g),
        obstacles=obs,
        workspace=_rect(-5, -5.5, 5, 5.5),
        erode=True,
        max_steps=2000,
    )


def mixed_obstacles(n: int = 30, seed: int = 0) -> Scenario:
    """:func:`bvcnav.scenarios.obstacles` (10 obstacles) with radii 0.1-0.2 m and speeds 0.6 / 1.2 m/s."""
    base = S.obstacles(n, 10, seed=seed)
    rng = np.random.default_rng(seed)
    radii = rng.choice([0.1, 0.15, 0.2], size=n)
    speeds = np.where(radii > 0.15, 0.6, 1.2)
    return Scenario(
        name=f"mixed_obst_{n}_s{seed}",
        starts=base.starts,
        goals=base.goals,
        obstacles=list(base.obstacles),
        workspace=base.workspace,
        regions=base.regions,
        erode=True,
        safety_radius=0.2,
        radii=radii,
        speeds=speeds,
        max_speed=1.2,
        max_steps=3000,
    )


#: (label, builder, args, kwargs)
SCENES = [
    ("wall_one_door_nonconvex(10)", wall_one_door_nonconvex, (10,), {}),
    ("l_hall(6)", l_hall, (6,), {}),
    ("l_hall(16, w=2.5)", l_hall, (16,), {"w": 2.5}),
    ("door_wall(20, 2)", door_wall, (20, 2), {}),
    ("door_wall(30, 1)", door_wall, (30, 1), {}),
    ("u_shelves(10)", u_shelves, (10,), {}),
    ("u_shelves(20)", u_shelves, (20,), {}),
    ("mixed_obstacles(30, 1)", mixed_obstacles, (30,), {"seed": 1}),
    ("mixed_obstacles(50, 2)", mixed_obstacles, (50,), {"seed": 2}),
]


def _cell(m: dict) -> str:
    s = f"{m['makespan_s']:.1f}" if m["success"] else f"fail {m['reached']}"
    return s + (f" c{m['collisions']}" if m["collisions"] else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["geometric", "orca", "orca+shield"])
    ap.add_argument("--only", nargs="+", default=None, help="substrings of scene labels")
    ap.add_argument("--deadlock", nargs="*", default=[], help="navigator options key=value for the BVC controllers")
    args = ap.parse_args()
    deadlock: dict = {}
    for kv in args.deadlock:
        k, v = kv.split("=", 1)
        flag = {"true": True, "false": False}.get(v.lower())
        deadlock[k] = flag if flag is not None else (int(v) if v.lstrip("-").isdigit() else float(v))
    cols = args.controllers
    print("| scene | N | " + " | ".join(cols) + " | geo/best |")
    print("|---|---:|" + "---:|" * len(cols) + "---:|")
    for label, f, a, k in SCENES:
        if args.only and not any(s in label for s in args.only):
            continue
        sc = f(*a, **k)
        res = {}
        for c in cols:
            # the baselines keep the navigation of the probe's runs (no re-routing)
            kw = {"deadlock": {"route_reroute_steps": 0} if c.startswith("orca") else deadlock}
            t0 = time.perf_counter()
            res[c] = simulate(sc, c, **kw).metrics
            res[c]["wall"] = time.perf_counter() - t0
        refs = [res[c]["makespan_s"] for c in ("orca", "orca+shield") if c in res and res[c]["success"]]
        g = res.get("geometric")
        ratio = f"{g['makespan_s'] / min(refs):.2f}" if g and g["success"] and refs else ""
        print(f"| {label} | {sc.n_robots} | " + " | ".join(_cell(res[c]) for c in cols) + f" | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
