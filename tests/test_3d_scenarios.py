"""3D scenarios, simulation and CLI: safety and progress properties; 2D results unchanged."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from bvcnav import ScenarioError, load_scenario, scenarios, simulate
from bvcnav.cli import main
from bvcnav.space3d import Scenario3D, Simulator3D, builtin, scenario3d_from_dict, simulate_3d
from bvcnav.space3d.cells import scale_z

BOX_DOC = """
name = "two_layers_file"
downwash = 2.0
[workspace]
box = [[-4.0, -4.0, 0.0], [4.0, 4.0, 4.0]]
[center]
position = [0.0, 0.0, 2.0]
radius = 1.0
[[robots]]
start = [-3.0, 0.0, 1.0]
goal = [3.0, 0.0, 3.0]
[[robots]]
start = [3.0, 0.0, 3.0]
goal = [-3.0, 0.0, 1.0]
"""


def _write(tmp_path, text: str, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def _min_scaled_distance(positions: np.ndarray, c: float) -> float:
    q = scale_z(positions, c)
    d = np.linalg.norm(q[:, :, None] - q[:, None], axis=3)
    idx = np.arange(q.shape[1])
    d[:, idx, idx] = np.inf
    return float(d.min())


def test_3d_document_loads_as_scenario3d_and_runs_safely(tmp_path):
    sc = load_scenario(_write(tmp_path, BOX_DOC))
    assert isinstance(sc, Scenario3D)
    assert sc.downwash == 2.0 and sc.center is not None and sc.box is not None
    r = simulate_3d(sc)
    assert r.metrics["success"] and r.metrics["collisions"] == 0 and r.metrics["workspace_violations"] == 0
    assert _min_scaled_distance(r.positions, 2.0) >= 0.4


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (("robots", 1, "goal", [3.0, 0.0]), r"^robots\[1\]\.goal: expected 3 numbers like robots\[0\]\.start"),
        (("robots", 0, "start", [0.0, 0.0, 1.0]), r"^robots\[1\]\.start: .* from robots\[0\]\.start"),
        (("workspace", None, "box", [[0.0, 0.0, 0.0], [1.0, 1.0]]), r"^workspace\.box\[1\]: expected 3 numbers"),
        (("workspace", None, "box", [[0.0, 0.0, 5.0], [1.0, 1.0, 1.0]]), r"^workspace\.box: expected min < max"),
        (("center", None, "position", [9.0, 0.0, 2.0]), r"^center\.position: .* outside the workspace"),
        (("", None, "downwash", 0.0), r"^downwash: expected a number > 0"),
        (("", None, "ceiling", 3.0), r"^ceiling: unknown key"),
    ],
)
def test_3d_document_errors_name_the_field(change, match):
    import tomllib

    doc = tomllib.loads(BOX_DOC)
    table, row, key, value = change
    if table == "robots":
        doc["robots"][row][key] = value
        if key == "start" and row == 0:  # put robot 0 right next to robot 1's start
            doc["robots"][1]["start"] = [0.0, 0.0, 1.5]  # 0.25 m scaled by downwash 2: too close
    elif table:
        doc[table][key] = value
    else:
        doc[key] = value
    with pytest.raises(ScenarioError, match=match):
        scenario3d_from_dict(doc)


def test_mixed_lengths_name_the_odd_field(tmp_path):
    """Mostly 3D with one 2-number position: the 3D loader names it (a mostly 2D document keeps the 2D message)."""
    text = BOX_DOC.replace("start = [-3.0, 0.0, 1.0]", "start = [-3.0, 0.0]")
    with pytest.raises(ScenarioError, match=r"^robots\[0\]\.start: expected 3 numbers like robots\[0\]\.goal .*got 2"):
        load_scenario(_write(tmp_path, text))
    mostly_2d = (
        BOX_DOC.replace(", 1.0]", "]").replace(", 3.0]", "]").replace("start = [-3.0, 0.0]", "start = [-3.0, 0.0, 1.0]")
    )
    with pytest.raises(ScenarioError, match=r"^downwash: unknown key"):
        load_scenario(_write(tmp_path, mostly_2d))


def test_downwash_separation_is_checked_in_the_scaled_metric():
    # 0.6 m apart vertically: fine for spheres (0.4 m), too close for c = 2 (0.8 m)
    starts = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.6]]
    goals = [[3.0, 0.0, 1.0], [3.0, 0.0, 1.6]]
    Scenario3D("ok", starts, goals)
    with pytest.raises(ScenarioError, match=r"^robots\[1\]\.start: 0\.3 m .*downwash 2"):
        Scenario3D("tall", starts, goals, downwash=2.0)


def test_2d_results_unchanged():
    """The 2D path is untouched by the 3D modules: the same 2D runs before and after a 3D run."""
    before = [simulate(scenarios.intersection()), simulate(scenarios.random(20, seed=3))]
    simulate_3d(builtin.sphere(n=12))
    after = [simulate(scenarios.intersection()), simulate(scenarios.random(20, seed=3))]
    for a, b in zip(before, after):
        assert a.positions.shape[2] == 2
        np.testing.assert_array_equal(a.positions, b.positions)
        assert a.metrics["success"] and a.metrics["collisions"] == 0


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
@pytest.mark.parametrize(
    "make",
    [lambda: builtin.layers(per_layer=3), lambda: builtin.sphere(n=30), lambda: builtin.formation(side=2)],
    ids=["layers", "sphere", "formation"],
)
def test_builtins_reach_their_goals_without_collisions(make, controller):
    sc = make()
    r = simulate_3d(sc, controller, max_steps=800)
    m = r.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["workspace_violations"] == 0
    assert _min_scaled_distance(r.positions, sc.downwash) >= 2 * sc.safety_radius
    steps = np.linalg.norm(np.diff(r.positions, axis=0), axis=2)
    assert steps.max() <= sc.max_speed * sc.dt * (1 + 1e-12)
    assert r.positions.shape == (m["steps"] + 1, sc.n_robots, 3)


@pytest.mark.parametrize("axis", [0, 2], ids=["horizontal", "vertical"])
def test_head_on_pair_on_one_line_resolves(axis):
    """Two robots exactly head-on (the symmetric deadlock): the right-hand rule about the vertical frees them,
    also for a vertical head-on pair, whose heading has no right in the ground plane."""
    a = np.zeros(3)
    a[axis] = 3.0
    sc = Scenario3D("head_on", [-a, a], [a, -a])
    r = simulate_3d(sc, max_steps=600)
    assert r.metrics["success"] and r.metrics["collisions"] == 0
    assert r.metrics["robots_ever_stuck"] >= 1  # it was a real deadlock


def test_simulator_steps_from_measured_positions_and_new_goals():
    sc = builtin.layers(per_layer=2)
    sim = Simulator3D(sc)
    for _ in range(5):
        sim.step(np.array(sim.positions) + 1e-4)  # measured: slightly off the simulated ones
    assert sim.step_count == 5
    goals = np.array(sc.goals)
    goals[[0, 1]] = goals[[1, 0]]
    sim.set_goals(goals[[0, 1]], robots=[0, 1])
    r = sim.run(800)
    assert r.metrics["success"] and r.metrics["collisions"] == 0
    assert np.allclose(r.positions[-1, :2], goals[:2], atol=sc.goal_tolerance)


def test_simulator_rejects_bad_arguments():
    sc = builtin.layers(per_layer=2)
    with pytest.raises(ValueError, match="^controller: expected one of geometric, mpc"):
        Simulator3D(sc, "orca")
    with pytest.raises(ValueError, match="^horizon"):
        Simulator3D(sc, "mpc", horizon=0)
    with pytest.raises(ValueError, match=r"^positions: expected an array of shape \(8, 3\)"):
        Simulator3D(sc).step(np.zeros((8, 2)))


def test_cli_runs_a_3d_builtin_and_renders(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "run"
    assert main(["run", "layers", "--n", "8", "--out", str(out), "--no-gif", "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "final.png",
        "metrics.json",
        "projections.png",
        "snapshots.png",
        "trajectory.csv",
        "trajectory.npz",
    ]
    with np.load(out / "trajectory.npz") as z:
        p = z["positions"]
        assert p.shape[1:] == (8, 3) and int(z["dimension"]) == 3
    assert _min_scaled_distance(p, 2.0) >= 0.4
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert header == "step,t,robot,x,y,z"
    (out / "snapshots.png").unlink()
    assert main(["render", str(out), "--no-gif", "--quiet"]) == 0
    assert (out / "snapshots.png").exists()


def test_cli_3d_file_errors_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    bad = _write(tmp_path, BOX_DOC.replace("goal = [3.0, 0.0, 3.0]", "goal = [3.0, 0.0]"))
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("bvcnav: error: robots[0].goal: expected 3 numbers") and err.count("\n") == 1
    assert main(["run", "sphere", "--controller", "orca"]) == 2
    assert main(["run", "sphere", "--option", "horizon=3"]) == 2
    assert not (tmp_path / "out").exists()


def test_touching_crowd_stays_apart_over_many_steps():
    """Rounding never erodes the separation: a dense crowd pushed together for 1,500 steps (downwash 2)."""
    g = np.arange(3) * 0.75  # exactly representable far from the origin
    starts = np.stack(np.meshgrid(g, g, g * 2.0), -1).reshape(-1, 3) + np.array([1e6, -2e5, 30.0])
    goals = starts[::-1].copy()  # everyone through the middle: they end up pressed together
    sc = Scenario3D("crowd", starts, goals, safety_radius=0.25, downwash=2.0, max_steps=1500)
    sim = Simulator3D(sc, deadlock={"right_hand": False})  # keep them pressed against each other
    worst = np.inf
    for _ in range(1500):
        p = sim.step()
        worst = min(worst, _min_scaled_distance(np.asarray(p)[None], 2.0))
    assert 0.5 <= worst <= 0.5 + 1e-6  # touching, never closer
    m = sim.result().metrics
    assert m["collisions"] == 0 and m["path_length_total"] > 5.0  # they did press against each other


def test_rvo2_sphere_port_keeps_the_examples_agents_apart_and_steps_safely():
    sc = builtin.rvo2_sphere()
    assert sc.n_robots == 809  # 812 agents of Sphere.cc; the later agent of each of its 3 overlapping pairs left out
    assert np.abs(np.linalg.norm(sc.starts, axis=1) - 100.0).max() < 1e-3  # on the example's 100 m sphere
    np.testing.assert_array_equal(sc.goals, -sc.starts)  # antipodes
    assert (sc.dt, sc.safety_radius, sc.goal_tolerance) == (0.125, 1.5, 3.0)
    assert _min_scaled_distance(sc.starts[None], 1.0) >= 2 * sc.safety_radius
    sim = Simulator3D(sc)
    before = sim.positions.copy()
    for _ in range(15):
        sim.step()
    steps = np.linalg.norm(sim.positions - before, axis=1)
    assert 0.9 * 15 * sc.max_speed * sc.dt < steps.min()  # far apart at the start: every agent flies at full speed
    assert steps.max() <= 15 * sc.max_speed * sc.dt * (1 + 1e-12)
    assert _min_scaled_distance(sim.positions[None], 1.0) >= 2 * sc.safety_radius
