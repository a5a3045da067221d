"""Regions, obstacles and routing (issue 6): geometry vs shapely, safety properties, scenarios."""

from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient

from bvcnav import ScenarioError, load_scenario, scenarios, simulate
from bvcnav.cells import compute_cells
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.convex import erode_polygon, offset_polygon, segments_clear
from bvcnav.navigation.routing import Router, inflated_obstacles, region_graph
from bvcnav.scenarios import BUILTINS, scenario_from_dict
from bvcnav.scenarios.corridors import bottleneck, cross, cross_convex, cross_regions, obstacles
from bvcnav.workspace import Workspace, workspace_of

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = 1e-7


def _union(ws: Workspace):
    return shapely.union_all([Polygon(r) for r in ws.regions])


def _disc_inside(ws: Workspace, p: np.ndarray) -> np.ndarray:
    """Independent oracle (shapely): the disc of radius margin at each p lies in the union, off obstacles."""
    union = _union(ws)
    obs = [Polygon(o) for o in ws.obstacles]
    ok = []
    for x in p:
        pt = Point(x)
        inside = union.covers(pt) and union.exterior.distance(pt) >= ws.margin - TOL
        if union.interiors:
            inside &= all(Polygon(h).distance(pt) >= ws.margin - TOL for h in union.interiors)
        # Signed distance to each obstacle (negative inside) must be >= margin.
        clear = all((-o.exterior.distance(pt) if o.contains(pt) else o.distance(pt)) >= ws.margin - TOL for o in obs)
        ok.append(inside and clear)
    return np.array(ok)


# ------------------------------------------------------------------ geometry


@given(st.floats(0.01, 0.9), st.integers(0, 10**6))
@settings(max_examples=40, deadline=None)
def test_erode_and_offset_match_shapely(r, seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(8, 2)) * 2
    poly = orient(Polygon(pts).convex_hull)
    hull = np.asarray(poly.exterior.coords)[:-1]
    er = erode_polygon(hull, r)
    ref = poly.buffer(-r, join_style="mitre")
    if ref.is_empty:
        assert len(er) == 0 or Polygon(er).area < 1e-9
    else:
        assert abs(Polygon(er).area - ref.area) <= 1e-7 * (1 + ref.area)
    grown = offset_polygon(hull, r)
    # The mitered offset contains the disc-grown polygon and every edge is r away.
    assert Polygon(grown).buffer(1e-9).covers(poly.buffer(r, quad_segs=16))


def test_obstacle_distances_and_segments_vs_shapely():
    sc = obstacles()
    ws = workspace_of(sc)
    rng = np.random.default_rng(1)
    p = rng.uniform(-10, 10, size=(200, 2))
    dist, _closest = ws.obstacle_distances(p)
    for j, o in enumerate(ws.obstacles):
        poly = Polygon(o)
        ref = np.array([poly.exterior.distance(Point(x)) * (-1 if poly.contains(Point(x)) else 1) for x in p])
        outside = ref > 0
        assert np.allclose(dist[outside, j], ref[outside], atol=1e-9)
        assert np.all(dist[~outside, j] <= 1e-12)
    a, b = p[:100], p[100:]
    A, c = inflated_obstacles(ws, 0.0)
    clear = segments_clear(a, b, A, c)
    grown = [Polygon(offset_polygon(o, ws.margin)) for o in ws.obstacles]
    ref = np.array([not any(g.intersection(LineString([x, y])).length > 1e-6 for g in grown) for x, y in zip(a, b)])
    assert np.array_equal(clear, ref)


# ------------------------------------------------------- safety properties


def _free_configuration(ws: Workspace, n: int, rs: float, rng) -> np.ndarray:
    """Random collision-free robot positions in the free space (rejection sampling)."""
    lo = np.min([r.min(axis=0) for r in ws.regions], axis=0)
    hi = np.max([r.max(axis=0) for r in ws.regions], axis=0)
    pts = []
    for _ in range(4000):
        x = rng.uniform(lo, hi)
        if ws.violations(x[None])[0]:
            continue
        if pts and np.min(np.linalg.norm(np.array(pts) - x, axis=1)) < 2 * rs + 1e-6:
            continue
        pts.append(x)
        if len(pts) == n:
            break
    return np.array(pts)


@pytest.mark.parametrize(
    "make",
    [cross, bottleneck, obstacles, lambda: obstacles(erode=False)],
    ids=["cross", "bottleneck", "obstacles", "obstacles-centres-only"],
)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 25), reach=st.floats(0.05, 3.0))
@settings(max_examples=25, deadline=None)
def test_one_step_stays_in_free_space(make, seed, n, reach):
    """One geometric step never leaves the union of regions / enters an obstacle (grown by r_s when eroded)."""
    sc = make()
    ws = workspace_of(sc)
    rng = np.random.default_rng(seed)
    p = _free_configuration(ws, n, sc.safety_radius, rng)
    assert not ws.violations(p).any()
    region = ws.assign_regions(p)
    # Any region holding the robot is a valid base (as after a switch).
    inside = ws.in_regions(p)
    alt = np.array([rng.choice(np.flatnonzero(row)) for row in inside])
    targets = p + rng.normal(size=p.shape) * 5
    for reg in (region, alt):
        base = ws.base_polygons(p, reg)
        cells = compute_cells(p, sc.safety_radius, base_polygons=base)
        assert np.all(cells.counts >= 3)  # every robot sits in a non-empty cell
        nxt, projected = geometric_step(cells, p, targets, reach)
        assert projected == 0  # every robot starts inside its own cell
        assert not ws.violations(nxt).any()
        assert _disc_inside(ws, nxt).all()
        if n > 1:
            d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2) + np.eye(n) * 1e9
            assert d.min() >= 2 * sc.safety_radius - 1e-9
        # The whole cell (not just the step) lies in the free space.
        assert not ws.violations(cells.vertices, tol=1e-7).any()


def test_base_polygon_contains_robot_and_excludes_grown_obstacles():
    sc = obstacles()
    ws = workspace_of(sc)
    p = _free_configuration(ws, 30, sc.safety_radius, np.random.default_rng(3))
    verts, offsets = ws.base_polygons(p)
    for i in range(len(p)):
        poly = Polygon(verts[offsets[i] : offsets[i + 1]])
        assert poly.buffer(1e-9).covers(Point(p[i]))
        for o in ws.obstacles:
            assert poly.distance(Polygon(o)) >= sc.safety_radius - 1e-9


# ------------------------------------------------------------------ routing


def test_cross_router_goes_through_the_middle():
    sc = cross()
    router = Router(sc)
    edges, portals = region_graph(router.ws)
    assert edges == [(0, 1)] and np.allclose(portals, 0.0)
    for i in range(sc.n_robots):
        turns = abs(sc.starts[i] @ sc.goals[i]) < 1e-9  # start and goal in perpendicular arms
        route = router.routes[i]
        if turns:
            assert len(route) == 2 and np.allclose(route[0], 0.0)
        else:
            assert len(route) == 1


def test_robots_switch_regions_only_inside_the_overlap():
    """Over a whole run every robot stays inside its current base region (so its cell is inside it)."""
    from bvcnav.navigation import DeadlockOptions, Navigator

    sc = cross()
    nav = Navigator(sc, DeadlockOptions())
    ws = nav.router.ws
    p = np.array(sc.starts)
    rows = np.arange(sc.n_robots)
    used = set()
    for _ in range(400):
        if nav.reached(p).all():
            break
        region = nav.router.region.copy()
        assert ws.in_regions(p)[rows, region].all()
        used |= set(zip(rows.tolist(), region.tolist()))
        cells = compute_cells(p, sc.safety_radius, base_polygons=ws.base_polygons(p, region))
        for i in rows:  # cell i lies in robot i's region
            assert ws.in_regions(cells.cell(i), 1e-7)[:, region[i]].all()
        nxt, _ = geometric_step(cells, p, nav.targets(p), sc.max_speed * sc.dt)
        nav.update(p, nxt)
        p = nxt
    assert nav.reached(p).all()
    # Turning robots used both bars, straight ones only their own.
    turning = [i for i in rows if abs(sc.starts[i] @ sc.goals[i]) < 1e-9]
    assert all({(i, 0), (i, 1)} <= used for i in turning)


def test_cli_runs_a_builtin_with_regions(tmp_path):
    import json

    import matplotlib

    matplotlib.use("Agg")
    from bvcnav.cli import main

    assert main(["run", "bottleneck", "--out", str(tmp_path / "b"), "--no-gif", "--quiet"]) == 0
    metrics = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert metrics["success"] and metrics["collisions"] == 0 and metrics["workspace_violations"] == 0


def test_obstacle_routes_are_visible_legs():
    sc = obstacles()
    router = Router(sc)
    A, c = inflated_obstacles(router.ws, 0.0)
    for i, route in enumerate(router.routes):
        pts = np.vstack([sc.starts[i], route])
        assert segments_clear(pts[:-1], pts[1:], A, c).all()


# --------------------------------------------------------------- scenarios


@pytest.mark.parametrize("name", ["cross", "bottleneck", "obstacles"])
def test_builtin_runs_safely_to_success(name):
    sc = BUILTINS[name]()
    result = simulate(sc)
    m = result.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert m["workspace_violations"] == 0
    ws = workspace_of(sc)
    assert _disc_inside(ws, result.positions[:: max(1, result.steps // 40)].reshape(-1, 2)).all()


def test_regions_and_obstacles_together():
    from bvcnav.scenarios.corridors import _box

    obs = (_box(2.6, -0.3, 3.3, 0.4), _box(-0.4, -3.4, 0.3, -2.7), _box(-3.3, 0.5, -2.6, 1.2))
    sc = cross().replace(obstacles=obs, name="cross_obstacles")
    result = simulate(sc)
    m = result.metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert _disc_inside(workspace_of(sc), result.positions[::5].reshape(-1, 2)).all()


def test_spec_convex_model_cuts_corners_and_regions_do_not():
    # Guo & Zuo's convex model of the cross: cells reach into the corners outside the true
    # cross (whether a robot then goes there depends on the navigation); regions: no robot
    # ever leaves the true cross.
    true_cross = Workspace.build(cross_regions(), (), 0.0)
    convex = simulate(cross_convex(), record_cells=True)
    regions = simulate(cross(), record_cells=True)
    assert convex.metrics["success"] and regions.metrics["success"]
    assert true_cross.violations(convex.cells[0].vertices).sum() > 0
    assert true_cross.violations(regions.positions.reshape(-1, 2)).sum() == 0
    assert all(true_cross.violations(c.vertices).sum() == 0 for c in regions.cells)


@pytest.mark.parametrize("name", ["cross", "bottleneck", "obstacles"])
def test_examples_match_builtins(name):
    a = load_scenario(EXAMPLES / f"{name}.toml")
    b = BUILTINS[name]()
    assert np.allclose(a.starts, b.starts, atol=1e-6) and np.allclose(a.goals, b.goals, atol=1e-6)
    assert len(a.regions) == len(b.regions) and a.erode and b.erode
    for x, y in zip(a.regions + (a.obstacles or ()), b.regions + (b.obstacles or ())):
        assert np.allclose(x, y, atol=1e-6)


# --------------------------------------------------------------- validation

SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]


def _doc(**extra):
    doc = {"name": "t", "workspace": {"regions": [SQUARE]}, "robots": [{"start": [1.0, 1.0], "goal": [3.0, 3.0]}]}
    doc.update(extra)
    return doc


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d["workspace"]["regions"].append([[5, 0], [6, 0], [5.5, 0.5], [6, 1], [5, 1]]),
            r"workspace.regions\[1\]: polygon is not convex",
        ),
        (
            lambda d: d["workspace"]["regions"].append([[10, 0], [12, 0], [12, 2], [10, 2]]),
            r"workspace.regions\[1\]: does not overlap",
        ),
        (
            lambda d: d["workspace"]["regions"].append([[3.7, 0], [8, 0], [8, 1], [3.7, 1]]),
            r"workspace.regions\[1\]: does not overlap the rest of the workspace after erosion",
        ),
        (
            lambda d: d.update(obstacles=[{"polygon": [[2.5, 2.0], [3.8, 2.5], [3.0, 3.8]]}]),
            r"robots\[0\].goal: inside obstacles\[0\]",
        ),
        (
            lambda d: d.update(
                obstacles=[
                    {"polygon": [[0.5, 2.5], [1.5, 2.5], [1.0, 3.5]]},
                    {"polygon": [[2.5, 2.0], [3.8, 2.5], [3.0, 3.8]]},
                ]
            ),
            r"robots\[0\].goal: inside obstacles\[1\]",
        ),
        (
            lambda d: d["robots"][0].update(start=[0.1, 1.0]),
            r"robots\[0\].start: \[0.1, 1.0\] is outside every region of workspace.regions \(eroded",
        ),
        (lambda d: d["robots"][0].update(start=[5.0, 1.0]), r"robots\[0\].start: .* is outside every region"),
        (lambda d: d["workspace"].update(polygon=SQUARE), "not both"),
        (lambda d: d["workspace"].update(erode=1), "workspace.erode: expected true or false"),
        (lambda d: d["workspace"].update(holes=[]), r"workspace.holes: unknown key"),
        (
            lambda d: d.update(obstacles=[{"polygon": [[1, 1], [2, 1], [2, 2]], "height": 1}]),
            r"obstacles\[0\].height: unknown key",
        ),
        (
            lambda d: d.update(obstacles=[{"polygon": [[1, 1], [2, 2], [2, 1], [1, 2]]}]),
            r"obstacles\[0\].polygon: polygon is not simple",
        ),
        (lambda d: d.update(center={"position": [2.0, 2.0], "radius": 0.5}), "center: not supported"),
        (
            lambda d: d["workspace"].update(regions=[[[0, 0], [0.3, 0], [0.3, 4], [0, 4]]]),
            r"workspace.regions\[0\]: too thin",
        ),
    ],
)
def test_validation_names_the_field(change, message):
    doc = _doc()
    change(doc)
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(doc)


def test_start_near_obstacle_needs_the_whole_disc():
    doc = _doc(obstacles=[{"polygon": [[1.1, 0.5], [2.0, 0.5], [2.0, 1.5], [1.1, 1.5]]}])
    with pytest.raises(ScenarioError, match=r"robots\[0\].start: within safety_radius .* of obstacles\[0\]"):
        scenario_from_dict(doc)
    doc["workspace"]["erode"] = False  # centres only (spec eq. 2): allowed
    sc = scenario_from_dict(doc)
    assert not sc.erode and workspace_of(sc).margin == 0.0


def test_plain_workspace_keeps_centres_only_unless_eroded():
    sc = scenarios.intersection()
    assert sc.erode is False and workspace_of(sc) is None
    er = sc.replace(erode=True)
    ws = workspace_of(er)
    assert ws.margin == sc.safety_radius
    r = simulate(er)
    assert r.metrics["success"] and r.metrics["workspace_violations"] == 0


def test_obstacles_in_the_open_plane_are_routed_around_safely():
    """RVO2's Blocks has no workspace: four square blocks in the open plane, groups crossing."""
    from bvcnav import Scenario, simulate
    from bvcnav.viz import cells_at

    blocks = tuple(
        np.array([[x0, y0], [x0 + 30.0, y0], [x0 + 30.0, y0 + 30.0], [x0, y0 + 30.0]])
        for x0, y0 in ((10, 10), (-40, 10), (10, -40), (-40, -40))
    )
    corners = [np.array([sx * (55.0 + 5 * i), sy * 55.0]) for sx in (1, -1) for sy in (1, -1) for i in range(3)]
    sc = Scenario(
        name="blocks_open", starts=corners, goals=[-c for c in corners], safety_radius=1.0, dt=0.25,
        max_speed=2.0, goal_tolerance=0.5, max_steps=2000, obstacles=blocks,
    )  # fmt: skip
    assert sc.workspace is None and sc.erode  # eroded obstacles: whole discs stay off the blocks
    res = simulate(sc, record_cells=True)
    assert res.metrics["success"]
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    for t in (0, res.steps // 2):  # every cell keeps r_s off every block
        cells = cells_at(res, t)
        for i in range(sc.n_robots):
            for o in blocks:
                poly = Polygon(o)
                assert all(poly.distance(Point(v)) >= sc.safety_radius - 1e-6 for v in cells.cell(i))
