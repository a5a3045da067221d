"""Occupants of a one-lane aisle without its token (navigation.lane_occupants): no one enters against them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Simulator
from bvcnav.navigation.lane_occupants import against_occupants, next_waypoints
from bvcnav.navigation.passages import Passage, PassageRule

from .stepchecks import assert_steps_stay_in_cells
from .test_passage_one_request import warehouse

RS, STEP = 0.35, 0.2


def aisle_rule() -> PassageRule:
    """One aisle 6 m deep and 1 m wide along x (centre (5, 4.5)): a slot lane at r_s 0.35."""
    p = Passage([5.0, 4.0], [5.0, 5.0], half_length=3.0)
    return PassageRule([p], 2, unit=RS, step=STEP, goal_slots=True, lane_order=True)


def _update(rule, x, wp):
    rule.update(np.asarray(x, dtype=float), np.asarray(wp, dtype=float), np.zeros(len(x), dtype=np.int64))


def _admit_west(rule):
    # robot 1, at the east mouth outside the lane, holds the aisle's token westwards
    rule.admitted[1], rule.waiting[1], rule.direction[1], rule.token[0] = 0, -1, -1, -1
    rule.slot[1] = np.nan


def test_an_admission_is_taken_back_while_an_occupant_heads_out_against_it():
    rule = aisle_rule()
    # robot 0 stands 1 m inside the aisle east of its gate, holding no token, and heads out of the east mouth
    # (its route crosses no gate: it does not request the aisle); robot 1 goes west to x = 3.5
    x = [[6.0, 4.5], [8.9, 4.5]]
    wp = [[[9.5, 4.5], [9.5, 0.5]], [[3.5, 4.5], [3.5, 4.5]]]
    _update(rule, x, wp)
    _admit_west(rule)
    _update(rule, x, wp)
    assert rule.admitted[1] == -1 and rule.waiting[1] == 0  # waits in its parking slot again
    for _ in range(3):  # and is not admitted while the occupant is inside
        _update(rule, x, wp)
        assert rule.admitted[1] == -1
    # the occupant is out of the aisle: robot 1 is admitted again
    x = [[9.5, 2.0], [8.9, 4.5]]
    wp = [[[9.5, 0.5], [9.5, 0.5]], [[3.5, 4.5], [3.5, 4.5]]]
    for _ in range(3):
        _update(rule, x, wp)
    assert rule.admitted[1] == 0


def test_an_occupant_heading_the_same_way_or_at_a_mouth_keeps_the_admission():
    wp_east = [[[9.5, 4.5], [9.5, 0.5]], [[3.5, 4.5], [3.5, 4.5]]]
    wp_west = [[[0.5, 4.5], [0.5, 0.5]], [[3.5, 4.5], [3.5, 4.5]]]
    # heading west like robot 1 (it follows it out), or heading east but within 2 r_s of the east mouth
    # (partly out: the resident and detour rules free it)
    for x0, wp in (([6.0, 4.5], wp_west), ([7.5, 4.5], wp_east)):
        rule = aisle_rule()
        x = [x0, [8.9, 4.5]]
        _update(rule, x, wp)
        _admit_west(rule)
        _update(rule, x, wp)
        assert rule.admitted[1] == 0, x0


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-6, 6), min_size=1, max_size=8),
    st.lists(st.integers(-1, 1), min_size=8, max_size=8),
    st.lists(st.booleans(), min_size=8, max_size=8),
    st.floats(0, 4),
)
def test_against_occupants_is_the_brute_force_answer(s, heading, occupant, depth):
    n = len(s)
    h, occ = np.array(heading[:n]), np.array(occupant[:n])
    got = against_occupants(np.array(s), h, occ, depth)
    inside = [i for i in range(n) if occ[i] and abs(s[i]) <= depth]
    assert got.tolist() == [any(h[i] < 0 for i in inside), any(h[i] > 0 for i in inside)]


def test_next_waypoints_reads_each_robots_leg_without_modifying_the_table():
    wp = np.array([[[1.0, 0.0], [2.0, 0.0]], [[3.0, 1.0], [4.0, 1.0]]], dtype=np.float32)
    wp.setflags(write=False)
    got = next_waypoints(wp, [1, 5])  # a leg past the end reads the last waypoint
    assert got.tolist() == [[2.0, 0.0], [4.0, 1.0]]


def _occupant_scene(rs: float, x0: float = 4.5):
    """Robot 0 starts inside the aisle 2 <= x <= 8, 4 <= y <= 5 at ``x0`` and leaves through its east mouth for
    the cross aisle; robot 1, north of the junction at that mouth, is bound for x = 2.5 in the aisle. After the
    first step robot 1 is given the aisle's token westwards, as when it was admitted before robot 0 came in
    (traced on warehouse-n30-rs0.35-s0 of benchmarks/gridmap_suite.py, where a right-hand detour pushed a
    robot 3 m into the aisle from the crowded junction)."""
    sc = warehouse().replace(starts=[[x0, 4.5], [9.2, 5.5]], goals=[[9.5, 0.5], [2.5, 4.5]], safety_radius=rs)
    sim = Simulator(sc, controller="geometric")
    sim.step()
    rule = sim._nav.passages
    q = next(k for k, p in enumerate(rule.passages) if np.allclose(p.center, [5.0, 4.5]))
    rule.admitted[1], rule.waiting[1], rule.direction[1], rule.token[q] = q, -1, -1, -1
    rule.slot[1] = np.nan
    return sc, sim


def test_an_admitted_robot_waits_for_an_occupant_to_leave_and_both_arrive():
    # before: robot 1 drove in on its token and met robot 0 head on in the aisle; both stood for the rest of
    # the run (held by "detour"). Now it waits at the mouth until robot 0 is out and both arrive
    sc, sim = _occupant_scene(RS)
    res = sim.run()
    assert res.metrics["success"], list(res.held_by)
    assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert res.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9


@settings(max_examples=4, deadline=None)
@given(st.floats(0.3, 0.35), st.floats(3.0, 6.0))
def test_the_occupant_rule_keeps_every_step_in_its_cell(rs, x0):
    # the rule moves targets only (tokens, parking slots): every step stays in the buffered Voronoi cell
    # (Zhou et al. 2017, Lemma 1) and pairs stay 2 r_s apart
    _sc, sim = _occupant_scene(rs, x0)
    assert_steps_stay_in_cells(sim, 40, rs, label=(rs, x0))
