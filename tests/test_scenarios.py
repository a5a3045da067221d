"""Scenario validation and the TOML loader."""

import numpy as np
import pytest

from bvcnav import ScenarioError, load_scenario, scenarios

GOOD = """
name = "head_on"
dt = 0.2
safety_radius = 0.2
max_speed = 1.0
goal_tolerance = 0.05
max_steps = 2000
[workspace]
polygon = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]]
[center]
position = [0.0, 0.0]
radius = 1.0
[[robots]]
start = [-5.0, 0.0]
goal = [5.0, 0.0]
[[robots]]
start = [5.0, 0.0]
goal = [-5.0, 0.0]
"""


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_good_file_loads_with_fields(tmp_path):
    sc = load_scenario(write(tmp_path, GOOD))
    assert sc.name == "head_on" and sc.n_robots == 2
    assert sc.starts.shape == (2, 2) and sc.goals[1].tolist() == [-5.0, 0.0]
    assert sc.center.radius == 1.0 and sc.workspace.shape == (4, 2)
    with pytest.raises(ValueError):
        sc.starts[0, 0] = 1.0  # immutable


@pytest.mark.parametrize(
    "old,new,message",
    [
        ("start = [-5.0, 0.0]", "start = [-5.0, 0.0, 1.0]", r"robots\[0\]\.start: expected 2 numbers, got 3"),
        ("goal = [-5.0, 0.0]", 'goal = [-5.0, "x"]', r"robots\[1\]\.goal: expected a number"),
        ('name = "head_on"', 'name = "head_on"\ncolour = "red"', r"colour: unknown key"),
        ('name = "head_on"\n', "", r"name: missing required key"),
        ("dt = 0.2", "dt = nan", r"dt: expected a finite number"),
        ("safety_radius = 0.2", "safety_radius = -0.2", r"safety_radius: expected a number >= 0"),
        ("max_steps = 2000", "max_steps = 1.5", r"max_steps: expected an integer"),
        (
            "start = [5.0, 0.0]",
            "start = [-5.0, 0.3]",
            r"robots\[0\]\.start and robots\[1\]\.start are 0\.3 m apart, need",
        ),
        ("goal = [-5.0, 0.0]", "goal = [5.0, 0.1]", r"robots\[0\]\.goal and robots\[1\]\.goal are 0\.1 m apart"),
        ("goal = [5.0, 0.0]", "goal = [50.0, 0.0]", r"robots\[0\]\.goal: .* outside the workspace"),
        ("start = [-5.0, 0.0]", "start = [-5.0, 0.0]\nspeed = 1", r"robots\[0\]\.speed: unknown key"),
        ("[-10.0, 10.0]]", "[-10.0, 10.0], [10.0, 10.0]]", r"workspace\.polygon: polygon is not simple"),
        (
            "[-10.0, 10.0]]",
            "[0.0, 0.0], [-10.0, 10.0]]",
            r"center: not supported with workspace\.regions, obstacles or a non-convex workspace\.polygon",
        ),
        ("radius = 1.0", "radius = 0", r"center\.radius: expected a number > 0"),
        ("position = [0.0, 0.0]", "position = [0.0, 30.0]", r"center\.position: .* outside the workspace"),
    ],
)
def test_bad_files_name_the_field(tmp_path, old, new, message):
    assert old in GOOD
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, GOOD.replace(old, new, 1)))


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match="invalid TOML"):
        load_scenario(write(tmp_path, "name = [\n"))


def test_builtins_are_collision_free_and_seeded():
    for sc in (scenarios.intersection(), scenarios.circle(), scenarios.random(200, seed=4)):
        d = np.linalg.norm(sc.starts[:, None] - sc.starts[None], axis=2) + np.eye(sc.n_robots) * 1e9
        assert d.min() >= 2 * sc.safety_radius
    a, b = scenarios.random(40, seed=9), scenarios.random(40, seed=9)
    assert np.array_equal(a.starts, b.starts) and np.array_equal(a.goals, b.goals)
    assert not np.array_equal(a.starts, scenarios.random(40, seed=10).starts)
    c = scenarios.circle(100)
    assert np.allclose(np.linalg.norm(c.goals, axis=1), 20.0)
    assert np.abs(np.linalg.norm(c.starts, axis=1) - 20.0).max() <= 0.1 + 1e-12
    with pytest.raises(ScenarioError, match="radius"):
        scenarios.circle(1000, radius=20.0)
