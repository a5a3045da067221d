"""Roadmaps built once per workspace and clearance, and routes equal to uncached builds."""

import numpy as np
import pytest

import bvcnav
from bvcnav import scenarios
from bvcnav.navigation import routing
from bvcnav.navigation.routing import Router, build_roadmap
from bvcnav.workspace import workspace_of


@pytest.fixture
def count_builds(monkeypatch):
    """The clearances of the roadmaps built while the test runs."""
    built: list[float] = []
    init = routing.Roadmap.__init__

    def counted(self, ws, clearance):
        init(self, ws, clearance)
        built.append(clearance)

    monkeypatch.setattr(routing.Roadmap, "__init__", counted)
    return built


def _fresh_router(sc, **kw) -> Router:
    routing._PLANS.clear()
    routing._ROADMAPS.clear()
    return Router(sc, **kw)


SCENES = [
    ("steerbench_double_squeeze", scenarios.steerbench_double_squeeze),  # tries three clearances
    ("steerbench_curves", scenarios.steerbench_curves),
    ("obstacle_crowd", lambda: scenarios.obstacles(40, 12, seed=0)),
    ("menge_bottleneck", scenarios.MENGE_BUILTINS["menge_bottleneck"]),
]


@pytest.mark.parametrize("name,make", SCENES, ids=[s[0] for s in SCENES])
def test_a_simulator_builds_no_roadmap_its_scenario_built(name, make, count_builds):
    """The scenario's validation, its unlabelled copy and the navigator's router (other options) share
    one roadmap per clearance, and the routes equal those of roadmaps built without the cache."""
    sc = make()
    assert len(count_builds) == len(set(count_builds))  # each clearance once
    n = len(count_builds)
    sim = bvcnav.Simulator(sc)
    assert len(count_builds) == n  # nothing rebuilt
    cached = sim._nav.router
    routing._PLANS.clear()
    routing._ROADMAPS.clear()
    kw = {k: getattr(cached, k) for k in ("congestion", "detour_bound", "slowest_bound")}
    orig = routing.build_roadmap
    try:
        routing.build_roadmap = lambda ws, c, cache=True: orig(ws, c, cache=False)
        fresh = Router(sim._nav.scenario, workspace=workspace_of(sc), **kw)
    finally:
        routing.build_roadmap = orig
    assert fresh.clearance_used == cached.clearance_used
    assert len(fresh.routes) == len(cached.routes) == sc.n_robots
    for a, b, ra, rb in zip(fresh.routes, cached.routes, fresh.leg_regions, cached.leg_regions):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ra, rb)
    # every route ends at the robot's goal: routing still makes progress possible
    np.testing.assert_allclose([r[-1] for r in cached.routes], sim._nav.scenario.goals)


def _box(x0, y0, x1, y1):
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def test_the_narrowest_roadmap_is_built_once_when_only_it_routes(count_builds):
    """A wall with a door only the narrowest roadmap (clearance / 256) opens, 2 m from a wide door 8 m
    away: the router compares with the narrowest first, then tries every clearance, the last once."""
    rs, gap = 0.1, 0.2 + 0.0022  # the narrow door: 2 r_s and 2.2 mm
    walls = [_box(-5, -0.5, -gap / 2, 0.5), _box(gap / 2, -0.5, 3.5, 0.5), _box(4.5, -0.5, 5, 0.5)]
    sc = bvcnav.Scenario(
        name="two_doors",
        starts=[[-3, -3]],
        goals=[[-3, 3]],
        safety_radius=rs,
        max_speed=1.0,
        dt=0.1,
        workspace=_box(-5, -5, 5, 5),
        obstacles=walls,
        max_steps=100,
    )
    count_builds.clear()
    r = _fresh_router(sc)
    c = max(rs, 0.1)
    assert r.clearance_used == c / 4**4
    assert count_builds == [c, c / 4**4, c / 4, c / 16, c / 64]  # c / 256 not again
    route = np.vstack([sc.starts[:1], r.routes[0]])
    assert np.linalg.norm(np.diff(route, axis=0), axis=1).sum() < 10.0  # through the narrow door (16 m by the wide one)
    np.testing.assert_allclose(r.routes[0][-1], sc.goals[0])


def test_cached_roadmaps_are_read_only_and_shared_by_equal_workspaces():
    sc = scenarios.obstacles(12, 6, seed=1)
    twin = sc.replace(goals=np.asarray(sc.goals)[::-1].copy())  # another Scenario, an equal workspace
    a, b = workspace_of(sc), workspace_of(twin)
    assert a is not b
    rm = build_roadmap(a, 0.2)
    assert build_roadmap(b, 0.2) is rm
    assert build_roadmap(a, 0.2, cache=False) is not rm
    with pytest.raises(ValueError):
        rm.weights[0, 0] = 1.0
