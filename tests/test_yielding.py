"""Make way: parked robots step off the predicted paths of unfinished robots.

Safety: the rule only moves targets, so every BVC controller still lands each
robot inside the cell it started the step in. Progress: a robot whose way is
closed by a row of parked robots gets through sooner than with the reactive
yield alone.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.yielding import make_way_targets

from .stepchecks import assert_steps_stay_in_cells, inside
from .stepchecks import min_pair as _min_gap

RS = 0.2
CONTROLLERS = ["geometric", "mpc", "orca+shield"]


coords = st.floats(-1.5, 1.5, allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    parked=st.lists(st.tuples(coords, coords), min_size=2, max_size=6),
    movers=st.lists(st.tuples(coords, st.floats(-0.6, 0.6)), min_size=1, max_size=3),
    steps=st.integers(2, 5),
)
def test_make_way_keeps_every_robot_in_its_cell(controller, parked, movers, steps):
    # Movers cross a crowd of robots parked at their goals (starts == goals): the rule fires.
    m = np.array(movers, dtype=float) + [-3.0, 0.0]
    pk = np.array(parked, dtype=float)
    starts = np.vstack([m, pk])
    goals = np.vstack([m * [-1.0, 1.0], pk])
    assume(_min_gap(starts) >= 2 * RS + 1e-6 and _min_gap(goals) >= 2 * RS + 1e-6)
    sc = Scenario(name="prop", starts=starts, goals=goals, safety_radius=RS)
    sim = bvcnav.Simulator(sc, controller, deadlock=DeadlockOptions(make_way_horizon_steps=40))
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)


def test_make_way_points_sit_on_the_strip_edge_of_the_first_mover():
    c = 0.6
    p = np.array([[0.0, 0.0], [2.5, 0.0], [1.0, 0.2], [1.0, -0.1], [1.0, 1.0], [-1.0, 0.0], [1.5, 0.0]])
    u = np.zeros_like(p)
    u[0] = [1.0, 0.0]  # mover 0 heads +x; robot 6 heads -x towards it
    u[6] = [-1.0, 0.0]
    length = np.array([3.0, 0, 0, 0, 0, 0, 1.0])
    movers = np.zeros(7, dtype=bool)
    movers[[0, 6]] = True
    parked = ~movers
    mw = make_way_targets(p, u, length, movers, parked, p, c)
    got = dict(zip(mw.rows.tolist(), mw.targets))
    # in a strip: 1 (exactly on 0's line), 2 (left), 3 (right); out: 4 (too far aside), 5 (behind 0, beyond 6's reach)
    assert sorted(got) == [1, 2, 3]
    np.testing.assert_allclose(got[2], [1.0, c])  # left of mover 0, moved to the edge
    np.testing.assert_allclose(got[3], [1.0, -c])
    served = dict(zip(mw.rows.tolist(), mw.movers.tolist()))
    assert served[2] == 6 and served[3] == 6  # robot 6 reaches them first (0.5 m vs 1.0 m ahead)
    assert served[1] == 0  # behind robot 6, ahead of robot 0
    np.testing.assert_allclose(got[1], [2.5, c])  # exactly on the line: the mover's left


def test_make_way_finds_nothing_without_movers_or_parked():
    p = np.array([[0.0, 0.0], [1.0, 0.0]])
    u = np.array([[1.0, 0.0], [0.0, 0.0]])
    none = make_way_targets(p, u, [2.0, 0.0], [False, False], [False, True], p, 0.6)
    assert len(none.rows) == 0
    none = make_way_targets(p, u, [2.0, 0.0], [True, False], [False, False], p, 0.6)
    assert len(none.rows) == 0


def _closed_row(h: float = 1.6, pitch: float = 2.2, k: int = 3) -> Scenario:
    """A mover 6 m from its goal; a row of 2k + 1 robots parked across the whole box in between."""
    ys = np.arange(-k, k + 1) * pitch * RS
    row = np.column_stack([np.zeros_like(ys), ys])
    return Scenario(
        name="closed_row",
        starts=np.vstack([[[-3.0, 0.05]], row]),
        goals=np.vstack([[[3.0, 0.05]], row]),
        safety_radius=RS,
        max_steps=600,
        workspace=[[-4, -h], [4, -h], [4, h], [-4, h]],
    )


def test_robot_blocked_by_a_parked_row_gets_through():
    # Measured: 35 steps with make way (straight-line bound 30), 55 without (stall, then yield).
    sc = _closed_row()
    with_rule = simulate(sc).metrics
    without = simulate(sc, deadlock=DeadlockOptions(make_way=False)).metrics
    assert with_rule["success"] and with_rule["collisions"] == 0
    assert with_rule["steps"] <= 45
    assert with_rule["steps"] < without["steps"]
    assert with_rule["robots_ever_stuck"] == 0


def test_parked_robots_return_to_their_goals():
    sc = _closed_row(h=2.0, k=4)
    res = simulate(sc)
    assert res.metrics["success"]
    np.testing.assert_allclose(res.positions[-1], sc.goals, atol=sc.goal_tolerance)


@pytest.mark.parametrize(
    "bad",
    [
        {"make_way_clearance_steps": -1.0},
        {"make_way_horizon_steps": -0.5},
        {"make_way_horizon_steps": float("nan")},
        {"make_way_clearance_steps": "1"},
        {"make_way": 1},
        {"offset_ignores_parked": "yes"},
    ],
)
def test_make_way_options_are_validated(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=f"deadlock.{name}"):
        DeadlockOptions(**bad)


def test_make_way_strips_of_a_mixed_fleet_are_as_wide_as_each_pair_needs():
    # Mover 0 (radius r_s + 0.4) heads +x; parked robots 1 (r_s) and 2 (r_s + 0.2) sit 0.9 m
    # off its line: outside the uniform strip c = 0.6, inside c + e_i + e_j (1.0 and 1.2).
    c = 0.6
    p = np.array([[0.0, 0.0], [1.0, 0.9], [2.0, -0.9], [3.0, 1.5]])
    u = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    length = np.array([4.0, 0.0, 0.0, 0.0])
    movers = np.array([True, False, False, False])
    extra = np.array([0.4, 0.0, 0.2, 0.0])
    assert len(make_way_targets(p, u, length, movers, ~movers, p, c).rows) == 0
    mw = make_way_targets(p, u, length, movers, ~movers, p, c, extra)
    got = dict(zip(mw.rows.tolist(), mw.targets))
    assert sorted(got) == [1, 2]  # robot 3 is 1.5 m off: outside c + 0.4 + 0 = 1.0
    np.testing.assert_allclose(got[1], [1.0, c + 0.4])  # moved to its pair's strip edge
    np.testing.assert_allclose(got[2], [2.0, -(c + 0.6)])
    # zero extra radii are the uniform rule exactly
    same = make_way_targets(p, u, length, movers, ~movers, p, c, np.zeros(4))
    assert len(same.rows) == 0


@pytest.mark.parametrize(("n", "seed", "limit"), [(30, 5, 600), (20, 1, 400), (40, 1, 600)])
def test_mixed_fleets_get_past_small_parked_robots(n, seed, limit):
    # Large slow robots arrive last among small parked ones; with strips of the uniform width
    # (2 r_s of the smallest robots) the small robots never made way far enough: mixed(30, 5)
    # stalled with 28/30 home at step 1,500, mixed(20, 1) took 594 steps, mixed(40, 1) 805.
    sc = bvcnav.scenarios.mixed(n, seed=seed)
    m = simulate(sc, max_steps=limit).metrics
    assert m["success"], m["reached"]
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1.0 - 1e-9


@pytest.mark.parametrize("controller", ["geometric", "mpc"])
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    parked=st.lists(st.tuples(coords, coords, st.sampled_from([0.1, 0.2, 0.4])), min_size=2, max_size=6),
    movers=st.lists(st.tuples(coords, st.floats(-0.6, 0.6), st.sampled_from([0.1, 0.4])), min_size=1, max_size=3),
)
def test_make_way_of_a_mixed_fleet_keeps_every_robot_in_its_cell(controller, parked, movers):
    # Pairwise strip widths move only targets: every robot still ends each step in its own
    # cell and every pair stays >= r_i + r_j apart.
    m = np.array(movers, dtype=float)
    pk = np.array(parked, dtype=float)
    starts = np.vstack([m[:, :2] + [-3.0, 0.0], pk[:, :2]])
    goals = np.vstack([(m[:, :2] + [-3.0, 0.0]) * [-1.0, 1.0], pk[:, :2]])
    radii = np.concatenate([m[:, 2], pk[:, 2]])
    need = radii[:, None] + radii[None]
    off = ~np.eye(len(radii), dtype=bool)
    for pts in (starts, goals):
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        assume(bool((d[off] >= need[off] + 1e-6).all()))
    sc = Scenario(name="prop", starts=starts, goals=goals, safety_radius=0.1, radii=radii)
    sim = bvcnav.Simulator(sc, controller, deadlock=DeadlockOptions(make_way_horizon_steps=40))
    for _ in range(3):
        before = sim.cells
        nxt = np.array(sim.step())
        for i in range(len(nxt)):
            poly = before.cell(i)
            if len(poly) >= 3:
                assert inside(poly, nxt[i]), (controller, i)
        d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2)
        assert (d[off] >= need[off] - 1e-9).all(), controller
