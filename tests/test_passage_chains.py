"""One-lane passages in a chain (a maze is a graph of them) and the patience of waiting robots.

Rule: a robot requests a passage only within ``approach`` of the passage's box in the plane (not
only along its axis: a robot 10 m off to the side of a door its route reaches later holds no token
for it), and a robot waiting for a passage that admits nobody for ``patience`` updates is no longer
"holding" (the stuck detector sees it). Progress: three robots each way through three chained doors
one robot wide, alternating sides, arrive with zero collisions. Safety: targets only, so every step
lands inside the cell it started in and pairs stay >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario
from bvcnav.navigation.passages import Passage, PassageRule

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _chain(k=3, starts=None, max_steps=2500):
    """Three walls 0.6 m thick at x = -3, 0, 3 across a 16 m x 8 m box, each with a door 0.9 m wide
    (one lane: eroded 0.5 m < 4 r_s) at y = +2, -2, +2: a zig-zag chain of passages and chambers."""
    obstacles = []
    for x, yd in ((-3.0, 2.0), (0.0, -2.0), (3.0, 2.0)):
        obstacles += [_box(x - 0.3, -4.0, x + 0.3, yd - 0.45), _box(x - 0.3, yd + 0.45, x + 0.3, 4.0)]
    ys = np.linspace(-1.0, 1.0, k)
    west = np.column_stack([np.full(k, -6.5), ys])
    east = np.column_stack([np.full(k, 6.5), ys])
    if starts is None:
        starts = np.vstack([west, east])
    goals = np.vstack([east, west])[: len(starts)]
    return Scenario(
        name="door_chain",
        starts=starts,
        goals=goals,
        safety_radius=RS,
        max_speed=1.0,
        dt=0.1,
        workspace=_box(-8.0, -4.0, 8.0, 4.0),
        obstacles=obstacles,
        max_steps=max_steps,
    )


def test_chained_doors_are_three_passages():
    sim = bvcnav.Simulator(_chain(), "geometric")
    rule = sim._nav.passages
    assert rule is not None
    centres = sorted(tuple(np.round(p.center, 6)) for p in rule.passages)
    assert centres == [(-3.0, 2.0), (0.0, -2.0), (3.0, 2.0)]


def test_a_robot_beside_a_passage_does_not_request_it():
    # a door at the origin crossed along x; the robot is 10 m to its side, within ``approach`` along x
    p = Passage([0.0, 0.5], [0.0, -0.5], 0.0)
    rule = PassageRule([p], 1, unit=RS, step=0.1, queue=True)
    x = np.array([[-0.5, 10.0]])
    wp = np.array([[[-0.5, 0.0], [3.0, 0.0]]])  # its route comes down to the door, then through it
    rule.update(x, wp, np.array([0]))
    assert rule.admitted[0] == -1 and rule.waiting[0] == -1
    # at the door it does
    rule.update(np.array([[-0.5, 0.0]]), wp, np.array([1]))
    assert rule.admitted[0] == 0


def test_waiting_for_a_passage_that_never_frees_is_not_holding_forever():
    # robot 0 admitted westwards and standing still in the door; robot 1 waits on the west side
    p = Passage([0.0, 0.5], [0.0, -0.5], 0.5)
    rule = PassageRule([p], 2, unit=RS, step=0.1, queue=True, patience=20)
    x = np.array([[0.6, 0.0], [-1.5, 0.0]])
    wp = np.array([[[-3.0, 0.0]], [[3.0, 0.0]]])
    leg = np.zeros(2, dtype=np.int64)
    rule.update(x, wp, leg)
    assert rule.admitted[0] == 0 and rule.waiting[1] == 0
    held = []
    for _ in range(40):
        rule.update(x, wp, leg)
        held.append(bool(rule.holding[1]))
    assert held[0] and not held[-1]
    assert sum(held) <= 22  # holding for ``patience`` updates (plus the admission's) at most
    # once the passage moves again (its admitted robot walks on), the waiter is holding again
    rule.update(x + np.array([[-0.1, 0.0], [0.0, 0.0]]), wp, leg)
    assert rule.holding[1]


@pytest.mark.parametrize("controller", ["geometric"])
def test_three_each_way_through_chained_doors_arrive(controller):
    res = bvcnav.simulate(_chain(), controller)
    m = res.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9
    assert m["workspace_violations"] == 0


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), warmup=st.integers(0, 60), steps=st.integers(1, 3))
def test_chained_doors_keep_every_robot_in_its_cell(controller, seed, warmup, steps):
    """Robots in the chambers and rooms, queueing at and crossing chained doors; every step stays in its cell."""
    rng = np.random.default_rng(seed)
    chambers = np.array([-5.0, -1.5, 1.5, 5.0])
    starts = np.column_stack([rng.choice(chambers, 6) + rng.uniform(-0.6, 0.6, 6), rng.uniform(-3.0, 3.0, 6)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(_chain(starts=starts), controller)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)
