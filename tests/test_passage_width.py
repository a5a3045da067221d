"""Gaps 5-6 r_s wide: two-way unless a goal lies in them.

Criterion (:func:`bvcnav.navigation.passage_shapes.two_way_gaps`): a gap whose eroded width
``w - 2 r_s`` is at least ``passage_two_way_rs`` (3) and below ``passage_width_rs`` (4) gets no
direction token unless a goal lies in it or within ``passage_exit_rs`` of a mouth (an aisle robots park
in). Progress: two groups facing each other in a 5 r_s corridor between two rooms all arrive in less
than half the one-lane time. Safety: targets only, so every step of geometric, mpc and ilqr lands in
the cell it started in and pairs stay >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario
from bvcnav.navigation.passage_shapes import in_passage_boxes, two_way_gaps
from bvcnav.navigation.passages import Passage

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _corridor(w_rs=5.0, per_side=4, starts=None, goals=None, length=10.0, room=4.0):
    """Two ``room`` m rooms joined by a corridor ``w_rs`` r_s wide and ``length`` long (three regions);
    ``per_side`` robots start inside it near each end facing the other group, goals in the far room."""
    w, h = w_rs * RS, length / 2
    regions = (_rect(-h - room, -room / 2, -h, room / 2), _rect(-h - 1.0, -w / 2, h + 1.0, w / 2),
               _rect(h, -room / 2, h + room, room / 2))  # fmt: skip
    xs = h - 0.5 - np.arange(per_side) * 2.6 * RS
    lane = (np.arange(per_side) % 2 - 0.5) * min(w - 2.05 * RS, 0.5 * w)
    if starts is None:
        starts = np.r_[np.c_[-xs, lane], np.c_[xs, -lane]]
    if goals is None:
        gy = (np.arange(per_side) - (per_side - 1) / 2) * 0.6
        goals = np.r_[np.c_[np.full(per_side, h + room / 2), gy], np.c_[np.full(per_side, -h - room / 2), gy]]
    return Scenario(name=f"corridor_{w_rs}", starts=starts, goals=goals, regions=regions, erode=True,
                    max_steps=400)  # fmt: skip


def _gap(w_rs, half_length=1.0):
    """A passage across the x axis at the origin, ``w_rs`` r_s wide (free width), crossed along +x."""
    return Passage(np.array([0.0, -0.5 * w_rs * RS]), np.array([0.0, 0.5 * w_rs * RS]), half_length)


@pytest.mark.parametrize(("w_rs", "two_way"), [(4.5, False), (4.75, False), (4.9, False), (5.0, True), (5.9, True)])
def test_gaps_in_the_band_with_no_goal_are_two_way(w_rs, two_way):
    goals = np.array([[5.0, 0.0], [-5.0, 0.0]])
    assert two_way_gaps([_gap(w_rs)], goals, RS, 3.0 * RS, 2 * RS).tolist() == [two_way]


@pytest.mark.parametrize(("gap_rs", "two_way"), [(0.5, False), (5.5, False), (6.5, True)])
def test_gaps_next_to_a_narrower_one_lane_passage_keep_their_token(gap_rs, two_way):
    """A 5 r_s gap whose mouth is ``gap_rs`` r_s from a 3 r_s one-lane aisle (a warehouse cross aisle)."""
    wide = _gap(5.0, 2 * RS)
    y0 = 0.5 * 5.0 * RS + gap_rs * RS + 0.5 * 3.0 * RS  # the aisle's axis, beside the gap's box
    aisle = Passage(np.array([0.0, y0 - 1.5 * RS]), np.array([0.0, y0 + 1.5 * RS]), 2.0)
    goals = np.array([[9.0, 9.0]])
    out = two_way_gaps([wide, aisle], goals, RS, 3.0 * RS, 2 * RS, 6 * RS)
    assert out.tolist() == [two_way, False]


@pytest.mark.parametrize(("half_length_rs", "two_way"), [(0.0, False), (5.9, False), (6.1, True)])
def test_a_lone_door_shorter_than_twice_the_one_lane_bound_keeps_its_token(half_length_rs, two_way):
    """A 5 r_s door in a wall between two rooms (bound L = 6 r_s); a second door 10 r_s away is not near."""
    other = Passage(np.array([0.0, 2.5]), np.array([0.0, 3.5]), half_length_rs * RS)
    goals = np.array([[9.0, 9.0]])
    out = two_way_gaps([_gap(5.0, half_length_rs * RS), other], goals, RS, 3.0 * RS, 2 * RS, 6 * RS, 12 * RS)
    assert out.tolist() == [two_way, two_way]
    # a piece of a corridor network (another passage within L, not a duplicate): two-way however short
    piece = Passage(np.array([0.5, 0.6]), np.array([0.5, 1.6]), 0.0)
    out = two_way_gaps([_gap(5.0, 0.0), piece], goals, RS, 3.0 * RS, 2 * RS, 6 * RS, 12 * RS)
    assert out.tolist() == [True, True]


@pytest.mark.parametrize("goal", [[0.9, 0.3], [-1.3, 0.0], [1.0, -0.45]])
def test_a_goal_in_the_gap_or_at_its_mouth_keeps_it_one_lane(goal):
    goals = np.array([[5.0, 0.0], goal])
    assert not two_way_gaps([_gap(5.0)], goals, RS, 3.0 * RS, 2 * RS)[0]
    # read-only float32 input is not modified
    g = np.asarray(goals, dtype=np.float32)
    g.setflags(write=False)
    assert not two_way_gaps([_gap(5.0)], g, RS, 3.0 * RS, 2 * RS)[0]
    assert in_passage_boxes([[0.0, 0.0], [1.1, 0.0]], [_gap(5.0)]).tolist() == [True, False]


def test_navigator_drops_the_token_only_without_goals_inside():
    free = bvcnav.Simulator(_corridor(5.0, 2))._nav.passages
    assert free is None or not free.passages
    goals = _corridor(5.0, 2).goals.copy()
    goals[0] = [0.0, 0.0]  # one robot parks in the middle of the corridor
    kept = bvcnav.Simulator(_corridor(5.0, 2, goals=goals))._nav.passages
    assert kept is not None and len(kept.passages) == 1
    narrow = bvcnav.Simulator(_corridor(4.5, 2))._nav.passages
    assert narrow is not None and len(narrow.passages) == 1
    off = bvcnav.Simulator(_corridor(5.0, 2), deadlock={"passage_two_way_rs": 4.0})._nav.passages
    assert off is not None and len(off.passages) == 1


def test_oncoming_groups_in_a_five_rs_corridor_pass_two_way():
    """8 robots: 66 steps two-way vs 151 with the token (measured); all arrive, pairs >= 2 r_s."""
    m = bvcnav.simulate(_corridor(5.0, 4), "geometric").metrics
    assert m["reached"] == 8 and m["collisions"] == 0
    assert m["min_distance"] >= 2 * RS - 1e-9
    assert m["steps"] <= 90


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    w_rs=st.sampled_from([4.75, 5.0, 5.5]),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 30),
    steps=st.integers(1, 3),
)
def test_two_way_corridor_keeps_every_robot_in_its_cell(controller, w_rs, seed, warmup, steps):
    """Robots anywhere along the corridor, both ways, no token: every step stays in its cell."""
    rng = np.random.default_rng(seed)
    k = 3
    w = w_rs * RS
    x = rng.uniform(0.5, 4.5, 2 * k) * np.repeat([-1.0, 1.0], k)
    starts = np.column_stack([x, rng.uniform(-0.5 * w + 1.05 * RS, 0.5 * w - 1.05 * RS, 2 * k)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(_corridor(w_rs, k, starts=starts), controller)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=(controller, w_rs))
