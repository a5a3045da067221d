"""Scenario validation at the boundary (issue 13): physical parameters, polygons, names, coordinates, routing.

Every repro file of the issue is a fixture in ``tests/data/scen_*.toml``.
"""

import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from bvcnav import ScenarioError, load_scenario, safe_velocities, scenarios
from bvcnav.geometry.polygon import as_convex_polygon, points_in_polygon
from bvcnav.navigation.routing import Router, segments_clear_of_discs
from bvcnav.scenarios import Scenario, scenario_from_dict
from bvcnav.scenarios.model import MAX_COORDINATE, MAX_TRAJECTORY_BYTES

DATA = Path(__file__).resolve().parent / "data"
ROOT = Path(__file__).resolve().parents[1]
PENTAGRAM = [[0.0, 10.0], [5.878, -8.09], [-9.511, 3.09], [9.511, 3.09], [-5.878, -8.09]]
SQUARE = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]]


def _doc(**top):
    doc = {
        "name": "t",
        "workspace": {"polygon": SQUARE},
        "robots": [{"start": [-5.0, 0.0], "goal": [5.0, 0.0]}, {"start": [5.0, 0.0], "goal": [-5.0, 0.0]}],
    }
    doc.update(top)
    return doc


def _raises(match, fn, *args, **kwargs):
    """fn raises a one-line ScenarioError matching ``match``, with no warning on the way."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ScenarioError, match=match) as info:
            fn(*args, **kwargs)
    assert "\n" not in str(info.value)
    return str(info.value)


# ------------------------------------------------------------ C: physical parameters


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("max_speed", 1e308, r"^max_speed: one step max_speed \* dt = .* larger than the scene"),
        ("max_speed", 1e4, r"^max_speed: .* use max_speed <= "),
        ("dt", 1e308, r"^dt: expected at most 3600 s"),
        ("dt", 1e4, r"^dt: expected at most"),
        ("max_steps", 10**12, r"^max_steps: a trajectory of .* use max_steps <= \d+"),
        ("max_steps", 10**400, r"^max_steps: a trajectory"),
        ("safety_radius", 1e300, r"^safety_radius: expected at most"),
        ("goal_tolerance", float("inf"), r"^goal_tolerance: expected a finite number"),
        ("max_speed", 10**400, r"^max_speed: expected a finite number"),
    ],
)
def test_physical_parameters_are_bounded(key, value, match):
    _raises(match, scenario_from_dict, _doc(**{key: value}))


def test_memory_bound_is_the_documented_formula():
    n = 1000
    most = MAX_TRAJECTORY_BYTES // (16 * n) - 1
    starts = np.column_stack([np.arange(n) * 1.0, np.zeros(n)])
    ok = Scenario(name="m", starts=starts, goals=starts + [0.0, 1.0], max_steps=most)
    assert (ok.max_steps + 1) * n * 2 * 8 <= MAX_TRAJECTORY_BYTES
    _raises(r"^max_steps: .*use max_steps <= " + str(most), ok.replace, max_steps=most + 1)


def test_circle_refuses_a_step_larger_than_the_scene_and_works_below():
    msg = _raises(r"^max_speed: ", scenarios.circle, n=20, max_speed=1e4)
    assert "201" in msg  # the hint: the largest speed that is accepted at dt = 0.2
    sc = scenarios.circle(n=20, max_speed=200.0)
    assert sc.max_speed * sc.dt <= np.ptp(np.vstack([sc.starts, sc.goals]), axis=0).max() + 4


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: scenarios.circle(n=0), r"^n: expected an integer >= 1"),
        (lambda: scenarios.circle(n=2.5), r"^n: expected an integer"),
        (lambda: scenarios.circle(n=10**9), r"^robots: .* too many"),
        (lambda: scenarios.circle(radius=float("nan")), r"^radius: expected a finite number"),
        (lambda: scenarios.circle(perturbation=-1.0), r"^perturbation: expected a number >= 0"),
        (lambda: scenarios.random(n=10, box=0.0), r"^box: expected a number > 0"),
        (lambda: scenarios.obstacles(size=1e300), r"^size: expected at most"),
        (lambda: scenarios.obstacles(obstacle_radius=(2.0, 1.0)), r"^obstacle_radius: expected min <= max"),
        (lambda: scenarios.bottleneck(per_side=-3), r"^per_side: expected an integer >= 1"),
        (lambda: scenarios.intersection(half_width=float("inf")), r"^half_width: expected a finite number"),
        (lambda: scenarios.circle(n=20, dt=1e308), r"^dt: expected at most"),
    ],
)
def test_builtins_check_their_parameters(call, match):
    _raises(match, call)


# ------------------------------------------------------------ D: polygons


@pytest.mark.parametrize("where", ["workspace", "region", "obstacle"])
def test_self_intersecting_polygons_are_refused_everywhere(where):
    if where == "workspace":
        _raises(r"^workspace\.polygon: polygon is not simple", load_scenario, DATA / "scen_ws_pentagram.toml")
        return
    doc = _doc()
    star = [[x * 0.2, y * 0.2] for x, y in PENTAGRAM]
    if where == "region":
        doc["workspace"] = {"regions": [SQUARE, PENTAGRAM]}
        match = r"^workspace\.regions\[1\]: polygon is not simple"
    else:
        doc["obstacles"] = [{"polygon": [[x, y + 5.0] for x, y in star]}]
        match = r"^obstacles\[0\]\.polygon: polygon is not simple"
    _raises(match, scenario_from_dict, doc)


def test_pentagram_is_refused_by_safe_velocities_instead_of_moving_a_robot_out():
    p = np.array([[-1.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="not simple"):
        safe_velocities(p, np.array([[5.0, 5.0], [0.0, 0.0]]), 0.2, 0.2, workspace=PENTAGRAM)


def test_square_listed_twice_round_is_refused():
    _raises(r"winds 2 times round", scenario_from_dict, _doc(workspace={"polygon": SQUARE + SQUARE}))


@pytest.mark.parametrize(
    "poly,match",
    [
        ([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2]], r"not convex \(it turns the other way at vertex 2\)"),
        ([[0, 0], [2, 0], [1, 0], [1, 1]], r"folds back on itself at vertex 1"),
        ([[0, 0], [1, 0], [2, 0]], r"zero area"),
        ([[0, 0], [0, 0], [1, 1]], r"at least 3 distinct vertices, got 2"),
    ],
)
def test_degenerate_polygons_name_the_problem(poly, match):
    with pytest.raises(ValueError, match=r"^p: .*" + match):
        as_convex_polygon(poly, "p")


def test_utm_square_keeps_its_corners_and_its_start():
    sc = load_scenario(DATA / "scen_utm.toml")
    assert len(sc.workspace) == 4
    assert points_in_polygon(sc.starts, sc.workspace).all() and points_in_polygon(sc.goals, sc.workspace).all()
    assert abs(Polygon(sc.workspace).area - 1600.0) < 1e-6


def test_repeated_vertex_is_dropped_not_a_real_one():
    sc = load_scenario(DATA / "scen_dupvert.toml")
    assert sorted(map(tuple, sc.workspace.tolist())) == sorted(map(tuple, SQUARE))


@pytest.mark.parametrize("offset", [0.0, 5e6])
def test_fine_circle_keeps_every_vertex(offset):
    t = np.linspace(0, 2 * np.pi, 100_000, endpoint=False)
    circle = offset + 10 * np.column_stack([np.cos(t), np.sin(t)])
    out = as_convex_polygon(circle)
    assert len(out) == 100_000
    assert Polygon(out).area == pytest.approx(Polygon(circle).area, rel=1e-12)


@given(st.integers(3, 12), st.floats(-1e6, 1e6), st.floats(1e-3, 1e3), st.integers(0, 2**32 - 1))
@settings(max_examples=60, deadline=None)
def test_random_convex_polygons_survive_translation_and_scaling(k, shift, scale, seed):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, k))
    if np.diff(np.r_[ang, ang[0] + 2 * np.pi]).max() >= np.pi - 1e-3:
        return  # not a polygon around its centre
    pts = shift + scale * np.column_stack([np.cos(ang), np.sin(ang)])
    out = as_convex_polygon(pts[::-1])  # CW in
    assert len(out) == len(np.unique(pts, axis=0))
    assert Polygon(out).exterior.is_ccw and Polygon(out).is_valid


# ------------------------------------------------------------ I: messages


def test_duplicate_start_names_two_distinct_robots():
    msg = _raises(r"^robots\[0\]\.start and robots\[1\]\.start coincide", load_scenario, DATA / "scen_dupstart0.toml")
    assert "robots[0].start and robots[0]" not in msg


def test_close_starts_give_distance_and_need():
    doc = _doc(robots=[{"start": [0.0, 0.0], "goal": [1.0, 0.0]}, {"start": [0.1, 0.0], "goal": [-1.0, 0.0]}])
    _raises(
        r"^robots\[0\]\.start and robots\[1\]\.start are 0\.1 m apart, need >= 0\.4 \(2\*safety_radius\)$",
        scenario_from_dict,
        doc,
    )


def test_obstacles_as_one_array_name_the_field():
    box = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])
    kw = dict(name="o", starts=[[-5.0, 0.0]], goals=[[5.0, 0.0]], workspace=np.array(SQUARE))
    msg = _raises(r"^obstacles: expected a list of polygons, got one \(4, 2\) array", Scenario, **kw, obstacles=box)
    assert "{}" not in msg
    assert len(Scenario(**kw, obstacles=box[None]).obstacles) == 1  # a (K, M, 2) array is a list


@pytest.mark.parametrize(
    "name,match",
    [
        ("a\x00b", r"^name: .* contains '\\x00'"),
        ("x" * 10_000, r"^name: expected at most 255 characters"),
        ("", r"^name: expected a non-empty string"),
        ("   ", r"^name: expected a non-empty string"),
        ("tab\there", r"^name: .* contains '\\t'"),
    ],
)
def test_names_must_be_printable_and_short(name, match):
    _raises(match, scenario_from_dict, _doc(name=name))


def test_traversal_fixture_loads_its_name_as_written():
    # a name with '/' or '..' is accepted: the CLI maps it to one safe directory (tests/test_cli_errors.py)
    assert load_scenario(DATA / "scen_trav.toml").name == "../../escaped"


def test_every_shipped_name_is_still_accepted():
    files = sorted((ROOT / "examples").glob("*.toml")) + sorted((ROOT / "benchmarks" / "scenarios").glob("*.toml"))
    assert len(files) >= 20
    for f in files:
        sc = load_scenario(f)
        assert sc.name == Path(sc.name).name and sc.n_robots >= 1


@pytest.mark.parametrize(
    "coord,match",
    [
        (1e300, r"^robots\[0\]\.start: coordinate 1e\+300 m is beyond the supported range"),
        (2 * MAX_COORDINATE, r"^robots\[0\]\.start: coordinate .* beyond"),
        (1e11, r"^robots\[0\]\.start: float64 resolves coordinates near 1e\+11 m only to"),
    ],
)
def test_huge_coordinates_are_refused_before_any_arithmetic(coord, match):
    doc = {"name": "far", "robots": [{"start": [coord, 0.0], "goal": [coord, 1.0]}]}
    _raises(match, scenario_from_dict, doc)


def test_shifted_fixture_is_refused_naming_a_robot():
    _raises(r"^robots\[\d+\]\.(start|goal): coordinate .* beyond", load_scenario, DATA / "scen_shift1e15.toml")


def test_resolution_is_relative_to_the_safety_radius():
    far = 5e8  # ulp 6e-8 m: fine for r_s = 0.2, not for r_s = 1e-6
    starts, goals = [[far, 0.0]], [[far, 1.0]]
    Scenario(name="ok", starts=starts, goals=goals)
    _raises(
        r"^robots\[0\]\.start: float64 resolves .* 0\.001 \* (safety_radius|goal_tolerance) = 1e-09 m",
        Scenario,
        name="no",
        starts=starts,
        goals=goals,
        safety_radius=1e-6,
        goal_tolerance=1e-6,
    )


def test_non_utf8_file_gives_one_line_with_the_file_name(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    msg = _raises(r"not UTF-8 text \(byte 0xe9 at offset 11\)", load_scenario, path)
    assert msg.startswith(str(path))


def test_nul_name_in_a_file_fails_at_load(tmp_path):
    path = tmp_path / "nul.toml"
    path.write_text('name = "a\\u0000b"\n[[robots]]\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n')
    _raises(r"^name: .* contains '\\x00'", load_scenario, path)


# ------------------------------------------------------------ G: routing from where the robot is


def test_start_close_to_the_only_obstacle_is_routed():
    sc = load_scenario(DATA / "scen_near.toml")
    router = Router(sc)
    pts = np.vstack([sc.starts[0], router.routes[0]])
    assert segments_clear_of_discs(pts[:-1], pts[1:], router.ws).all()
    np.testing.assert_array_equal(router.routes[0][-1], sc.goals[0])


def test_stress_seed_is_routable():
    sc = scenarios.obstacles(n=12, n_obstacles=9, seed=854788496)
    assert len(Router(sc).routes) == 12


def test_goal_enclosed_by_obstacles_is_refused_naming_the_robot():
    ring = [  # four bars round (3, 3), no gap a robot fits through
        [[1.0, 1.0], [5.0, 1.0], [5.0, 1.5], [1.0, 1.5]],
        [[1.0, 4.5], [5.0, 4.5], [5.0, 5.0], [1.0, 5.0]],
        [[1.0, 1.5], [1.5, 1.5], [1.5, 4.5], [1.0, 4.5]],
        [[4.5, 1.5], [5.0, 1.5], [5.0, 4.5], [4.5, 4.5]],
    ]
    doc = _doc(obstacles=[{"polygon": p} for p in ring])
    doc["robots"] = [{"start": [-5.0, 0.0], "goal": [3.0, 3.0]}]
    _raises(r"^robots\[0\]\.goal: \[3\.0, 3\.0\] is not reachable from robots\[0\]\.start", scenario_from_dict, doc)


def _free_space(sc, slack):
    m = sc.safety_radius
    region = shapely.union_all([Polygon(r).buffer(-m - slack, join_style="mitre") for r in sc.regions])
    grown = shapely.union_all([Polygon(o).buffer(m + slack, quad_segs=16) for o in sc.obstacles])
    return region.difference(grown)


@st.composite
def _obstacle_scenes(draw):
    """Random convex obstacles in a 12 m box and robots placed anywhere clear of them, some very close."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    k = draw(st.integers(1, 6))
    obs = []
    for _ in range(k):
        c = rng.uniform(-4.0, 4.0, 2)
        ang = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 7))))
        r = rng.uniform(0.3, 1.5)
        pts = c + r * np.column_stack([np.cos(ang), np.sin(ang)])
        obs.append(np.asarray(shapely.convex_hull(shapely.MultiPoint(pts)).exterior.coords)[:-1])
    n = draw(st.integers(1, 4))
    starts = rng.uniform(-5.5, 5.5, (n, 2))
    goals = rng.uniform(-5.5, 5.5, (n, 2))
    return obs, starts, goals


@given(_obstacle_scenes())
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_accepted_obstacle_scenarios_are_routable(scene):
    obs, starts, goals = scene
    box = [[-6.0, -6.0], [6.0, -6.0], [6.0, 6.0], [-6.0, 6.0]]
    try:
        sc = Scenario(name="h", starts=starts, goals=goals, regions=(box,), obstacles=tuple(obs))
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(("robots[", "obstacles[", "workspace."))
        if "not reachable" in msg:
            # Independent oracle: start and goal in different parts of the free space (shapely, 2 cm slack)
            i = int(msg[len("robots[") : msg.index("]")])
            free = _free_space(type("S", (), {"safety_radius": 0.2, "regions": (box,), "obstacles": obs}), -0.02)
            parts = list(getattr(free, "geoms", [free]))
            same = [p.covers(Point(starts[i])) and p.covers(Point(goals[i])) for p in parts]
            assert not any(same), "refused as unroutable, but shapely connects start and goal"
        return
    router = Router(sc)
    for i, route in enumerate(router.routes):
        pts = np.vstack([sc.starts[i], route])
        assert segments_clear_of_discs(pts[:-1], pts[1:], router.ws).all()
        np.testing.assert_array_equal(route[-1], sc.goals[i])
