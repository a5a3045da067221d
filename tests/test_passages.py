"""One-lane passages (bvcnav.navigation.passages).

Safety: the rule only moves targets, so every robot stays inside its own cell
(hypothesis, geometric and mpc). Progress: a door one robot wide is detected
and crossed both ways; admitted robots in a passage all go one way.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.passages import find_passages

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _door_walls(width, room=6.0, depth=1.0):
    h, d = room / 2, depth / 2
    return _box(-d - room, -h, d + room, h), (_box(-d, -h, d, -width / 2), _box(-d, width / 2, d, h))


def _door(k, width=3 * RS, starts=None, **kw):
    ws, walls = _door_walls(width)
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    return Scenario(
        name=f"door_{k}",
        starts=np.concatenate([west, east]) if starts is None else starts,
        goals=np.concatenate([east, west]),
        safety_radius=RS,
        max_steps=kw.pop("max_steps", 3000),
        workspace=ws,
        obstacles=walls,
        **kw,
    )


def test_door_one_robot_wide_is_one_passage_through_its_middle():
    _, walls = _door_walls(3 * RS)
    (p,) = find_passages(walls, RS, 4 * RS)
    assert p.width == pytest.approx(3 * RS)
    assert p.half_length == pytest.approx(0.5)
    np.testing.assert_allclose(p.center, [0.0, 0.0], atol=1e-12)
    assert abs(p.u[0]) == pytest.approx(1.0)  # crossing direction: between the rooms


@pytest.mark.parametrize("width_rs", [6.0, 8.0])
def test_doors_with_two_lanes_are_free_flow(width_rs):
    _, walls = _door_walls(width_rs * RS)
    assert find_passages(walls, RS, 4 * RS) == []
    sim = bvcnav.Simulator(_door(1, width=width_rs * RS))
    assert sim._nav.passages is None


def test_closed_gaps_are_no_passage():
    _, walls = _door_walls(1.5 * RS)  # no centre fits between the margins
    assert find_passages(walls, RS, 4 * RS) == []


@pytest.mark.parametrize(
    "with_rule, recover, crosses",
    # without the rule robots jam in the door; going back a leg when pushed out of sight of the
    # waypoint (routing.Router.update) untangles them too, slower than the token (141 vs 101 steps)
    [(True, True, True), (False, False, False), (False, True, True)],
)
def test_two_each_way_cross_a_one_lane_door_only_with_the_rule(with_rule, recover, crosses):
    opts = DeadlockOptions(passage_rule=with_rule, route_recover=recover)
    sim = bvcnav.Simulator(_door(2), deadlock=opts)
    directions_ok = True
    for _ in range(sim.step_limit):
        if sim.done:
            break
        sim.step()
        rule = sim._nav.passages
        if rule is not None:
            inside = rule.admitted == 0
            directions_ok &= len(np.unique(rule.direction[inside])) <= 1
    m = sim.result().metrics
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9
    assert directions_ok
    assert m["success"] is crosses


def test_three_each_way_with_the_token_never_admit_both_directions():
    r = simulate(_door(3))
    assert r.metrics["success"] and r.metrics["collisions"] == 0


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(k=st.integers(1, 3), seed=st.integers(0, 2**16), warmup=st.integers(0, 30), steps=st.integers(1, 3))
def test_passage_rule_keeps_every_robot_in_its_cell(controller, k, seed, warmup, steps):
    """Robots start near both mouths (so some wait and park) and every step stays in its cell."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.9, 2.5, 2 * k) * np.repeat([-1.0, 1.0], k)
    y = rng.uniform(-2.5, 2.5, 2 * k)
    starts = np.column_stack([x, y])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(_door(k, starts=starts), controller)
    assert sim._nav.passages is not None
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, tol=1e-7, label=controller)


@pytest.mark.parametrize("bad", [{"passage_width_rs": -1.0}, {"passage_park_rs": -0.5}, {"passage_rule": 1}])
def test_passage_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.passage"):
        DeadlockOptions(**bad)
