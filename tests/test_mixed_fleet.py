"""Mixed fleets end to end: scenario fields, simulation safety and speeds, fleet changes, files, pictures."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import scenarios, simulate
from bvcnav.cells import compute_cells
from bvcnav.geometry.neighbours import default_backend
from bvcnav.io import load_result, save_trajectory_npz
from bvcnav.metrics import fleet_separation
from bvcnav.scenarios import ScenarioError, scenario_from_dict


def _doc(robots, **top):
    return {"name": "m", **top, "robots": robots}


def test_toml_per_robot_fields_and_defaults():
    sc = scenario_from_dict(
        _doc(
            [
                {"start": [0.0, 0.0], "goal": [4.0, 0.0], "radius": 0.5, "max_speed": 0.5, "weight": 2.0},
                {"start": [0.8, 0.0], "goal": [-4.0, 0.0]},
            ],
            safety_radius=0.25,
            max_speed=1.2,
        )
    )
    assert sc.robot_radii.tolist() == [0.5, 0.25]
    assert sc.robot_speeds.tolist() == [0.5, 1.2]
    assert sc.robot_weights.tolist() == [2.0, 1.0]
    uniform = scenario_from_dict(_doc([{"start": [0.0, 0.0], "goal": [1.0, 0.0]}]))
    assert uniform.radii is None and not uniform.mixed


@pytest.mark.parametrize(
    ("robot", "message"),
    [
        ({"radius": -1.0}, r"robots\[0\]\.radius: expected a number >= 0"),
        ({"max_speed": 0.0}, r"robots\[0\]\.max_speed: expected a number > 0"),
        ({"weight": "heavy"}, r"robots\[0\]\.weight: expected a number, got str"),
        ({"size": 1.0}, r"robots\[0\]\.size: unknown key \(allowed: goal, heading, loop, max_speed, radius, start, w"),
        ({"radius": 0.6}, r"robots\[0\]\.start and robots\[1\]\.start are 0\.8 m apart, need >= 0\.8"),
    ],
)
def test_toml_per_robot_errors_name_the_field(robot, message):
    robots = [{"start": [0.0, 0.0], "goal": [4.0, 0.0], **robot}, {"start": [0.8, 0.0], "goal": [-4.0, 0.0]}]
    if "radius" in robot and robot["radius"] == 0.6:
        robots[1]["radius"] = 0.2000001
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(_doc(robots))


def test_eroded_workspace_refuses_radius_above_erosion():
    box = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]
    doc = _doc(
        [{"start": [0.0, 0.0], "goal": [2.0, 0.0], "radius": 0.5}, {"start": [0.0, 2.0], "goal": [2.0, 2.0]}],
        workspace={"polygon": box, "erode": True},
    )
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.radius: 0\.5 m exceeds safety_radius 0\.2 m"):
        scenario_from_dict(doc)


def test_small_robots_may_be_closer_than_twice_the_default_radius():
    """Separation is checked against r_i + r_j, not 2 safety_radius."""
    sc = scenario_from_dict(
        _doc(
            [
                {"start": [0.0, 0.0], "goal": [3.0, 0.0], "radius": 0.1},
                {"start": [0.25, 0.0], "goal": [-3.0, 0.0], "radius": 0.1},
            ],
            safety_radius=0.3,
        )
    )
    assert sc.n_robots == 2


@pytest.mark.parametrize("make", [scenarios.mixed, scenarios.mixed_circle])
def test_mixed_builtins_arrive_safely_at_their_own_speeds(make):
    sc = make(n=24, seed=1) if make is scenarios.mixed else make(n=24)
    res = simulate(sc)
    m = res.metrics
    assert m["success"] and m["collisions"] == 0
    assert m["min_normalised_distance"] >= 1 - 1e-9
    steps = np.linalg.norm(np.diff(res.positions, axis=0), axis=2)
    assert np.all(steps <= sc.robot_speeds * sc.dt + 1e-9)
    fast, slow = sc.robot_speeds == sc.robot_speeds.max(), sc.robot_speeds == sc.robot_speeds.min()
    assert steps[:, fast].max() > 1.2 * sc.robot_speeds[slow].max() * sc.dt  # fast robots use their speed
    sep = fleet_separation(res.positions[-1], sc.robot_radii)
    assert sep.collisions == 0


def test_weighted_mixed_fleet_stays_safe():
    sc = scenarios.mixed(n=18, seed=2, weights=(1.0, 1.0, 4.0))
    res = simulate(sc, max_steps=400)
    assert res.metrics["collisions"] == 0 and res.metrics["min_normalised_distance"] >= 1 - 1e-9
    assert res.metrics["reached"] >= 12


def test_fleet_separation_matches_brute_force():
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = rng.uniform(0, 6, (70, 2))
        r = rng.choice([0.05, 0.2, 0.5], 70)
        d = np.linalg.norm(p[:, None] - p[None], axis=2)
        s = r[:, None] + r[None]
        iu = np.triu_indices(70, 1)
        sep = fleet_separation(p, r)
        assert sep.min_distance == pytest.approx(d[iu].min(), rel=1e-12)
        assert sep.min_normalised == pytest.approx((d[iu] / s[iu]).min(), rel=1e-12)
        assert sep.collisions == int((d[iu] < s[iu] - 1e-9).sum())
        cells = compute_cells(p, r)
        assert fleet_separation(p, r, 1e-9, cells.neighbour_ptr, cells.neighbour_idx) == sep


def test_simulator_fleet_changes_keep_per_robot_radii():
    sc = scenarios.mixed(n=12, seed=3)
    sim = bvcnav.Simulator(sc)
    sim.run(max_steps=20)
    far = sc.starts.min(axis=0) - 5.0
    ids = sim.add_robots([far], [far + [0.0, 3.0]], radii=[0.9], speeds=[0.4])
    sim.remove_robots([0])
    sim.run(max_steps=400)
    res = sim.result()
    assert res.scenario.radii[ids[0]] == 0.9 and res.scenario.speeds[ids[0]] == 0.4
    assert res.scenario.radii[0] == sc.radii[0]
    assert res.metrics["collisions"] == 0 and res.metrics["min_normalised_distance"] >= 1 - 1e-9
    with pytest.raises(ValueError, match=r"radii: expected 1 values \(one per new robot\), got 2"):
        sim.add_robots([far + [0.0, -4.0]], [far], radii=[0.1, 0.2])


def test_trajectory_npz_round_trips_fleet_arrays(tmp_path):
    sc = scenarios.mixed(n=8, seed=4, weights=(1.0, 2.0, 3.0))
    res = simulate(sc, max_steps=5)
    save_trajectory_npz(res, tmp_path / "trajectory.npz")
    back = load_result(tmp_path)
    for attr in ("radii", "speeds", "weights"):
        assert np.array_equal(getattr(back.scenario, attr), getattr(sc, attr))


def test_pictures_draw_each_robot_disc():
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bvcnav.viz.scene import SceneArtists

    sc = scenarios.mixed(n=9, seed=0)
    res = simulate(sc, max_steps=3)
    fig, ax = plt.subplots()
    art = SceneArtists(ax, res)
    art.update(2)
    assert np.allclose(art.robots._widths, sc.robot_radii)  # matplotlib keeps half widths: the radii
    plt.close(fig)


@pytest.mark.skipif(default_backend() != "triangle", reason="kinetic Delaunay needs the fast extra")
def test_kinetic_neighbours_give_the_same_mixed_cells():
    sc = scenarios.mixed(n=80, seed=6)
    kin = bvcnav.Simulator(sc, neighbours="kinetic")
    for _ in range(30):
        kin.step()
    p = kin.positions
    a = kin.cells
    b = kin.world.cells(p, kin.targets, neighbours="qhull")
    assert np.array_equal(a.counts, b.counts)
    assert np.allclose(a.vertices, b.vertices, atol=1e-9)
    assert fleet_separation(p, sc.robot_radii).collisions == 0


@pytest.mark.parametrize("controller", ["mpc", "ilqr", "orca+shield", "geometric"])
def test_every_controller_keeps_each_robot_at_its_own_speed_and_apart(controller):
    sc = scenarios.mixed(n=12)
    res = simulate(sc, controller, max_steps=40)
    step = np.linalg.norm(np.diff(res.positions, axis=0), axis=2)  # (T, N) m
    tol = 1e-6 if controller.startswith("orca") else 1e-9  # RVO2 computes velocities in single precision
    assert np.all(step <= np.asarray(sc.robot_speeds) * sc.dt + tol)
    assert res.metrics["collisions"] == 0 and res.metrics["min_normalised_distance"] >= 1.0 - 1e-9


def _mixed_configuration(seed: int, n: int):
    rng = np.random.default_rng(seed)
    radii = rng.choice([0.1, 0.2, 0.35, 0.6], n)
    pts = []
    while len(pts) < n:
        c = rng.uniform(-4, 4, 2)
        k = len(pts)
        if all(np.linalg.norm(c - q) >= radii[k] + radii[j] for j, q in enumerate(pts)):
            pts.append(c)
    goals = -np.array(pts)[::-1]
    return np.array(pts), goals, radii, rng.choice([0.5, 1.0, 1.5], n)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 14), controller=st.sampled_from(
    ["geometric", "mpc", "ilqr", "orca+shield", "cbf+shield"]
))  # fmt: skip
def test_one_step_from_any_safe_mixed_configuration_stays_safe_for_every_controller(seed, n, controller):
    starts, goals, radii, speeds = _mixed_configuration(seed, n)
    try:
        sc = bvcnav.Scenario(name="mix", starts=starts, goals=goals, radii=radii, speeds=speeds, safety_radius=0.6)
    except ScenarioError:
        return  # goals too close for these radii: not a scenario
    sim = bvcnav.Simulator(sc, controller)
    for _ in range(3):
        before = np.array(sim.positions)
        after = np.array(sim.step())
        assert np.all(np.linalg.norm(after - before, axis=1) <= speeds * sc.dt + 1e-6)
        d = np.linalg.norm(after[:, None] - after[None], axis=2)
        need = radii[:, None] + radii[None]
        iu = np.triu_indices(n, 1)
        assert np.all(d[iu] >= need[iu] - 1e-9)


def test_mixed_speed_circle_is_not_slowed_by_distance_priority():
    # The right offset's priority by distance to go misranks a fleet of mixed speeds (a slow
    # robot with as far to go has longer to go): with it the mixed circle took 784 steps,
    # without it 600 (ORCA 710). Safety: pairs stay >= r_i + r_j apart.
    sc = scenarios.mixed_circle()
    m = simulate(sc, max_steps=700).metrics
    assert m["success"], m["reached"]
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1.0 - 1e-9
