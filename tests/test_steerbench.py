"""SteerBench ports (Menge's examples/core/steerbench): the originals' layouts, and BVC runs that arrive safely."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import ScenarioError, scenarios, simulate
from bvcnav.cli import BUILTIN_NAMES
from bvcnav.navigation.passage_gates import route_hold
from bvcnav.navigation.routing import Router
from bvcnav.scenarios import STEERBENCH_BUILTINS
from bvcnav.scenarios.steerbench import SEEDED

from .stepchecks import assert_steps_stay_in_cells, min_pair

#: name -> (agents, goal tolerance m, obstacles) as in Menge's *S.xml / *B.xml
ORIGINAL = {
    "steerbench_4way_confusion": (4, 0.1, 0),
    "steerbench_curves": (1, 0.25, 6),
    "steerbench_doorway_twoway": (2, 0.25, 4),
    "steerbench_double_squeeze": (4, 0.25, 2),
    "steerbench_frogger": (4, 0.1, 0),
    "steerbench_oncoming_obstacle": (2, 0.25, 1),
    "steerbench_simple": (1, 0.25, 0),
    "steerbench_surprise": (2, 0.1, 4),
    "steerbench_wall_squeeze": (3, 0.25, 3),
}


def test_every_menge_steerbench_scene_is_a_builtin_the_cli_knows():
    assert set(STEERBENCH_BUILTINS) == set(ORIGINAL)
    for name, factory in STEERBENCH_BUILTINS.items():
        assert scenarios.BUILTINS[name] is factory and name in BUILTIN_NAMES


@pytest.mark.parametrize("name", sorted(ORIGINAL))
def test_generators_keep_mengess_counts_radius_speed_step_and_arrival_test(name):
    n, tol, n_obstacles = ORIGINAL[name]
    sc = STEERBENCH_BUILTINS[name](seed=3) if name in SEEDED else STEERBENCH_BUILTINS[name]()
    if name not in SEEDED:  # no randomness: a seed is an error, not silently ignored
        with pytest.raises(ScenarioError, match=f"seed: the {name} scenario has no randomness"):
            STEERBENCH_BUILTINS[name](seed=3)
    assert sc.name == name and sc.n_robots == n
    assert sc.safety_radius == 0.5 and np.all(sc.robot_radii == 0.5)  # Menge's r
    assert sc.max_speed == 1.04 and np.all(sc.robot_speeds == 1.04)  # Menge's pref_speed
    assert sc.dt == 0.1 and sc.goal_tolerance == tol
    assert len(sc.obstacles or ()) == n_obstacles
    assert min_pair(sc.starts) >= 1.0 - 1e-9 and min_pair(sc.goals) >= 1.0 - 1e-9  # r_i + r_j apart
    with pytest.raises(ScenarioError, match=f"n: {name} has a fixed {n} agents"):
        STEERBENCH_BUILTINS[name](n=n + 1)


def test_spot_checks_of_coordinates_and_obstacles():
    sc = scenarios.steerbench_doorway_twoway()
    np.testing.assert_array_equal(sc.starts, [[10, 1], [-10, 1]])
    np.testing.assert_array_equal(sc.goals, [[-30, 1.05], [30, 1.05]])  # the final state's goals
    door = [o for o in sc.obstacles if np.ptp(o[:, 0]) < 1]  # the two posts at x = -0.2 .. 0
    assert sorted(float(o[:, 1].min()) for o in door) == [-3.0, 1.1] and sorted(float(o[:, 1].max()) for o in door) == [
        -0.1,
        5.0,
    ]
    sc = scenarios.steerbench_4way_confusion()
    np.testing.assert_array_equal(sc.goals, [[-1, 10.1], [-1, -10.1], [10, -1], [-10, -1]])
    sc = scenarios.steerbench_curves()
    assert np.allclose(sc.obstacles[1].min(axis=0), [-100, 0.01]) and np.allclose(sc.obstacles[1].max(axis=0), [4.1, 2])
    # agents sent to one Menge point keep their start formation around it
    sc = scenarios.steerbench_double_squeeze()
    np.testing.assert_array_equal(sc.goals, [[15, -0.5], [-15, -0.5], [15, 0.5], [-15, 0.5]])
    sc = scenarios.steerbench_wall_squeeze()
    np.testing.assert_array_equal(sc.goals, [[-10, 0], [10, 0.5], [10, -0.5]])


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_displaced_starts_stay_within_mengess_bounds_and_mirror_goals_follow_them(seed):
    sc = scenarios.steerbench_frogger(seed=seed)
    assert np.linalg.norm(sc.starts[0] - [-0.5, -8.5]) <= 1.0
    np.testing.assert_allclose(sc.goals[0], sc.starts[0] * [1, -1])  # mirror in y of the displaced start
    np.testing.assert_array_equal(sc.goals[1:], [[9.5, 0.5], [-13.5, 4.5], [16.5, 6.5]])
    sc = scenarios.steerbench_surprise(seed=seed)
    assert np.linalg.norm(sc.starts[0] - [0, 10]) <= 0.5
    sc = scenarios.steerbench_simple(seed=seed)
    np.testing.assert_array_equal(sc.goals, [[-1, 10]])
    np.testing.assert_array_equal(sc.waypoints[0], [[-1, 0]])  # Walk2: back to the farthest goal


@pytest.mark.parametrize(
    "name",
    ["steerbench_curves", "steerbench_simple", "steerbench_surprise", "steerbench_oncoming_obstacle"],
)
def test_fast_scenes_arrive_without_collisions(name):
    m = simulate(STEERBENCH_BUILTINS[name]()).metrics
    assert m["success"], m["reached"]
    assert m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["min_normalised_distance"] >= 1.0 - 1e-9


def test_curves_agent_walks_round_every_bend_within_the_route_length():
    """The agent is admitted to the one-lane channel while still below the first wall (the approach
    test is along the channel's axis only); it must walk on round the corner, not hold at a waypoint."""
    sc = scenarios.steerbench_curves()
    res = simulate(sc)
    route = np.vstack([sc.starts[:1], Router(sc).routes[0]])
    length = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum())
    assert res.metrics["success"]
    assert res.metrics["makespan_s"] <= 1.2 * length / sc.max_speed


def test_route_hold_releases_only_staging_robots_that_do_not_see_their_staging_point():
    sim = bvcnav.Simulator(scenarios.steerbench_curves())
    rule = sim._nav.passages
    sim.step()
    assert rule.staging[0]  # admitted at once: within the approach along the channel's axis
    assert not route_hold(rule)[0] and rule.holding[0]  # its staging point is behind the wall
    hold = route_hold(rule)
    hold[:] = True  # a new array: the rule's own state is untouched
    assert not route_hold(rule)[0]


def _curves_crowd(starts):
    sc = scenarios.steerbench_curves()
    goals = np.array([[0.0, 13.0]]) + np.c_[np.arange(len(starts)) * 1.2 - 0.6 * (len(starts) - 1), 0 * starts[:, 0]]
    return bvcnav.Scenario(
        name="curves_crowd",
        starts=starts,
        goals=goals,
        dt=sc.dt,
        safety_radius=sc.safety_radius,
        max_speed=sc.max_speed,
        goal_tolerance=sc.goal_tolerance,
        obstacles=sc.obstacles,
    )


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    k=st.integers(1, 3),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 60),
    controller=st.sampled_from(["geometric", "mpc"]),
)
def test_robots_released_from_the_hold_stay_in_their_cells(k, seed, warmup, controller):
    """Robots admitted to the curves channel from below its first wall walk on round it (route_hold
    moves their target only): every step stays in the cell it started in, pairs >= 2 r_s."""
    rng = np.random.default_rng(seed)
    starts = np.column_stack([rng.uniform(-1.0, 3.5, k), rng.uniform(-5.0, -3.0, k)])
    assume(min_pair(starts) >= 1.0 + 1e-3)
    sim = bvcnav.Simulator(_curves_crowd(starts), controller)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, 3, 0.5, label=controller)


def test_router_takes_the_door_a_narrower_clearance_opens_instead_of_the_way_round_the_walls():
    sc = scenarios.steerbench_doorway_twoway()
    through = Router(sc)
    old = Router(sc, detour_slack_rs=np.inf)  # the largest clearance that routes everybody
    for router in (through, old):
        assert all(np.all(np.isfinite(r)) for r in router.routes)

    def length(s, r) -> float:
        return float(np.linalg.norm(np.diff(np.vstack([s[None], r]), axis=0), axis=1).sum())

    lengths = [[length(s, r) for s, r in zip(sc.starts, x.routes)] for x in (through, old)]
    assert max(lengths[0]) < 41.0 < 60.0 < min(lengths[1])  # 40 m through the door, 67 m round the walls
    assert through.clearance_used < old.clearance_used
    for r in through.routes:  # every waypoint is in the corridor, none beyond the walls' ends
        assert np.all(np.abs(r[:-1, 0]) < 20.0) and np.all((r[:-1, 1] > -1) & (r[:-1, 1] < 3.1))


def test_open_passages_drops_the_false_gate_through_the_door_post():
    from bvcnav.navigation.passage_gates import open_passages
    from bvcnav.navigation.passages import find_all_passages
    from bvcnav.workspace import workspace_of

    ws = workspace_of(scenarios.steerbench_doorway_twoway())
    found = find_all_passages(ws, 4 * 0.5)
    kept = open_passages(found, ws)
    assert len(found) == 2 and len(kept) == 1  # the wall below and the post above made a second "door"
    np.testing.assert_allclose([kept[0].a, kept[0].b], [[0.0, -0.1], [0.0, 1.1]])  # the real door


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    k=st.integers(1, 2),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 120),
    controller=st.sampled_from(["geometric", "ilqr"]),
)
def test_door_routes_through_the_narrow_roadmap_keep_every_robot_in_its_cell(k, seed, warmup, controller):
    """Robots on both sides of the doorway take the door (routes on a narrower roadmap, one gate):
    every step stays in the cell it started in, pairs >= 2 r_s."""
    base = scenarios.steerbench_doorway_twoway()
    rng = np.random.default_rng(seed)
    x = rng.uniform(2.0, 8.0, 2 * k) * np.repeat([1.0, -1.0], k)
    starts = np.column_stack([x, rng.uniform(-0.4, 2.5, 2 * k)])
    assume(min_pair(starts) >= 1.0 + 1e-3)
    goals = np.column_stack([-np.sign(x) * (25.0 + 1.2 * np.arange(2 * k)), np.full(2 * k, 1.0)])
    sc = bvcnav.Scenario(
        name="door_crowd",
        starts=starts,
        goals=goals,
        dt=base.dt,
        safety_radius=base.safety_radius,
        max_speed=base.max_speed,
        goal_tolerance=base.goal_tolerance,
        obstacles=base.obstacles,
    )
    sim = bvcnav.Simulator(sc, controller)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, 3, 0.5, label=controller)


def test_mirror_image_congestion_detours_round_the_walls_are_bounded_and_the_pairs_pass_in_the_corridor():
    """doubleSqueeze: the congestion-aware assignment sends the two right-hand agents round the
    ends of the 40 m walls (52 m for 25 m); they tie as the slowest, so only the router's
    ``detour_ratio`` bound brings them back into the corridor, where the pairs squeeze past."""
    sc = scenarios.steerbench_double_squeeze()
    assert all(np.all(np.abs(r[:, 1]) < 1.25) for r in Router(sc, congestion=8.0).routes)
    assert any(np.any(np.abs(r[:, 1]) > 3) for r in Router(sc, congestion=8.0, detour_ratio=np.inf).routes)
    m = simulate(sc).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["makespan_s"] <= 1.2 * 25.0 / sc.max_speed  # the pairs pass each other in the corridor


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"detour_ratio": 0.5}, "detour_ratio: expected a number >= 1, got 0.5"),
        ({"detour_ratio": float("nan")}, "detour_ratio: expected a finite number, got nan"),
        ({"detour_slack_rs": -1.0}, "detour_slack_rs: expected a number >= 0, got -1.0"),
    ],
)
def test_router_refuses_bad_detour_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Router(scenarios.steerbench_doorway_twoway(), **kwargs)
