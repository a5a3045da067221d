"""Baseline controllers (straight, apf, cbf, orca) and their shielded versions."""

import numpy as np
import pytest

from bvcnav import Scenario, make_controller, scenarios, simulate
from bvcnav.controllers.baselines import u_goal

BASELINES = ["straight", "apf", "cbf", "orca"]


def head_on(gap: float = 4.0) -> Scenario:
    """Two robots swapping places on a line: the hard symmetric case."""
    return Scenario(
        name="head_on", starts=[[-gap / 2, 0.0], [gap / 2, 0.0]], goals=[[gap / 2, 0.0], [-gap / 2, 0.0]], max_steps=80
    )


def _need(name):
    if name.startswith("orca"):
        pytest.importorskip("pyrvo")


def test_u_goal_caps_speed_and_stops_on_target():
    p = np.array([[0.0, 0.0], [0.0, 0.0]])
    g = np.array([[10.0, 0.0], [0.05, 0.0]])
    u = u_goal(p, g, 1.0, 0.2)
    np.testing.assert_allclose(u, [[1.0, 0.0], [0.25, 0.0]])
    np.testing.assert_allclose(p + u * 0.2, [[0.2, 0.0], [0.05, 0.0]])  # lands on the near target


@pytest.mark.parametrize("name", BASELINES + [b + "+shield" for b in BASELINES])
def test_baselines_progress_on_intersection(name):
    _need(name)
    sc = scenarios.intersection()
    r = simulate(sc, name, max_steps=15)
    assert r.steps == 15
    moved = np.linalg.norm(r.positions[-1] - r.positions[0], axis=1)
    assert np.all(moved > 0.5 * 15 * sc.max_speed * sc.dt)  # all robots make real progress
    speeds = np.linalg.norm(np.diff(r.positions, axis=0), axis=2) / sc.dt
    assert speeds.max() <= sc.max_speed * (1 + 1e-6)
    assert r.metrics["collisions"] == 0


@pytest.mark.parametrize("builtin", sorted(scenarios.BUILTINS))
@pytest.mark.parametrize("name", ["orca", "cbf", "orca+shield", "apf+shield"])
def test_every_builtin_smoke_runs(builtin, name):
    _need(name)
    sc = scenarios.BUILTINS[builtin]()
    r = simulate(sc, name, max_steps=5)
    assert r.steps == 5 and np.isfinite(r.positions).all()
    assert np.linalg.norm(r.positions[-1] - r.positions[0], axis=1).max() > 0  # somebody moved
    if name.endswith("+shield"):  # the shield keeps the BVC guarantee in every workspace model
        assert r.metrics["collisions"] == 0 and r.metrics["workspace_violations"] == 0


def test_straight_head_on_collides():
    r = simulate(head_on(), "straight")
    assert r.metrics["collisions"] > 0
    assert r.metrics["min_distance"] < 0.4


def test_straight_shield_head_on_never_collides():
    r = simulate(head_on(), "straight+shield")
    assert r.metrics["collisions"] == 0
    assert r.metrics["min_distance"] >= 0.4 - 1e-9


@pytest.mark.parametrize("name", ["cbf", "apf"])
def test_avoiding_baselines_keep_head_on_pair_apart(name):
    r = simulate(head_on(), name)
    assert r.metrics["collisions"] == 0


def test_cbf_margin_absorbs_solver_tolerance():
    sc = scenarios.circle(n=32, radius=4 * 32 / 16, perturbation=0.0, center_radius=None, max_steps=150)
    r = simulate(sc, "cbf", margin=1e-6)
    assert r.metrics["collisions"] == 0
    assert r.metrics["min_distance"] >= 0.4


def test_orca_head_on_pair():
    pytest.importorskip("pyrvo")
    r = simulate(head_on(), "orca", max_steps=200)
    assert r.metrics["collisions"] == 0
    assert r.metrics["min_distance"] >= 0.4 - 1e-3  # RVO2 works in single precision
    assert r.metrics["success"]  # ORCA's asymmetric resolution passes a pure head-on pair


def test_orca_deterministic():
    pytest.importorskip("pyrvo")
    sc = scenarios.circle(n=8, radius=3.0, seed=1, max_steps=40)
    a = simulate(sc, "orca").positions
    b = simulate(sc, "orca").positions
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "name,option", [("cbf", {"gamma": -1.0}), ("apf", {"influence": 0}), ("orca", {"max_neighbors": 0})]
)
def test_bad_options_raise(name, option):
    _need(name)
    with pytest.raises(ValueError, match=next(iter(option))):
        simulate(head_on(), name, **option)


def test_unknown_option_lists_valid_ones():
    with pytest.raises(ValueError, match="valid options: gamma, range, margin"):
        make_controller("cbf+shield", horizon=3)


def test_missing_pyrvo_message(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(ImportError, match=r"pip install bvcnav\[orca\]"):
        simulate(head_on(), "orca", max_steps=1)


@pytest.mark.parametrize("name", ["orca", "cbf"])
def test_bare_baselines_run_without_the_bvc_navigation_rules_and_stay_recorded(name):
    """Bare baselines are compared as published: none of the flow, make-way or lane rules steer
    them (the result records the options they ran with), and they still reach their goals."""
    result = simulate(scenarios.intersection(), controller=name)
    used = result.options["deadlock"]
    assert not (used.right_offset or used.via_offset or used.packing or used.passage_rule)
    assert not (used.make_way or used.corridor_lanes)
    assert result.metrics["success"]
    bvc = simulate(scenarios.intersection()).options["deadlock"]
    assert bvc.make_way and bvc.corridor_lanes and bvc.right_offset


def test_orca_sees_the_walls_of_a_workspace_made_of_regions():
    """Two corridors meeting at a right angle: ORCA agents turn the corner inside the free space.

    Without the union's boundary as RVO2 obstacles they cut the corner, centres outside the
    regions (the crossing of the liveness suite: 45 positions outside, discs 1.7 r_s into walls).
    """
    pytest.importorskip("pyrvo")
    shapely = pytest.importorskip("shapely")
    from shapely.geometry import Polygon
    from shapely.ops import unary_union

    rs = 0.2
    regions = (
        np.array([[-4.0, -0.5], [0.5, -0.5], [0.5, 0.5], [-4.0, 0.5]]),  # west arm
        np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 4.0], [-0.5, 4.0]]),  # north arm
    )
    starts = np.array([[-3.5, 0.2], [-3.5, -0.2], [-2.7, 0.0]])
    goals = np.array([[0.2, 3.5], [-0.2, 3.5], [0.0, 2.7]])
    sc = Scenario(name="corner", starts=starts, goals=goals, regions=regions, safety_radius=rs, max_steps=800)
    res = simulate(sc, "orca")
    assert res.metrics["success"]
    free = unary_union([Polygon(r) for r in regions])
    p = res.positions.reshape(-1, 2)
    assert shapely.contains_xy(free, p[:, 0], p[:, 1]).all()
    # discs stay out of the walls (RVO2's obstacle constraint; a hair of rounding allowed)
    clearance = shapely.distance(free.boundary, shapely.points(p))
    assert clearance.min() >= rs * (1 - 1e-3)
