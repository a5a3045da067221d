"""The passage rule's public staging state, and the router hold built from it."""

import numpy as np

import bvcnav
from bvcnav import scenarios
from bvcnav.navigation.passage_gates import route_hold


def test_staging_in_sight_is_what_route_hold_keeps():
    """The curves agent is admitted below the first wall: staging, its staging point out of sight."""
    sim = bvcnav.Simulator(scenarios.steerbench_curves())
    rule = sim._nav.passages
    sim.step()
    assert rule.staging[0] and not rule.staging_in_sight[0]
    assert not (rule.staging_in_sight & ~rule.staging).any()
    expected = rule.holding & ~(rule.staging & ~rule.staging_in_sight)
    np.testing.assert_array_equal(route_hold(rule), expected)
    pts = rule.staging_points([0])
    assert pts.shape == (1, 2) and np.isfinite(pts).all()
    # the agent keeps moving towards its goal along the route meanwhile
    router = sim._nav.router
    left = router.remaining(sim.positions)[0]
    for _ in range(20):
        sim.step()
    assert router.remaining(sim.positions)[0] < left - 10 * sim.scenario.max_speed * sim.scenario.dt
