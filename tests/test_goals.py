"""Goals as fleets use them: CAPT assignment, slots, formations, waypoints, lifelong, goal swaps."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Simulator, scenarios, simulate
from bvcnav.goals import (
    TaskStream,
    assign_goals,
    capt_clearance,
    formation_points,
    hexagonal_slots,
    min_distance_along_straight_paths,
)
from bvcnav.scenarios import ScenarioError, load_scenario, scenario_from_dict

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _min_pair(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    d[np.diag_indices(len(p))] = np.inf
    return float(d.min())


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_assignment_is_optimal_against_brute_force(n, seed):
    rng = np.random.default_rng(seed)
    s, g = rng.uniform(-5, 5, (n, 2)), rng.uniform(-5, 5, (n, 2))
    perm = assign_goals(s, g)
    assert sorted(perm.tolist()) == list(range(n))
    cost = lambda p: float(np.sum((s - g[list(p)]) ** 2))  # noqa: E731
    best = min(cost(p) for p in itertools.permutations(range(n)))
    assert cost(perm) <= best + 1e-9


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 30), seed=st.integers(0, 10_000))
def test_capt_straight_paths_are_collision_free_under_its_spacing(n, seed):
    """Turpin et al. 2014, Theorem 2: starts and goals >= 2 sqrt(2) R apart -> paths >= 2 R apart."""
    R = 0.2
    rng = np.random.default_rng(seed)
    spacing = 2 * np.sqrt(2) * R

    def spread(k):
        pts = [rng.uniform(-4, 4, 2)]
        while len(pts) < k:
            c = rng.uniform(-4, 4, 2)
            if min(np.linalg.norm(c - q) for q in pts) >= spacing:
                pts.append(c)
        return np.array(pts)

    s, g = spread(n), spread(n)
    assert capt_clearance(s, g) >= spacing
    assigned = g[assign_goals(s, g)]
    assert min_distance_along_straight_paths(s, assigned) >= 2 * R - 1e-9


@pytest.mark.parametrize(
    "region",
    [
        {"polygon": [[0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [0.0, 4.0]]},
        {"polygon": [[0.0, 0.0], [0.0, 5.0], [5.0, 0.0]]},  # clockwise triangle
        {"center": [3.0, -2.0], "radius": 3.0},
        {"center": [-75.0, -75.0]},  # a shared destination point: slots around it
    ],
)
def test_slots_lie_inside_and_keep_the_spacing(region):
    rs, n = 0.2, 25
    spacing = 2 * rs + 0.02
    pts = hexagonal_slots(
        n, spacing, margin=rs, **{k: np.asarray(v) if k != "radius" else v for k, v in region.items()}
    )
    assert pts.shape == (n, 2)
    assert _min_pair(pts) >= spacing - 1e-9
    if "polygon" in region:
        from shapely.geometry import Point, Polygon

        poly = Polygon(region["polygon"])
        assert all(poly.contains(Point(p)) and poly.exterior.distance(Point(p)) >= rs - 1e-9 for p in pts)
    elif "radius" in region:
        assert np.all(np.linalg.norm(pts - region["center"], axis=1) <= region["radius"] - rs + 1e-9)


def test_a_region_too_small_is_a_clear_error():
    with pytest.raises(ValueError, match=r"^groups\[2\]\.goal_region: holds \d+ slots .* need 50"):
        hexagonal_slots(50, 0.42, center=[0.0, 0.0], radius=1.0, margin=0.2, field="groups[2].goal_region")


def test_formation_points_keep_the_spacing():
    pts = formation_points("BVC", 200, 0.5)
    assert pts.shape == (200, 2) and _min_pair(pts) >= 0.5 - 1e-9
    with pytest.raises(ValueError, match="text"):
        formation_points("bvc?", 10, 0.5)


def test_unlabelled_formation_arrives_faster_than_labelled():
    sc = scenarios.formation(n=100)
    unl = simulate(sc)
    lab = simulate(sc.replace(assignment="labelled"), max_steps=600)
    assert unl.metrics["success"] and unl.metrics["collisions"] == 0
    assert lab.metrics["collisions"] == 0
    # CAPT's assignment is the minimum total squared path: a labelled run (goals in input order) is longer
    assert unl.metrics["path_length_total"] < lab.metrics["path_length_total"]
    assert lab.metrics["success"] is False or unl.metrics["steps"] <= lab.metrics["steps"]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), controller=st.sampled_from(["geometric", "mpc"]))
def test_goal_swaps_never_break_the_safety_property(seed, controller):
    base = scenarios.random(16, seed=seed)
    sc = base.replace(assignment="unlabelled")
    sim = Simulator(sc, controller)
    for _ in range(60):
        p = np.array(sim.step())
        assert _min_pair(p) >= 2 * sc.safety_radius - 1e-9
    res = sim.result()
    assert res.metrics["collisions"] == 0
    assert np.all(np.isfinite(res.positions))


def test_a_waypoint_loop_visits_its_points_in_order():
    sc = load_scenario(EXAMPLES / "patrol.toml")
    sim = Simulator(sc)
    res = sim.run(500)
    visits = sim.mission.parts[0].visits if hasattr(sim.mission, "parts") else sim.mission.visits
    order = [k for _, k in visits[0]]
    assert len(order) >= 5
    assert order == [k % 4 for k in range(len(order))]  # 0 (the goal), 1, 2, 3, 0, ...
    assert [k for _, k in visits[2]] == [0, 1]  # the shuttle: goal, then its one waypoint, then stop
    assert res.metrics["collisions"] == 0 and res.metrics["waypoints_visited"] >= 7
    assert res.metrics["success"]  # the patrols loop, the shuttle is done, nobody stuck


def test_lifelong_completes_tasks_without_collisions():
    sc = load_scenario(EXAMPLES / "lifelong.toml")
    res = simulate(sc)
    assert res.steps == 600  # 120 s at dt = 0.2: the time budget, not max_steps
    m = res.metrics
    assert m["collisions"] == 0 and m["tasks_completed"] >= 20
    assert m["throughput_per_min"] == pytest.approx(m["tasks_completed"] / 2.0)
    assert m["mean_task_time_s"] > 0 and m["success"]


def test_task_stream_keeps_new_goals_apart():
    stream = TaskStream(0.2, box=np.array([[0.0, 0.0], [3.0, 3.0]]), seed=4)
    goals = np.array([[0.5, 0.5], [1.0, 1.0], [2.0, 2.0]])
    for _ in range(50):
        new = stream.next_goals(goals, np.array([1]))
        goals[1] = new[0]
        assert _min_pair(goals) >= 0.4


def test_groups_share_a_destination_point_as_written_in_rvo2_blocks():
    sc = load_scenario(EXAMPLES / "blocks_groups.toml")
    assert sc.n_robots == 100 and sc.assignment == "unlabelled"
    assert sorted(set(sc.group.tolist())) == [1, 2, 3, 4]
    assert _min_pair(np.asarray(sc.goals)) >= 2 * sc.safety_radius
    near = np.linalg.norm(sc.goals[sc.group == 1] - [-75.0, -75.0], axis=1)
    assert near.max() < 20.0  # slots packed around the shared point


@pytest.mark.parametrize(
    "doc, match",
    [
        ({"groups": [{"n": 3, "start_region": {"center": [0, 0]}}]}, r"^groups\[0\]\.goal_region: missing"),
        (
            {"groups": [{"n": 3, "start_region": {"center": [0, 0]}, "goal_region": {"center": [9, 9]}, "x": 1}]},
            r"^groups\[0\]\.x: unknown key",
        ),
        (
            {
                "groups": [
                    {"n": 500, "start_region": {"center": [0, 0], "radius": 1.0}, "goal_region": {"center": [9, 9]}}
                ]
            },
            r"^groups\[0\]\.start_region: holds",
        ),
        ({"assignment": "random"}, r"^assignment: expected one of labelled, unlabelled"),
        ({"lifelong": {"seed": 1}}, r"^lifelong\.duration_s: missing"),
        ({"lifelong": {"duration_s": -1}}, r"^lifelong\.duration_s: expected a number > 0"),
        ({"robots": [{"start": [0, 0], "goal": [1, 0], "waypoints": [[1, 2, 3]]}]}, r"^robots\[0\]\.waypoints\[0\]"),
        ({"robots": [{"start": [0, 0], "goal": [1, 0], "loop": "yes"}]}, r"^robots\[0\]\.loop: expected true or false"),
    ],
)
def test_mission_fields_name_the_field(doc, match):
    data = {"name": "t", "robots": [{"start": [-3.0, 0.0], "goal": [3.0, 0.0]}], **doc}
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(data)


def test_fleet_changes_carry_mission_state():
    sc = load_scenario(EXAMPLES / "patrol.toml")
    sim = Simulator(sc)
    for _ in range(20):
        sim.step()
    sim.add_robots([[5.0, 0.0]], [[-5.0, 0.0]])
    sim.remove_robots([2])
    res = sim.run(100)
    assert res.metrics["collisions"] == 0
    assert bvcnav.Simulator is Simulator


def test_goal_history_is_saved_and_drawn(tmp_path):
    from bvcnav import viz
    from bvcnav.io import load_result, save_result

    sc = load_scenario(EXAMPLES / "lifelong.toml")
    res = simulate(sc, max_steps=150)
    hist = res.goal_history
    assert hist is not None and hist.shape[1] == 4 and len(hist) > sc.n_robots
    assert np.all(hist[: sc.n_robots, 0] == 0) and np.all(np.diff(hist[:, 0]) >= 0)  # in step order
    # each robot's last goal in the history is its current goal
    for i in range(sc.n_robots):
        np.testing.assert_array_equal(hist[hist[:, 1] == i][-1, 2:], res.scenario.goals[i])
    files = save_result(res, tmp_path)
    lines = files["goals_csv"].read_text().splitlines()
    assert lines[0] == "step,t,robot,goal_x,goal_y" and len(lines) == len(hist) + 1
    np.testing.assert_allclose(load_result(tmp_path).goal_history, hist)
    ax = viz.plot_trajectories(res)
    assert "goals given" in [t.get_text() for t in ax.get_legend().get_texts()]
    unl = simulate(scenarios.formation(n=20), max_steps=5)
    ax = viz.plot_trajectories(unl)
    assert "assignment" in [t.get_text() for t in ax.get_legend().get_texts()]
