"""Liveness suite: scenes where BVC robots are safe but may not arrive, against ORCA.

Usage::

    python benchmarks/liveness_suite.py                    # every family, quick sizes
    python benchmarks/liveness_suite.py --only blocks rvo2_circle
    python benchmarks/liveness_suite.py --full             # more seeds, circles up to 1,000
    python benchmarks/liveness_suite.py --set right_offset=false   # DeadlockOptions override

Every scene runs with the geometric BVC controller (default
:class:`bvcnav.DeadlockOptions`) and, in the same process, with ORCA (RVO2's
C++ core through ``pyrvo``, ``controller="orca"``, deadlock resolution off so
it is plain ORCA following the same waypoints, without the corridor lanes or the
one-lane door rule). For RVO2's own examples
(``blocks``, ``rvo2_circle``) ORCA also runs the example's own loop
(:func:`rvo2_example_makespan`: its agent defaults, preferred velocities and
arrival test) as a second reference.

Families (each over seeds or sizes; ``r_s`` safety radius, ``v`` max speed)
---------------------------------------------------------------------------
``blocks``
    RVO2's ``Blocks`` example: dt 0.25 s, radius 2 m, four 30 m square blocks
    with corners at +-10 and +-40 m, four groups of 25 (5 x 5 grids of pitch 10
    m, corners at +-55 m) going to the opposite corner. RVO2 sends a whole group
    to one point and stops within 20 m; here every robot gets its own slot, the
    point reflection of its start (the opposite group's start grid). Preferred
    speed 1 m/s in the example, so ``v = 1``; goal tolerance 2 m (one radius).
    Seeds perturb the starts by up to 0.01 m. A 300 m box bounds the scene.
``rvo2_circle``
    RVO2's ``Circle`` example: 250 robots on a 200 m circle, radius 1.5 m,
    dt 0.25 s, preferred speed 1 m/s, to the antipodal point; tolerance 1.5 m
    (the example's arrival test). Seed 0 is exactly symmetric; others
    perturb by up to 0.01 m.
``circle_N``
    ``bvcnav.scenarios.circle(N)`` (Guo & Zuo's spacing, radius 20 N/100 m, no
    center region), N = 100, 300 (and 1,000 with ``--full``).
``door_k``
    Two 6 m rooms joined by a 1 m long door one robot wide (3 r_s; centres have
    r_s of width after erosion), k = 1..6 robots each way (seeds 0-2 with ``--full``).
``hallway_k``
    A 10 m hallway 6 r_s wide (two lanes: >= 4 r_s), k = 4 robots each way.
``hex_pack``, ``grid_pack``
    From a ring outside into a hexagonal / square packing of pitch 2.2 r_s (37 /
    36 robots); seeds rotate the assignment.
``grid_transpose``
    A touching 5 x 5 grid (pitch exactly 2 r_s + 1e-6 m) asked to transpose.
``random_dense``
    ``bvcnav.scenarios.random(100, seed)`` (100 robots in a 14 m box).
``four_rooms``
    Four 5 m rooms in a 2 x 2 block joined by four doors 6 r_s wide; 3 robots
    per room go to the diagonally opposite room.
``region_door``
    The ``door`` scene given as three convex regions (two 6 m rooms and a
    corridor 3 r_s wide and 1 m long reaching 0.5 m into each room), no
    obstacles; k = 1..6 robots each way, seeds 0 and 1.
``mixed``
    ``bvcnav.scenarios.mixed(60, seed)``: a mixed fleet (radii 0.15 / 0.3 /
    0.6 m, top speeds 1.5 / 1.0 / 0.5 m/s) between random starts and goals;
    the straight-line bound uses each robot's own speed.
``obstacle_crowd``
    ``bvcnav.scenarios.obstacles(40, 12, seed)``: 40 robots from the left and
    right sides of a 20 m box to the other side through 12 random convex
    obstacles (gaps >= 1.2 m).
``menge_4square``
    Menge's ``4square`` example (:func:`bvcnav.scenarios.menge_4square`): four
    5 x 5 groups swap diagonally through the 2.67 m corridors between four 4 m
    blocks, one group bigger (0.35 m) and slower (0.75 m/s) than the others
    (0.2 m, 1.34 m/s); dt 0.1 s.
``menge_circle``
    Menge's ``circle`` example (:func:`bvcnav.scenarios.menge_circle`): 100
    robots of radius 0.15-0.25 m on a 8.56 m circle (0.54 m apart) to the
    antipodes; dt 0.1 s.
``crowdnav_circle``, ``crowdnav_square``
    CrowdNav's ``circle_crossing`` and ``square_crossing`` humans
    (:func:`bvcnav.scenarios.crowdnav_circle`, ``crowdnav_square``): radius
    0.3 m, 1 m/s, dt 0.25 s, arrived within one radius, 10 and 20 humans.
``crossing``
    A + shaped crossing of two corridors 8 r_s wide and 16 m long (two convex
    regions); four groups of 4 (2 x 2, pitch 0.7 m) at the arm ends each go
    straight across to the mirrored slots of the opposite arm.

Columns: success rate; makespan / ORCA's (same scene, where ORCA succeeds; RVO2 gets
the walls of every workspace, regions included);
makespan / straight-line bound ``max_i |g_i - s_i| / v``; robots ever stuck;
min distance / 2 r_s (``min d_ij / (r_i + r_j)`` in mixed fleets); collisions; worst seed (a failure, else the longest).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import sys
import time

import numpy as np

from bvcnav import DeadlockOptions, Scenario, scenarios, simulate

NO_RESOLUTION = dict(
    right_hand=False,
    vertex_rule=False,
    yield_parked=False,
    priority=False,
    right_offset=False,
    via_offset=False,
    packing=False,
    corridor_lanes=False,
    make_way=False,
    # the route rules of BVC robots (a carrot on the leg, going back a leg, giving way, sight
    # clearance) are off for ORCA:
    # with them its Blocks makespan grows from 1,392 to 1,780 steps
    route_recover=False,
    route_carrot_steps=0.0,
    give_way=False,
    route_sight_rs=0.0,
    # nor does it get the one-lane door rule (tokens, queues, parking): plain ORCA through doors
    passage_rule=False,
)


def _box(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _perturb(p: np.ndarray, seed: int, amount: float) -> np.ndarray:
    if seed == 0 or amount == 0:
        return p
    rng = np.random.default_rng(seed)
    return p + rng.uniform(-amount, amount, p.shape)


# ----------------------------------------------------------------- RVO2 examples

#: RVO2 examples' agent defaults: neighborDist, maxNeighbors, timeHorizon, timeHorizonObst, radius, maxSpeed.
BLOCKS_DEFAULTS = (15.0, 10, 5.0, 5.0, 2.0, 2.0)
CIRCLE_DEFAULTS = (15.0, 10, 10.0, 10.0, 1.5, 2.0)
BLOCKS_OBSTACLES = (
    [(-10.0, 40.0), (-40.0, 40.0), (-40.0, 10.0), (-10.0, 10.0)],
    [(10.0, 40.0), (10.0, 10.0), (40.0, 10.0), (40.0, 40.0)],
    [(10.0, -40.0), (40.0, -40.0), (40.0, -10.0), (10.0, -10.0)],
    [(-10.0, -40.0), (-10.0, -10.0), (-40.0, -10.0), (-40.0, -40.0)],
)


def blocks_agents() -> tuple[np.ndarray, np.ndarray]:
    """Starts (100, 2) and RVO2's common group goals (100, 2) of ``Blocks``, in its agent order."""
    starts, goals = [], []
    for i in range(5):
        for j in range(5):
            a, b = 55.0 + 10.0 * i, 55.0 + 10.0 * j
            starts += [(a, b), (-a, b), (a, -b), (-a, -b)]
            goals += [(-75.0, -75.0), (75.0, -75.0), (-75.0, 75.0), (75.0, 75.0)]
    return np.array(starts), np.array(goals)


def blocks(seed: int = 0, *, bounded: bool = True) -> Scenario:
    """RVO2's ``Blocks`` with one goal slot per robot (see the module docstring)."""
    starts, _ = blocks_agents()
    starts = _perturb(starts, seed, 0.01)
    goals = -blocks_agents()[0]
    obstacles = tuple(np.array(o[::-1] if _signed_area(o) < 0 else o) for o in BLOCKS_OBSTACLES)
    return Scenario(
        name=f"blocks_s{seed}",
        starts=starts,
        goals=goals,
        dt=0.25,
        safety_radius=2.0,
        max_speed=1.0,
        goal_tolerance=2.0,
        max_steps=4000,
        workspace=_box(-150, -150, 150, 150) if bounded else None,
        obstacles=obstacles,
    )


def _signed_area(poly) -> float:
    p = np.asarray(poly, dtype=float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def rvo2_circle(seed: int = 0) -> Scenario:
    """RVO2's ``Circle``: 250 robots, R = 200 m, radius 1.5 m, dt 0.25 s."""
    a = np.arange(250) * 2 * np.pi * 0.004
    starts = 200.0 * np.column_stack([np.cos(a), np.sin(a)])
    starts = _perturb(starts, seed, 0.01)
    return Scenario(
        name=f"rvo2_circle_s{seed}",
        starts=starts,
        goals=-starts,
        dt=0.25,
        safety_radius=1.5,
        max_speed=1.0,
        goal_tolerance=1.5,
        max_steps=8000,
    )


def rvo2_example_makespan(example: str, max_steps: int = 20000) -> float | None:
    """Makespan (s) of RVO2's own example loop (``Blocks`` or ``Circle``) through pyrvo.

    The example's agent defaults and preferred velocity (unit vector to the
    goal, or the goal offset when within 1 m; ``Blocks`` adds RVO2's 1e-4
    random perturbation), stepping until the example's own arrival test holds
    (``Blocks``: every agent within 20 m of its group's goal; ``Circle``: within
    its radius). None if it does not hold after ``max_steps``.
    """
    import pyrvo

    rng = np.random.default_rng(0)
    if example == "blocks":
        starts, goals = blocks_agents()
        d, tol = BLOCKS_DEFAULTS, 20.0
    else:
        sc = rvo2_circle(0)
        starts, goals = np.asarray(sc.starts), np.asarray(sc.goals)
        d, tol = CIRCLE_DEFAULTS, 1.5
    sim = pyrvo.RVOSimulator(0.25, d[0], d[1], d[2], d[3], d[4], d[5])
    for s in starts:
        sim.add_agent((float(s[0]), float(s[1])))
    if example == "blocks":
        for o in BLOCKS_OBSTACLES:
            sim.add_obstacle(o)
        sim.process_obstacles()
    n = len(starts)
    for step in range(max_steps):
        p = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)])
        if (np.linalg.norm(p - goals, axis=1) <= tol).all():
            return step * 0.25
        g = goals - p
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        g = np.where(norm > 1.0, g / np.maximum(norm, 1e-300), g)
        if example == "blocks":
            ang = rng.uniform(0, 2 * np.pi, n)
            g = g + rng.uniform(0, 1e-4, n)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        for k in range(n):
            sim.set_agent_pref_velocity(k, (float(g[k, 0]), float(g[k, 1])))
        sim.do_step()
    return None


# ----------------------------------------------------------------- other families


def circle_n(n: int, seed: int = 0) -> Scenario:
    radius = 20.0 * max(n, 100) / 100
    sc = scenarios.circle(n, radius=radius, perturbation=0.1, seed=seed, center_radius=None, max_steps=12000)
    return sc.replace(name=f"circle_{n}_s{seed}")


def _rooms_with_door(door_width: float, rs: float, room: float = 6.0, door_length: float = 1.0):
    """Box workspace of two rooms side by side and the two wall obstacles around the door."""
    h = room / 2
    d = door_length / 2
    ws = _box(-d - room, -h, d + room, h)
    walls = (_box(-d, -h, d, -door_width / 2), _box(-d, door_width / 2, d, h))
    return ws, walls


def door(k: int, seed: int = 0, rs: float = 0.2) -> Scenario:
    """Two rooms joined by a door one robot wide (3 r_s); k robots each way."""
    ws, walls = _rooms_with_door(3 * rs, rs)
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    starts = _perturb(np.concatenate([west, east]), seed, 0.01)
    goals = np.concatenate([east, west])
    return Scenario(
        name=f"door_{k}_s{seed}",
        starts=starts,
        goals=goals,
        safety_radius=rs,
        max_steps=3000,
        workspace=ws,
        obstacles=walls,
    )


def hallway(k: int = 4, seed: int = 0, rs: float = 0.2) -> Scenario:
    """A hallway 6 r_s wide and 10 m long; k robots each way, end to end."""
    w = 6 * rs
    ws = _box(-5.0, -w / 2, 5.0, w / 2)
    x = 4.6 - np.arange(k) * 2.5 * rs
    lanes = np.where(np.arange(k) % 2 == 0, -0.25 * w, 0.25 * w)
    west = np.column_stack([-x, lanes])
    east = np.column_stack([x, -lanes])
    starts = _perturb(np.concatenate([west, east]), seed, 0.01)
    goals = np.concatenate([np.column_stack([x, lanes]), np.column_stack([-x, -lanes])])
    return Scenario(
        name=f"hallway_{k}_s{seed}",
        starts=starts,
        goals=goals,
        safety_radius=rs,
        max_steps=3000,
        workspace=ws,
        erode=True,
    )


def _ring(n: int, radius: float) -> np.ndarray:
    a = np.arange(n) * 2 * np.pi / n
    return radius * np.column_stack([np.cos(a), np.sin(a)])


def hex_pack(seed: int = 0, rs: float = 0.2) -> Scenario:
    pitch = 2.2 * rs
    pts = []
    for q in range(-3, 4):
        for r in range(-3, 4):
            if abs(q + r) <= 3:
                pts.append((pitch * (q + 0.5 * r), pitch * r * np.sqrt(3) / 2))
    goals = np.array(pts)
    n = len(goals)
    starts = np.roll(_ring(n, 6.0), seed * 5, axis=0)
    order = np.argsort(np.arctan2(goals[:, 1], goals[:, 0]))
    starts_sorted = np.empty_like(starts)
    starts_sorted[order] = starts
    return Scenario(name=f"hex_pack_s{seed}", starts=starts_sorted, goals=goals, safety_radius=rs, max_steps=3000)


def grid_pack(seed: int = 0, rs: float = 0.2) -> Scenario:
    pitch = 2.2 * rs
    g = (np.arange(6) - 2.5) * pitch
    goals = np.array([(x, y) for x in g for y in g])
    n = len(goals)
    starts = np.roll(_ring(n, 6.0), seed * 5, axis=0)
    order = np.argsort(np.arctan2(goals[:, 1], goals[:, 0]))
    starts_sorted = np.empty_like(starts)
    starts_sorted[order] = starts
    return Scenario(name=f"grid_pack_s{seed}", starts=starts_sorted, goals=goals, safety_radius=rs, max_steps=3000)


def grid_transpose(seed: int = 0, rs: float = 0.2, side: int = 5) -> Scenario:
    pitch = 2 * rs + 1e-6
    g = (np.arange(side) - (side - 1) / 2) * pitch
    starts = np.array([(x, y) for x in g for y in g])
    goals = starts[:, ::-1].copy()
    if seed:
        perm = np.random.default_rng(seed).permutation(len(starts))
        goals = starts[perm]
    return Scenario(name=f"grid_transpose_s{seed}", starts=starts, goals=goals, safety_radius=rs, max_steps=3000)


def random_dense(seed: int = 0) -> Scenario:
    return scenarios.random(100, seed=seed).replace(name=f"random_dense_s{seed}")


def four_rooms(seed: int = 0, rs: float = 0.2) -> Scenario:
    """Four 5 m rooms (2 x 2) with walls 0.4 m thick and a door 6 r_s wide in each wall."""
    L, t, w = 5.0, 0.4, 6 * rs
    ws = _box(-L, -L, L, L)
    h = t / 2
    m = L / 2  # door centres at +-L/2 along each wall
    walls = (
        _box(-L, -h, -m - w / 2, h),
        _box(-m + w / 2, -h, m - w / 2, h),  # crosses the centre
        _box(m + w / 2, -h, L, h),
        _box(-h, -L, h, -m - w / 2),
        _box(-h, -m + w / 2, h, -h),
        _box(-h, h, h, m - w / 2),
        _box(-h, m + w / 2, h, L),
    )
    c = L / 2
    offs = np.array([[-0.8, -0.8], [0.8, -0.8], [0.0, 0.8]])
    centres = np.array([[-c, -c], [c, -c], [c, c], [-c, c]])
    starts = np.concatenate([cc + offs for cc in centres])
    goals = np.concatenate([-cc + offs for cc in centres])
    starts = _perturb(starts, seed, 0.01)
    return Scenario(
        name=f"four_rooms_s{seed}",
        starts=starts,
        goals=goals,
        safety_radius=rs,
        max_steps=3000,
        workspace=ws,
        obstacles=walls,
    )


def region_door(k: int, seed: int = 0, rs: float = 0.2) -> Scenario:
    """Two rooms and a one-lane corridor (3 r_s wide), all given as regions; k robots each way."""
    room, d, w = 6.0, 0.5, 3 * rs
    regions = (
        _box(-d - room, -room / 2, -d, room / 2),
        _box(-d - 0.5, -w / 2, d + 0.5, w / 2),
        _box(d, -room / 2, d + room, room / 2),
    )
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    starts = _perturb(np.concatenate([west, east]), seed, 0.01)
    return Scenario(
        name=f"region_door_{k}_s{seed}",
        starts=starts,
        goals=np.concatenate([east, west]),
        safety_radius=rs,
        max_steps=3000,
        regions=regions,
    )


def crossing(seed: int = 0, rs: float = 0.2, width_rs: float = 8.0, arm: float = 8.0) -> Scenario:
    """Four groups of 4 cross a + shaped corridor junction straight (see the module docstring)."""
    regions = scenarios.corridors.cross_regions(width_rs * rs, arm)
    slots = np.array([[arm - 0.8, -0.35], [arm - 0.8, 0.35], [arm - 1.5, -0.35], [arm - 1.5, 0.35]])
    starts, goals = [], []
    for a in range(4):
        c, s_ = np.cos(a * np.pi / 2), np.sin(a * np.pi / 2)
        rot = np.array([[c, -s_], [s_, c]])
        p = slots @ rot.T
        starts.append(p)
        goals.append((slots * [-1.0, 1.0]) @ rot.T)  # the mirrored slot of the opposite arm
    return Scenario(
        name=f"crossing_s{seed}",
        starts=_perturb(np.concatenate(starts), seed, 0.01),
        goals=np.concatenate(goals),
        safety_radius=rs,
        max_steps=3000,
        regions=regions,
    )


def families(full: bool = False) -> dict[str, list[Scenario]]:
    """The suite: family name -> its scenes (seeds or sizes)."""
    seeds = range(3) if full else range(2)
    out = {
        "blocks": [blocks(s) for s in seeds],
        "rvo2_circle": [rvo2_circle(s) for s in (range(2) if full else range(1))],
        "circle_100": [circle_n(100, s) for s in seeds],
        "circle_300": [circle_n(300, s) for s in (range(2) if full else range(1))],
        "door": [door(k, s) for s in (seeds if full else range(1)) for k in range(1, 7)],
        "hallway": [hallway(4, s) for s in seeds],
        "hex_pack": [hex_pack(s) for s in seeds],
        "grid_pack": [grid_pack(s) for s in seeds],
        "grid_transpose": [grid_transpose(s) for s in seeds],
        "random_dense": [random_dense(s) for s in seeds],
        "four_rooms": [four_rooms(s) for s in seeds],
        "region_door": [region_door(k, s) for s in range(2) for k in range(1, 7)],
        "crossing": [crossing(s) for s in seeds],
        "obstacle_crowd": [scenarios.obstacles(40, 12, seed=s).replace(name=f"obstacle_crowd_s{s}") for s in seeds],
        "mixed": [scenarios.mixed(60, seed=s).replace(name=f"mixed_s{s}") for s in seeds],
        "menge_4square": [scenarios.menge_4square(seed=s).replace(name=f"menge_4square_s{s}") for s in seeds],
        "menge_circle": [scenarios.menge_circle(seed=s).replace(name=f"menge_circle_s{s}") for s in range(1)],
        "crowdnav_circle": [
            scenarios.crowdnav_circle(n, seed=s).replace(name=f"crowdnav_circle_{n}_s{s}")
            for n in (10, 20)
            for s in seeds
        ],
        "crowdnav_square": [
            scenarios.crowdnav_square(n, seed=s).replace(name=f"crowdnav_square_{n}_s{s}")
            for n in (10, 20)
            for s in seeds
        ],
    }
    if full:
        out["circle_1000"] = [circle_n(1000, 0)]
    return out


# ----------------------------------------------------------------- running

#: ORCA parameters for scenes without an RVO2 example, in units of r_s and r_s / v.
ORCA_SCALED = dict(neighbor_dist=15.0, time_horizon=10.0, time_horizon_obst=5.0)


def orca_options(family: str, sc: Scenario) -> dict:
    if family == "blocks":
        d = BLOCKS_DEFAULTS
    elif family == "rvo2_circle":
        d = CIRCLE_DEFAULTS
    else:
        rs, v = sc.safety_radius, sc.max_speed
        return dict(
            neighbor_dist=ORCA_SCALED["neighbor_dist"] * rs,
            time_horizon=ORCA_SCALED["time_horizon"] * rs / v,
            time_horizon_obst=ORCA_SCALED["time_horizon_obst"] * rs / v,
            max_neighbors=10,
        )
    return dict(neighbor_dist=d[0], max_neighbors=d[1], time_horizon=d[2], time_horizon_obst=d[3])


def straight_bound(sc: Scenario) -> float:
    """``max_i |g_i - s_i| / v_i`` (s): no robot can arrive sooner."""
    return float((np.linalg.norm(np.asarray(sc.goals) - np.asarray(sc.starts), axis=1) / sc.robot_speeds).max())


def run_one(job) -> dict:
    family, sc, label, deadlock = job
    t0 = time.perf_counter()
    if label == "orca":
        res = simulate(sc, controller="orca", deadlock=NO_RESOLUTION, **orca_options(family, sc))
    else:
        res = simulate(sc, deadlock=deadlock)
    m = res.metrics
    return {
        "family": family,
        "name": sc.name,
        "label": label,
        "n": sc.n_robots,
        "success": bool(m["success"]),
        "reached": int(m["reached"]),
        "steps": int(m["steps"]),
        "makespan": m["makespan_s"],
        "bound": straight_bound(sc),
        "min_distance": float(m["min_distance"]),
        "two_rs": 2 * sc.safety_radius,
        "min_normalised": float(m["min_normalised_distance"]),  # min d_ij / (r_i + r_j)
        "collisions": int(m["collisions"]),
        "violations": int(m["workspace_violations"]),
        "ever_stuck": int(m["robots_ever_stuck"]),
        "wall_s": time.perf_counter() - t0,
    }


def run_jobs(jobs: list, workers: int) -> list[dict]:
    jobs = sorted(jobs, key=lambda j: -j[1].n_robots * j[1].max_steps)
    if workers <= 1:
        return [run_one(j) for j in jobs]
    with mp.get_context("fork").Pool(min(workers, 2)) as pool:
        return pool.map(run_one, jobs, chunksize=1)


def _orca_ok(row: dict | None) -> bool:
    """ORCA succeeded: every agent arrived.

    RVO2 sees the scene's walls (obstacles, the workspace polygon, and the boundary of a
    workspace made of convex regions), so it cannot cut through them; its small
    penetrations of walls and agents are reported in its min distance, like its overlaps.
    """
    return bool(row and row["success"])


def family_rows(fams: dict[str, list[Scenario]], rows: list[dict]) -> list[dict]:
    """One summary per family (see the module docstring for the columns)."""
    by = {(r["name"], r["label"]): r for r in rows}
    out = []
    for fam, scs in fams.items():
        bvc = [by[(sc.name, "bvc")] for sc in scs]
        orca = [by.get((sc.name, "orca")) for sc in scs]
        ok = [r for r in bvc if r["success"] and r["collisions"] == 0 and r["violations"] == 0]
        vs_orca = [b["makespan"] / o["makespan"] for b, o in zip(bvc, orca) if _orca_ok(o) and b["success"]]
        vs_bound = [b["makespan"] / b["bound"] for b in bvc if b["success"]]
        fails = [r for r in bvc if not r["success"]]
        worst = (
            min(fails, key=lambda r: r["reached"] / r["n"])
            if fails
            else max(bvc, key=lambda r: r["makespan"] / r["bound"])
        )
        out.append(
            {
                "family": fam,
                "runs": len(bvc),
                "success": len(ok) / len(bvc),
                "vs_orca": max(vs_orca) if vs_orca else None,
                "vs_orca_median": float(np.median(vs_orca)) if vs_orca else None,
                "vs_bound": max(vs_bound) if vs_bound else None,
                "ever_stuck": max(r["ever_stuck"] for r in bvc),
                "n": max(r["n"] for r in bvc),
                "min_dist": min(r["min_normalised"] for r in bvc),
                "collisions": sum(r["collisions"] for r in bvc),
                "orca_success": sum(_orca_ok(o) for o in orca) / len(scs),
                "orca_min_dist": min((o["min_normalised"] for o in orca if o), default=None),
                "worst": worst["name"]
                + (f" ({worst['reached']}/{worst['n']})" if not worst["success"] else f" ({worst['makespan']:.0f} s)"),
            }
        )
    return out


def _f(x, fmt="{:.2f}") -> str:
    return "-" if x is None else fmt.format(x)


def markdown(summary: list[dict], examples: dict) -> str:
    head = (
        "| family | runs | success | makespan / ORCA (worst, median) | makespan / straight-line (worst) "
        "| robots ever stuck (worst run) | min dist / 2 r_s | collisions | ORCA success | ORCA min dist / 2 r_s "
        "| worst seed |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for s in summary:
        lines.append(
            f"| {s['family']} | {s['runs']} | {s['success']:.0%} | {_f(s['vs_orca'])}, {_f(s['vs_orca_median'])} "
            f"| {_f(s['vs_bound'])} | {s['ever_stuck']}/{s['n']} | {s['min_dist']:.4f} | {s['collisions']} "
            f"| {s['orca_success']:.0%} | {_f(s['orca_min_dist'], '{:.3f}')} | {s['worst']} |"
        )
    if examples:
        lines.append("")
        for k, v in examples.items():
            lines.append(f"RVO2 example loop `{k}` (its own goals and arrival test): makespan {_f(v, '{:.1f}')} s")
    return "\n".join(lines)


def per_run_markdown(rows: list[dict]) -> str:
    head = "| scene | controller | N | success | steps | makespan s | bound s | ratio | min dist | stuck | wall s |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in sorted(rows, key=lambda r: (r["name"], r["label"])):
        ok = "yes" if r["success"] else f"NO {r['reached']}/{r['n']}"
        ratio = _f(r["makespan"] / r["bound"]) if r["makespan"] else "-"
        lines.append(
            f"| {r['name']} | {r['label']} | {r['n']} | {ok} | {r['steps']} | {_f(r['makespan'], '{:.1f}')} "
            f"| {r['bound']:.1f} | {ratio} | {r['min_distance']:.3f} | {r['ever_stuck']} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def parse_set(items) -> dict:
    """``KEY=VALUE`` pairs -> DeadlockOptions overrides (true / false, integers, floats), validated.

    Shared by the benchmark scripts' ``--set`` (corridor_bench.py, gridmap_suite.py).
    """
    out: dict = {}
    for kv in items:
        key, _, val = kv.partition("=")
        low = val.lower()
        if low in ("true", "false"):
            out[key] = low == "true"
        else:
            try:
                out[key] = int(val)
            except ValueError:
                out[key] = float(val)
    DeadlockOptions(**out)  # validate early
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="+", help="family names to run")
    ap.add_argument("--full", action="store_true", help="more seeds and the 1,000-robot circle")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (at most 2)")
    ap.add_argument("--no-orca", action="store_true", help="skip the ORCA runs")
    ap.add_argument("--runs", action="store_true", help="also print one row per run")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="DeadlockOptions of the BVC runs")
    args = ap.parse_args(argv)
    deadlock = parse_set(args.set)
    fams = families(args.full)
    if args.only:
        unknown = sorted(set(args.only) - set(fams))
        if unknown:
            raise SystemExit(f"--only: unknown family {unknown[0]!r} (known: {', '.join(fams)})")
        fams = {k: v for k, v in fams.items() if k in args.only}
    jobs = [(fam, sc, "bvc", deadlock) for fam, scs in fams.items() for sc in scs]
    if not args.no_orca:
        jobs += [(fam, sc, "orca", None) for fam, scs in fams.items() for sc in scs]
    t0 = time.perf_counter()
    rows = run_jobs(jobs, args.workers)
    examples = {}
    if not args.no_orca:
        for ex in ("blocks", "rvo2_circle"):
            if ex in fams:
                examples[ex] = rvo2_example_makespan("blocks" if ex == "blocks" else "circle")
    summary = family_rows(fams, rows)
    print(markdown(summary, examples))
    if args.runs:
        print()
        print(per_run_markdown(rows))
    print(
        f"\nwall {time.perf_counter() - t0:.0f} s, {platform.processor() or platform.machine()}, "
        f"{mp.cpu_count()} cores, Python {sys.version.split()[0]}"
    )
    return 0 if all(s["success"] == 1.0 and s["collisions"] == 0 for s in summary) else 1


if __name__ == "__main__":
    raise SystemExit(main())
