"""One passage request at a time: a robot waiting for one passage is not admitted to the next one."""

from __future__ import annotations

import numpy as np

from bvcnav import Scenario, Simulator
from bvcnav.navigation.passages import Passage, PassageRule


def warehouse(shelf: int = 6, rows: int = 3, blocks: int = 2, border: int = 2, cross: int = 2) -> Scenario:
    """Shelf blocks ``shelf x 2`` cells (1 m) in ``rows`` rows, one-cell aisles, ``cross``-cell cross aisles;
    as on a grid map (benchmarks/gridmap_suite.py), each row of a block's cells is one obstacle rectangle."""
    w = 2 * border + blocks * shelf + (blocks - 1) * cross
    h = 2 * border + rows * 2 + (rows - 1)
    obstacles = [
        np.array([[x, y], [x + shelf, y], [x + shelf, y + 1], [x, y + 1]], dtype=float)
        for y0 in range(border, border + 3 * rows, 3)
        for y in (y0, y0 + 1)
        for x in range(border, border + blocks * (shelf + cross), shelf + cross)
    ]
    return Scenario(
        name="warehouse", starts=[[0.5, 0.5], [1.5, 0.5]], goals=[[0.5, 1.5], [1.5, 1.5]], safety_radius=0.35,
        dt=0.2, max_speed=1.0, max_steps=600, workspace=np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float),
        obstacles=obstacles,
    )  # fmt: skip


def test_robots_through_an_aisle_both_ways_arrive():
    # robot 0 starts in the aisle 7 <= y <= 8 (x 10..16) past its gate, heading right and down the border
    # (admitted to the cross-aisle gap below); robot 1 starts at the aisle's right mouth and heads left
    # through it, then up the cross aisle at x 8..10. Robot 1 waits for the aisle (robot 0 occupies it);
    # when it could also be admitted to the cross-aisle gap beyond (its request box reaches that far at
    # r_s 0.35), it used to take that admission, drive into the aisle without its token and stand abreast
    # of robot 0 in it for the whole run (both held by "detour")
    sc = warehouse().replace(starts=[[13.5, 7.5], [16.5, 7.5]], goals=[[17.5, 0.5], [5.5, 11.5]])
    sim = Simulator(sc, controller="geometric")
    res = sim.run()
    assert res.metrics["success"], list(res.held_by)
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9


def test_a_waiter_is_not_admitted_to_another_passage():
    # two one-lane gates 2.5 m apart on one line; the robot's route crosses gate 0 and then gate 1, and it is
    # in both request boxes. Gate 0 is taken the other way, so it waits there: it must not be admitted to
    # gate 1 meanwhile (it would reach gate 1 only through gate 0)
    p0 = Passage([0.0, -0.5], [0.0, 0.5], half_length=0.5)
    p1 = Passage([2.5, -0.5], [2.5, 0.5], half_length=0.5)
    rule = PassageRule([p0, p1], 2, unit=0.35, step=0.2, goal_slots=True)
    x = np.array([[-1.0, 0.0], [1.2, 0.0]])  # robot 1 is admitted through gate 0 the other way first
    wp = np.array([[[8.0, 0.0]] * 2, [[-8.0, 0.0]] * 2])
    leg = np.zeros(2, dtype=np.int64)
    rule.update(x, wp, leg)
    rule.admitted[:] = [-1, 0]
    rule.direction[:] = [1, -1]
    rule.token[0] = -1
    x = np.array([[-1.0, 0.0], [0.3, 0.0]])
    for _ in range(3):
        rule.update(x, wp, leg)
        assert rule.admitted[0] != 1
        assert rule.waiting[0] == 0
