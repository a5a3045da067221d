"""Non-convex workspace polygons and obstacles: exact convex pieces, safe and complete runs."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from bvcnav import Simulator, simulate
from bvcnav.geometry.simple_polygon import as_simple_polygon, hull_and_pockets, obstacle_pieces
from bvcnav.scenarios.loader import scenario_from_dict
from bvcnav.scenarios.model import Scenario, ScenarioError

L_HALL = [[0, 0], [10, 0], [10, 2], [2, 2], [2, 10], [0, 10]]
U_SHELF = [[-2, -2], [2, -2], [2, 2], [1, 2], [1, -1], [-1, -1], [-1, 2], [-2, 2]]


def star_polygon(radii: list[float]) -> np.ndarray:
    """A star-shaped (so simple) polygon with one vertex per radius, evenly spaced angles."""
    a = 2 * np.pi * np.arange(len(radii)) / len(radii)
    return np.c_[np.cos(a), np.sin(a)] * np.asarray(radii)[:, None]


@pytest.mark.parametrize(
    "bad",
    [
        [[0, 0], [2, 2], [2, 0], [0, 2]],  # bow tie
        [[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]],  # a vertex touches an edge
        [[0, 0], [4, 0], [4, 4], [0, 4], [0, 2], [6, 2], [6, 3], [0, 3]],  # edges cross
    ],
)
def test_polygons_that_are_not_simple_are_refused(bad):
    with pytest.raises(ValueError, match="not simple"):
        as_simple_polygon(bad, "w")
    with pytest.raises(ScenarioError, match=r"^workspace\.polygon: polygon is not simple"):
        Scenario(name="x", starts=[[1, 1]], goals=[[1, 1.5]], workspace=bad)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.3, 3.0), min_size=4, max_size=14))
def test_hull_minus_pockets_is_the_polygon(radii):
    poly = star_polygon(radii)
    hull, pockets = hull_and_pockets(poly)
    oracle = Polygon(poly)
    assert shapely.Polygon(hull).area == pytest.approx(oracle.area + sum(Polygon(p).area for p in pockets), rel=1e-9)
    # Pockets are convex, inside the hull, and their interiors miss the polygon.
    for p in pockets:
        e = np.roll(p, -1, 0) - p
        f = np.roll(e, -1, 0)
        assert np.all(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0] > 0)  # strictly convex, counter-clockwise
        assert Polygon(p).intersection(oracle).area < 1e-9 * oracle.area
    pieces = obstacle_pieces(poly)
    assert sum(Polygon(p).area for p in pieces) == pytest.approx(oracle.area, rel=1e-9)


def test_a_start_in_a_pocket_is_outside_the_workspace():
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.start: \[5\.0, 5\.0\] is outside the workspace polygon$"):
        Scenario(name="x", starts=[[5, 5]], goals=[[1, 9]], workspace=L_HALL)


def test_a_goal_near_the_inner_wall_names_the_workspace_when_eroded():
    wall = r"^robots\[0\]\.goal: within safety_radius .* of the wall of workspace\.polygon$"
    with pytest.raises(ScenarioError, match=wall):
        Scenario(name="x", starts=[[9, 1]], goals=[[1.9, 5]], workspace=L_HALL, erode=True, safety_radius=0.2)


def test_the_l_hall_run_keeps_every_centre_in_the_hall():
    sc = Scenario(
        name="l",
        starts=[[9, 1], [1, 9], [8, 1]],
        goals=[[1, 9], [9, 1], [1, 8]],
        workspace=L_HALL,
        safety_radius=0.2,
    )
    assert sc.erode is False  # a plain polygon keeps Guo & Zuo's centres-only default
    result = simulate(sc, "geometric")
    assert result.metrics["success"]
    assert result.metrics["collisions"] == 0 and result.metrics["workspace_violations"] == 0
    hall = Polygon(L_HALL).buffer(1e-9)
    pts = result.positions.reshape(-1, 2)
    assert shapely.contains_xy(hall, pts[:, 0], pts[:, 1]).all()


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
def test_a_u_shaped_obstacle_from_toml_is_avoided_with_the_whole_disc(controller):
    sc = scenario_from_dict(
        {
            "name": "u",
            "safety_radius": 0.2,
            "obstacles": [{"polygon": U_SHELF}],
            "robots": [
                {"start": [0.0, 0.5], "goal": [0.0, 5.0]},  # inside the U: must leave by its mouth
                {"start": [0.0, 4.0], "goal": [0.0, -4.0]},
                {"start": [-4.0, 0.0], "goal": [4.0, 0.0]},
            ],
        }
    )
    assert len(sc.obstacles) >= 3  # the U cut into convex pieces
    result = simulate(sc, controller)
    assert result.metrics["success"] and result.metrics["collisions"] == 0
    shelf = Polygon(U_SHELF)
    pts = result.positions.reshape(-1, 2)
    assert shapely.distance(shelf, shapely.points(pts)).min() >= 0.2 - 1e-9


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(2.0, 6.0), min_size=5, max_size=10),
    st.integers(0, 2**31 - 1),
    st.sampled_from(["geometric", "mpc", "ilqr"]),
)
def test_random_star_workspaces_keep_robots_inside_their_cells(radii, seed, controller):
    """Every step ends inside the robot's cell, and so inside the non-convex workspace."""
    poly = star_polygon(radii)
    rng = np.random.default_rng(seed)
    inner = Polygon(poly).buffer(-0.25)
    if inner.is_empty or inner.area < 1.0:
        return
    x0, y0, x1, y1 = inner.bounds
    pts: list[np.ndarray] = []
    while len(pts) < 6:
        p = rng.uniform([x0, y0], [x1, y1])
        if inner.contains(Point(p)) and all(np.hypot(*(p - q)) > 0.5 for q in pts):
            pts.append(p)
    starts = np.array(pts[:3])
    goals = np.array(pts[3:])
    sc = Scenario(name="star", starts=starts, goals=goals, workspace=poly, erode=True, safety_radius=0.2, max_steps=40)
    sim = Simulator(sc, controller)
    room = Polygon(poly).buffer(-0.2 + 1e-7)
    for _ in range(25):
        before = sim.positions.copy()
        cells = sim.cells
        sim.step()
        after = sim.positions
        for i in range(len(after)):
            if np.array_equal(after[i], before[i]):
                continue
            cell = Polygon(cells.cell(i)).buffer(1e-7)
            assert cell.contains(Point(after[i]))
        assert shapely.contains_xy(room, after[:, 0], after[:, 1]).all()


def test_the_t_hall_example_crosses_with_every_disc_inside_the_hall():
    from pathlib import Path

    from bvcnav.scenarios.loader import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "t_hall.toml")
    hall = Polygon([[-8, 0], [-1.5, 0], [-1.5, -8], [1.5, -8], [1.5, 0], [8, 0], [8, 3], [-8, 3]])
    result = simulate(sc, "geometric")
    assert result.metrics["success"] and result.metrics["collisions"] == 0
    pts = result.positions.reshape(-1, 2)
    assert shapely.contains_xy(hall.buffer(-0.2 + 1e-7), pts[:, 0], pts[:, 1]).all()  # erode = true: whole discs


COMB = (
    [[0.0, 0.0], [0.03, 0.0], [0.03, 0.02]]
    + [
        p
        for k in range(15)
        for p in ([0.03 - 0.002 * k, 0.02], [0.03 - 0.002 * k - 0.001, 0.03], [0.03 - 0.002 * (k + 1), 0.02])
    ]
    + [[0.0, 0.02]]
)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (5e5, 4.2e6)])
def test_pieces_keep_every_tooth_at_utm_coordinates(offset):
    """Slivers are judged by their area in a local frame: at 4e6 m the absolute one rounds to 1e-3 m^2."""
    comb = np.array(COMB) + offset
    pieces = obstacle_pieces(comb)
    local = [p - comb[0] for p in pieces]
    oracle = Polygon(comb - comb[0])
    assert sum(Polygon(p).area for p in local) == pytest.approx(oracle.area, rel=1e-6)
    tips = np.array([[0.03 - 0.002 * k - 0.001, 0.029] for k in range(15)])  # inside each tooth, near its tip
    covered = np.zeros(len(tips), dtype=bool)
    for p in local:
        covered |= shapely.contains_xy(Polygon(p).buffer(1e-9), tips[:, 0], tips[:, 1])
    assert covered.all()


def test_replace_starts_again_from_the_users_polygons():
    sc = Scenario(name="l", starts=[[9, 1]], goals=[[1, 9]], workspace=L_HALL, safety_radius=0.2)
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.goal: \[5\.0, 5\.0\] is outside the workspace polygon$"):
        sc.replace(goals=[[5.0, 5.0]], obstacles=[[[1, 1], [1.5, 1], [1.5, 1.5]]])  # the L's wall stays
    square = sc.replace(workspace=[[0, 0], [10, 0], [10, 10], [0, 10]], goals=[[5.0, 5.0]])
    assert square.obstacles is None  # no pocket of the L left behind
    moved = sc.replace(starts=[[8, 1]])
    assert len(moved.obstacles) == len(sc.obstacles) and np.array_equal(moved.workspace, sc.workspace)


ROOM_WITH_NOTCH = [[0, 0], [6, 0], [6, 6], [5, 6], [5, 4], [3, 4], [3, 2], [1, 2], [1, 6], [0, 6]]


def test_a_point_on_the_seam_of_two_pieces_is_refused():
    """A seam between pieces is in no piece's interior, yet outside the room / inside the obstacle."""
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.start: \[2\.0, 4\.0\] is outside the workspace polygon$"):
        Scenario(
            name="seam", starts=[[2.0, 4.0], [0.5, 0.5]], goals=[[2.0, 4.0], [5.5, 0.5]], workspace=ROOM_WITH_NOTCH
        )
    u = [[1, 1], [5, 1], [5, 5], [4, 5], [4, 3], [2, 3], [2, 5], [1, 5]]
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.start: inside obstacles\[0\]$"):
        Scenario(
            name="seam",
            starts=[[1.5, 3.0], [0.5, 0.5]],
            goals=[[1.5, 3.0], [5.5, 0.5]],
            workspace=[[0, 0], [6, 0], [6, 6], [0, 6]],
            obstacles=[u],
            erode=False,
        )
    # on the room's own boundary is inside (as for a convex polygon)
    sc = Scenario(name="edge", starts=[[0.0, 3.0]], goals=[[0.5, 5.5]], workspace=ROOM_WITH_NOTCH)
    assert simulate(sc, "geometric").metrics["success"]


def test_validating_a_long_boundary_is_fast_and_small():
    """Edge pairs are tested in blocks after a bounding-box filter, not all m^2 at once."""
    import tracemalloc

    poly = star_polygon(list(3 + np.sin(np.arange(4000) * 0.37)))
    tracemalloc.start()
    as_simple_polygon(poly)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 100e6  # bytes; all pairs at once took about 1 GB
