"""The stepping Simulator: same run as simulate, measured positions, fleet changes, safety."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Simulator, scenarios, simulate
from bvcnav.cells import closest_points
from bvcnav.metrics import COLLISION_TOL
from bvcnav.world import World

RS = 0.2


def _min_pair_distance(p: np.ndarray) -> float:
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    d[np.diag_indices(len(p))] = np.inf
    return float(d.min())


@pytest.mark.parametrize(
    ("scenario", "controller"),
    [
        (scenarios.intersection(), "geometric"),
        (scenarios.random(20, seed=3), "mpc"),
        (scenarios.cross(), "geometric"),
        (scenarios.obstacles(n=12, seed=1), "orca+shield"),
    ],
    ids=["intersection", "random-mpc", "cross-regions", "obstacles-shield"],
)
def test_simulate_equals_a_simulator_loop_step_by_step(scenario, controller):
    ref = simulate(scenario, controller, max_steps=60, record_cells=True)
    sim = Simulator(scenario, controller, record_cells=True)
    for t in range(ref.steps):
        assert not sim.done
        np.testing.assert_array_equal(sim.positions, ref.positions[t])
        np.testing.assert_array_equal(sim.cells.vertices, ref.cells[t].vertices)  # the cells the run used
        sim.step()
    got = sim.result()
    np.testing.assert_array_equal(got.positions, ref.positions)
    np.testing.assert_array_equal(got.status, ref.status)
    skip = {"mean_step_ms"}
    assert {k: v for k, v in got.metrics.items() if k not in skip} == {
        k: v for k, v in ref.metrics.items() if k not in skip
    }
    assert got.metrics["collisions"] == 0


def test_world_cells_equal_the_recorded_cells_on_regions_and_obstacles():
    sc = scenarios.obstacles(n=12, seed=2)
    sim = Simulator(sc, record_cells=True)
    world = World(sc)
    assert world.kind == "regions"
    for _ in range(25):
        targets, region = sim.targets, sim._nav.router.region.copy()
        cells = sim.cells
        again = world.cells(sim.positions, targets, region=region)
        np.testing.assert_array_equal(again.vertices, cells.vertices)
        np.testing.assert_array_equal(again.offsets, cells.offsets)
        sim.step()


def test_step_from_measured_positions_moves_from_them():
    sc = scenarios.random(10, seed=4)
    sim = Simulator(sc)
    sim.step()
    rng = np.random.default_rng(0)
    measured = np.array(sim.positions) + rng.uniform(-0.01, 0.01, (sc.n_robots, 2))
    measured_ro = measured.copy()
    measured_ro.setflags(write=False)  # any array a user passes, untouched
    nxt = np.array(sim.step(measured_ro))
    np.testing.assert_array_equal(measured_ro, measured)
    # the step was taken from the measured positions: each robot moved at most v dt from them
    assert np.all(np.linalg.norm(nxt - measured, axis=1) <= sc.max_speed * sc.dt + 1e-12)
    np.testing.assert_array_equal(sim.result().positions[1], measured)  # the trajectory records them
    with pytest.raises(ValueError, match="positions"):
        sim.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="positions"):
        sim.step(np.full((sc.n_robots, 2), np.nan))


def test_set_goals_redirects_and_reaches_the_new_goals():
    sc = scenarios.random(8, seed=5)
    sim = Simulator(sc)
    for _ in range(5):
        sim.step()
    new = np.array(sc.starts)  # everyone goes back
    sim.set_goals(new)
    sim.run(400)
    assert sim.done
    np.testing.assert_allclose(sim.positions, new, atol=sc.goal_tolerance)
    with pytest.raises(ValueError, match="goal"):
        sim.set_goals(new[1:2], robots=[0])  # robot 1's goal: closer than 2 r_s, named
    with pytest.raises(ValueError, match="goals"):
        sim.set_goals(np.zeros((3, 2)), robots=[0])
    assert sim.result().metrics["collisions"] == 0


def test_added_and_removed_robots_appear_in_the_result_with_nan_padding():
    sc = bvcnav.Scenario(
        name="three", starts=[[-2.0, 0.0], [2.0, 0.0], [0.0, 2.0]], goals=[[2.0, 0.0], [-2.0, 0.0], [0.0, -2.0]]
    )
    sim = Simulator(sc)
    for _ in range(3):
        sim.step()
    far = np.array([[30.0, 30.0]])
    (new_id,) = sim.add_robots(far, far + [2.0, 0.0])
    assert new_id == sc.n_robots and sim.n_robots == sc.n_robots + 1
    sim.step()
    sim.remove_robots([0])
    assert list(sim.ids) == [1, 2, new_id]
    with pytest.raises(ValueError, match="start"):
        sim.add_robots(sim.positions[:1] + 0.1, far + 5.0)  # overlaps robot 1: named, nothing changed
    assert sim.n_robots == 3
    res = sim.run(300)
    assert res.positions.shape[1] == sc.n_robots + 1
    assert np.isnan(res.positions[:3, new_id]).all()  # joined at step 3
    np.testing.assert_array_equal(res.positions[3, new_id], far[0])
    assert np.isnan(res.positions[-1, 0]).all()  # left at step 4
    assert res.status[new_id] == "reached"
    assert res.metrics["collisions"] == 0 and res.metrics["n_robots"] == sc.n_robots + 1
    with pytest.raises(ValueError, match="robots"):
        sim.remove_robots([17])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    events=st.lists(st.sampled_from(["add", "remove", "goals", "measured", "step"]), min_size=3, max_size=12),
    controller=st.sampled_from(["geometric", "mpc", "orca+shield"]),
)
def test_fleet_changes_keep_every_robot_in_its_cell_and_apart(seed, events, controller):
    rng = np.random.default_rng(seed)
    base = scenarios.random(8, seed=seed % 97)
    open_plane = bvcnav.Scenario(name="fleet", starts=base.starts, goals=base.goals)
    sim = Simulator(open_plane, controller)
    box = 3.0
    for ev in events:
        p = np.array(sim.positions)
        if ev == "add":
            cand = rng.uniform(-box, box, (1, 2))
            if np.linalg.norm(p - cand, axis=1).min() >= 2 * RS + 0.05:
                goal = rng.uniform(-box, box, (1, 2))
                if np.linalg.norm(np.asarray(sim.goals) - goal, axis=1).min() >= 2 * RS + 0.05:
                    sim.add_robots(cand, goal)
        elif ev == "remove" and sim.n_robots > 2:
            sim.remove_robots([int(rng.integers(sim.n_robots))])
        elif ev == "goals":
            i = int(rng.integers(sim.n_robots))
            g = rng.uniform(-box, box, (1, 2))
            others = np.delete(np.asarray(sim.goals), i, axis=0)
            if np.linalg.norm(others - g, axis=1).min() >= 2 * RS + 0.05:
                sim.set_goals(g, robots=[i])
        cells = sim.cells
        before = np.array(sim.positions)
        nxt = np.array(sim.step(before if ev == "measured" else None))
        # every robot ends in the cell of the configuration it stepped from ...
        _, inside = closest_points(cells, nxt)
        q, _ = closest_points(cells, nxt)
        assert np.all(inside | (np.linalg.norm(q - nxt, axis=1) <= 1e-9))
        # ... so the fleet stays >= 2 r_s apart
        assert _min_pair_distance(nxt) >= 2 * RS - COLLISION_TOL
    assert sim.result().metrics["collisions"] == 0


def test_simulator_is_exported_and_validates_its_arguments():
    assert bvcnav.Simulator is Simulator
    with pytest.raises(ValueError, match="scenario"):
        Simulator("circle")
    with pytest.raises(ValueError, match="neighbours"):
        Simulator(scenarios.intersection(), neighbours="nope")
    with pytest.raises(ValueError, match="max_steps"):
        Simulator(scenarios.intersection()).run(-1)


@pytest.mark.parametrize("scenario", [scenarios.obstacles(n=16, seed=3), scenarios.cross()], ids=["obstacles", "cross"])
def test_pictures_show_the_cells_the_run_used_on_regions_and_obstacles(tmp_path, scenario):
    from bvcnav import viz
    from bvcnav.io import load_result, save_result

    sc = scenario
    recorded = simulate(sc, max_steps=40, record_cells=True)
    plain = simulate(sc, max_steps=40)  # the same run, cells not kept
    save_result(plain, tmp_path)
    loaded = load_result(tmp_path)
    assert loaded.regions is not None
    for step in range(0, recorded.steps + 1, 7):
        want = recorded.cells[step]
        for res in (plain, loaded):
            got = viz.cells_at(res, step)
            np.testing.assert_array_equal(got.offsets, want.offsets)
            np.testing.assert_allclose(got.vertices, want.vertices, rtol=0, atol=1e-12)
