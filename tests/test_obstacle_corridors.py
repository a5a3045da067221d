"""Keep-right lanes in two-lane corridors between obstacles.

Geometry: two rooms joined by a corridor, given as a non-convex workspace
polygon (its pockets are obstacles), have one corridor rectangle at 6 r_s,
none at 5 r_s (one lane: the passage rule's) and none without the corridor;
a robot in front of the mouth whose route goes through takes its lane there,
with oncoming traffic only.
Progress: two groups of 6 swap rooms through the 6 r_s corridor within 180
steps (measured 116; 405 before, with both groups entering the corridor in
either half and jamming head-on). Safety: the rule only moves targets, so
every step of geometric, mpc and ilqr lands inside the cell it started in and
keeps pairs >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario, simulate
from bvcnav.navigation.corridor_lanes import CorridorLanes, obstacle_corridors

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]


def _dumbbell(per_side=6, width_rs=6.0, clen=4.0, room=5.0, **kw):
    """Two rooms ``room`` square joined by a corridor ``clen`` long; the groups swap rooms."""
    w, h = width_rs * RS, room
    poly = [[0, 0], [room, 0], [room, h / 2 - w / 2], [room + clen, h / 2 - w / 2], [room + clen, 0],
            [2 * room + clen, 0], [2 * room + clen, h], [room + clen, h], [room + clen, h / 2 + w / 2],
            [room, h / 2 + w / 2], [room, h], [0, h]]  # fmt: skip
    a = [[0.8 + 0.7 * (i // 4), 1.0 + 1.0 * (i % 4)] for i in range(per_side)]
    b = [[2 * room + clen - 0.8 - 0.7 * (i // 4), 1.0 + 1.0 * (i % 4)] for i in range(per_side)]
    kw.setdefault("max_steps", 400)
    return Scenario(name="dumbbell", starts=a + b, goals=b + a, workspace=poly, erode=True, safety_radius=RS, **kw)


def _found(width_rs):
    sc = _dumbbell(width_rs=width_rs)
    return obstacle_corridors(sc.obstacles, RS, 4 * RS + 2 * RS, 12 * RS, 2.0)


# ------------------------------------------------------------------ geometry


def test_the_corridor_between_the_pockets_is_found_at_two_lanes_only():
    (rect,) = _found(6.0)
    lo, hi = rect.min(axis=0), rect.max(axis=0)
    np.testing.assert_allclose([lo, hi], [[5.0, 1.9], [9.0, 3.1]], atol=1e-9)
    assert not _found(5.0)  # one lane: the passage rule's
    assert not obstacle_corridors([], RS, 6 * RS, 12 * RS, 2.0)


def test_a_robot_before_the_mouth_takes_its_lane_when_its_route_goes_through():
    (rect,) = _found(6.0)
    lanes = CorridorLanes([[[0, 0], [14, 0], [14, 5], [0, 5]]], RS, 5 * RS, 12 * RS, 2.0, 1.0, 4 * RS, extra=[rect])
    # before the west mouth (x = 5): through, back into the room, far from the mouth; one robot oncoming
    p = np.array([[4.6, 2.8], [4.6, 2.8], [2.0, 2.8], [7.0, 2.5]])
    t = np.array([[5.0, 2.8], [5.0, 2.8], [5.0, 2.8], [4.0, 2.5]])  # waypoint: the mouth (the last: west room)
    nxt = np.array([[9.5, 2.5], [3.0, 4.0], [9.5, 2.5], [4.0, 2.5]])
    rows = np.ones(4, dtype=bool)
    out = lanes.targets(p, t, np.zeros(4, dtype=int), rows, nxt=nxt)
    assert out[0, 0] > p[0, 0] and out[0, 1] == pytest.approx(2.5 - 0.3)  # the right (south) lane, ahead
    np.testing.assert_allclose(out[1:3], t[1:3])
    assert out[3, 0] < p[3, 0] and out[3, 1] == pytest.approx(2.5 + 0.3)  # oncoming: its right (north) lane
    # one direction only: the whole width (no lanes)
    alone = lanes.targets(p[:3], t[:3], np.zeros(3, dtype=int), rows[:3], nxt=nxt[:3])
    np.testing.assert_allclose(alone, t[:3])


# ------------------------------------------------------------------ progress


def test_two_groups_swap_rooms_through_a_two_lane_corridor():
    # measured 116 steps (405 before the lanes between obstacles)
    m = simulate(_dumbbell(max_steps=180), "geometric").metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0


# ------------------------------------------------------------------ safety


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), warmup=st.integers(20, 70), steps=st.integers(1, 3))
def test_lanes_between_obstacles_keep_every_robot_in_its_cell(controller, seed, warmup, steps):
    rng = np.random.default_rng(seed)
    sc = _dumbbell(per_side=4)
    sc = sc.replace(starts=np.asarray(sc.starts) + rng.uniform(-0.05, 0.05, (8, 2)))
    sim = bvcnav.Simulator(sc, controller)
    assert sim._nav.lanes is not None
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, tol=1e-7, label=controller)
