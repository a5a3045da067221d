"""Cells of robots standing where two regions overlap, aiming into the other one.

A robot's cell is clipped to a base region (the router's leg region). When a
navigation rule sends it to a point outside that region (a passage's parking
slot in the room beyond a corridor mouth), the cell uses a region holding both
the robot and its target (:meth:`bvcnav.workspace.Workspace.regions_towards`):
any eroded region holding the robot keeps the cell in the free space.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Simulator
from bvcnav.cells import closest_points

RS = 0.2


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def oncoming_corridor(per_side: int = 3, width_rs: float = 4.0, length: float = 10.0, room: float = 4.0, seed=0):
    """Two groups start facing each other inside a one-lane corridor (regions); goals in the rooms beyond."""
    rng = np.random.default_rng(seed)
    w, h = width_rs * RS, length / 2
    regions = (
        _rect(-h - room, -room / 2, -h, room / 2),
        _rect(-h - 1.0, -w / 2, h + 1.0, w / 2),
        _rect(h, -room / 2, h + room, room / 2),
    )
    xs = h - 0.5 - np.arange(per_side) * 2.6 * RS
    west = np.c_[-xs, np.zeros(per_side)] + rng.uniform(-0.005, 0.005, (per_side, 2))
    east = np.c_[xs, np.zeros(per_side)] + rng.uniform(-0.005, 0.005, (per_side, 2))
    gy = (np.arange(per_side) - (per_side - 1) / 2) * 0.6
    goals_w = np.c_[np.full(per_side, -h - room / 2), gy]
    goals_e = np.c_[np.full(per_side, h + room / 2), gy]
    return bvcnav.Scenario(
        name=f"oncoming_{2 * per_side}",
        starts=np.r_[west, east],
        goals=np.r_[goals_e, goals_w],
        regions=regions,
        safety_radius=RS,
        erode=True,
        max_steps=600,
    )


def test_oncoming_groups_in_a_one_lane_corridor_get_through():
    # before: the group backing out stood in the corridor/room overlap with cells clipped to the
    # corridor, its parking slots in the room out of reach: 0/6 in 3,000 steps
    res = bvcnav.simulate(oncoming_corridor(3), "geometric")
    m = res.metrics
    assert m["success"] and m["steps"] <= 300
    assert m["collisions"] == 0 and m["workspace_violations"] == 0


def test_regions_towards_keeps_the_leg_region_unless_the_target_left_it():
    ws = bvcnav.workspace.workspace_of(oncoming_corridor(1))
    p = np.array([[5.3, 0.0], [0.0, 0.0], [5.3, 0.0]])  # the first and last in the corridor/east-room overlap
    t = np.array([[6.5, 1.0], [1.0, 0.0], [5.8, 0.0]])  # a slot in the room; corridor points
    np.testing.assert_array_equal(ws.regions_towards(p, t, np.array([1, 1, 1])), [2, 1, 1])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(controller=st.sampled_from(["geometric", "mpc", "ilqr"]), seed=st.integers(0, 1000), steps=st.integers(20, 90))
def test_every_step_stays_in_its_cell_and_the_free_space(controller, seed, steps):
    sim = Simulator(oncoming_corridor(3, seed=seed), controller)
    ws = sim.world.model
    for _ in range(steps):
        if sim.done:
            break
        cells = sim.cells
        p = np.array(sim.positions)
        nxt = np.array(sim.step())
        q, inside = closest_points(cells, nxt)
        full = cells.counts > 0  # a robot whose cell is empty stays put
        assert np.all(inside[full] | (np.linalg.norm(q - nxt, axis=1)[full] <= 1e-9))
        np.testing.assert_array_equal(nxt[~full], p[~full])
        assert ws.in_regions(nxt).any(axis=1).all()
        d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2) + np.eye(len(p)) * 9
        assert d.min() >= 2 * RS - 1e-9
