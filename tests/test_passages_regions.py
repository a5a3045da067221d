"""One-lane passages in region-only scenes and roundabouts at route junctions.

Detection: a corridor region one robot wide is one passage along its axis,
a narrow overlap of two rooms is one through its portal, wide ones are none.
Progress: two robots each way cross a region corridor with the token (and
not without it); the + crossing arrives. Safety: the rules only move
targets, so every step of geometric, mpc and orca+shield lands inside the
cell it started in (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.junctions import junction_nodes
from bvcnav.navigation.passages import find_region_passages
from bvcnav.navigation.routing import Router
from bvcnav.scenarios.corridors import cross_regions
from bvcnav.workspace import Workspace

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "orca+shield") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _rooms(width):
    """Two 6 m rooms and a corridor ``width`` wide, 1 m long, reaching 0.5 m into each room."""
    return (_box(-6.5, -3, -0.5, 3), _box(-1.0, -width / 2, 1.0, width / 2), _box(0.5, -3, 6.5, 3))


def _region_door(k, starts=None, **kw):
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    return Scenario(
        name=f"region_door_{k}",
        starts=np.concatenate([west, east]) if starts is None else starts,
        goals=np.concatenate([east, west]),
        safety_radius=RS,
        max_steps=kw.pop("max_steps", 3000),
        regions=_rooms(3 * RS),
        **kw,
    )


def _crossing(**kw):
    arm = 8.0
    slots = np.array([[arm - 0.8, -0.35], [arm - 0.8, 0.35], [arm - 1.5, -0.35], [arm - 1.5, 0.35]])
    starts, goals = [], []
    for a in range(4):
        c, s = np.cos(a * np.pi / 2), np.sin(a * np.pi / 2)
        rot = np.array([[c, -s], [s, c]])
        starts.append(slots @ rot.T)
        goals.append((slots * [-1.0, 1.0]) @ rot.T)
    return Scenario(
        name="crossing",
        starts=np.concatenate(starts),
        goals=np.concatenate(goals),
        safety_radius=RS,
        regions=cross_regions(8 * RS, arm),
        **kw,
    )


# ------------------------------------------------------------------ detection


def test_a_corridor_region_one_robot_wide_is_one_passage_along_its_axis():
    (p,) = find_region_passages(Workspace.build(_rooms(3 * RS), margin=RS), 4 * RS)
    assert p.width == pytest.approx(3 * RS)
    assert p.half_length == pytest.approx(0.5, abs=0.01)  # the stretch between the rooms only
    np.testing.assert_allclose(p.center, [0.0, 0.0], atol=0.01)
    assert abs(p.u[0]) == pytest.approx(1.0)


@pytest.mark.parametrize("width_rs", [6.0, 8.0])
def test_corridor_regions_with_two_lanes_are_no_passage(width_rs):
    assert find_region_passages(Workspace.build(_rooms(width_rs * RS), margin=RS), 4 * RS) == []


def test_a_narrow_overlap_of_two_rooms_is_a_passage_through_its_portal():
    # rooms meeting at a corner: the opening between the union's reflex corners is 0.6 sqrt 2 = 0.85 m
    ws = Workspace.build((_box(-6, -3, 0, 3), _box(-0.6, 2.4, 6, 9)), margin=RS)
    (p,) = find_region_passages(ws, 4 * RS)
    assert p.width == pytest.approx(0.6 * np.sqrt(2), rel=1e-6)
    np.testing.assert_allclose(p.center, [-0.3, 2.7], atol=1e-9)  # the portal: centre of the eroded overlap
    # rooms overlapping along a whole 6 m wall: free flow
    wide = Workspace.build((_box(-6, -3, 0.3, 3), _box(-0.3, -3, 6, 3)), margin=RS)
    assert find_region_passages(wide, 4 * RS) == []


def test_a_narrow_junction_region_is_no_passage():
    # a narrow bar with three neighbours: no single crossing direction
    regs = (_box(-3, -0.3, 3, 0.3), _box(-4, -2, -2.5, 2), _box(2.5, -2, 4, 2), _box(-0.7, -0.3, 0.7, 3))
    ws = Workspace.build(regs, margin=RS)
    ps = find_region_passages(ws, 4 * RS)
    assert all(abs(p.center[1]) > 0.2 for p in ps)  # nothing along the junction bar itself


def test_region_scenes_get_the_passage_rule():
    sim = bvcnav.Simulator(_region_door(1))
    assert sim._nav.passages is not None and len(sim._nav.passages.passages) == 1


# ------------------------------------------------------------------ progress


@pytest.mark.parametrize("with_rule", [True, False])
def test_two_each_way_cross_a_region_corridor_only_with_the_rule(with_rule):
    sim = bvcnav.Simulator(_region_door(2, max_steps=1500), deadlock=DeadlockOptions(passage_rule=with_rule))
    one_way = True
    for _ in range(sim.step_limit):
        if sim.done:
            break
        sim.step()
        rule = sim._nav.passages
        if rule is not None:
            one_way &= len(np.unique(rule.direction[rule.admitted == 0])) <= 1
    m = sim.result().metrics
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9
    assert m["workspace_violations"] == 0
    assert one_way
    assert m["success"] is with_rule


def test_waiting_robots_are_never_handed_to_the_corridor_region():
    """Six each way (the case that gridlocked when a waiter's leg advanced into the corridor)."""
    sc = _region_door(6, max_steps=2000)
    rng = np.random.default_rng(1)
    sc = sc.replace(starts=np.asarray(sc.starts) + rng.uniform(-0.01, 0.01, (12, 2)))
    sim = bvcnav.Simulator(sc)
    corridor = 1
    for _ in range(sim.step_limit):
        if sim.done:
            break
        sim.step()
        rule = sim._nav.passages
        waiting = rule.holding
        assert not (sim._nav.router.region[waiting] == corridor).any()
    assert sim.result().metrics["success"]


def test_the_crossing_arrives():
    m = simulate(_crossing(max_steps=1500)).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0


# ------------------------------------------------------------------ junctions


def test_crossing_routes_circle_the_centre_counter_clockwise():
    sc = _crossing()
    plain = Router(sc)
    assert junction_nodes(plain.routes, sc.starts, plain.roadmap.nodes, 2, 3 * RS).tolist() == [0]
    r = Router(sc, junction=3 * RS)
    ws = r.roadmap.ws
    for i, route in enumerate(r.routes):
        pts = np.vstack([np.asarray(sc.starts)[i][None], route])
        assert len(pts) > 2  # every straight route got its arc
        d = pts[1:] - pts[:-1]
        w = -pts[:-1]  # towards the centre
        cross = d[:, 0] * w[:, 1] - d[:, 1] * w[:, 0]
        assert (cross > 0).all()  # the centre is on the left of every leg
        # every leg lies in its region (both ends inside the convex eroded region)
        for k, g in enumerate(r.leg_regions[i]):
            assert ws.in_regions(pts[k : k + 2])[:, g].all()
        np.testing.assert_allclose(route[-1], np.asarray(sc.goals)[i])


def test_two_way_traffic_is_no_junction():
    sc = _region_door(3)
    r = Router(sc)
    assert len(junction_nodes(r.routes, sc.starts, r.roadmap.nodes, 2, 3 * RS)) == 0


@pytest.mark.parametrize(
    "bad", [{"junction_radius_rs": 0.0}, {"junction_min_routes": 0}, {"junction_roundabout": "yes"}]
)
def test_junction_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.junction"):
        DeadlockOptions(**bad)


# ------------------------------------------------------------------ safety


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    k=st.integers(1, 3),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 30),
    steps=st.integers(1, 3),
    scene=st.sampled_from(["door", "crossing"]),
)
def test_region_rules_keep_every_robot_in_its_cell(controller, k, seed, warmup, steps, scene):
    """Region corridor near both mouths (waiting, parking) and the crossing with its roundabout."""
    rng = np.random.default_rng(seed)
    if scene == "door":
        x = rng.uniform(1.2, 2.8, 2 * k) * np.repeat([-1.0, 1.0], k)
        starts = np.column_stack([x, rng.uniform(-2.5, 2.5, 2 * k)])
        assume(_min_pair(starts) >= 2 * RS + 1e-3)
        sc = _region_door(k, starts=starts)
        opts = DeadlockOptions()
    else:
        sc = _crossing()
        sc = sc.replace(starts=np.asarray(sc.starts) + rng.uniform(-0.05, 0.05, (16, 2)))
        opts = DeadlockOptions(junction_roundabout=True, junction_radius_rs=float(rng.choice([2.0, 3.0])))
    sim = bvcnav.Simulator(sc, controller, deadlock=opts)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)
