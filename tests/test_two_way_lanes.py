"""Keep-right lanes through two-way gaps between obstacles.

A gap in the two-way band (eroded width ``w - 2 r_s`` in ``[passage_two_way_rs, passage_width_rs)``,
:func:`bvcnav.navigation.passage_shapes.two_way_gaps`) has no token; deep enough, it is a corridor
of :class:`bvcnav.navigation.corridor_lanes.CorridorLanes` (:mod:`bvcnav.navigation.two_way_lanes`).
Progress: 4 + 4 robots crossing a 20 r_s tunnel 5 r_s wide both ways arrive in under 150 steps (95
measured; 1106 without lanes, 109 with the token). Safety: targets only, so every step lands in the
cell it started in and pairs stay >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario
from bvcnav.navigation.corridor_lanes import corridor_axes
from bvcnav.navigation.passages import Passage
from bvcnav.navigation.two_way_lanes import crossed_both_ways, two_way_lane_rectangles

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _tunnel(w_rs=5.0, starts=None, max_steps=400):
    """Two 5 m rooms in a box joined by a straight tunnel ``w_rs`` r_s wide and 4 m (20 r_s) long
    (two wall blocks); 4 robots in each room cross to the other one, each keeping its height."""
    w, h, room, length = w_rs * RS, 2.0, 5.0, 4.0
    # a 2 x 2 grid 3.7 m x 2 m apart, jittered by up to 5 cm (the files enter the tunnel unaligned)
    west = np.array([[-5.5613, -1.023], [-3.7709, -1.0483], [-5.5437, 1.0413], [-3.7143, 1.0229]])
    east = west + [length + room - 0.2, 0.0]
    if starts is None:
        starts = np.r_[west, east]
    goals = np.r_[east, west]
    return Scenario(name=f"tunnel_{w_rs}", starts=starts, goals=goals, workspace=_rect(-h - room, -2.5, h + room, 2.5),
                    obstacles=(_rect(-h, -2.5, h, -w / 2), _rect(-h, w / 2, h, 2.5)), erode=True,
                    max_steps=max_steps)  # fmt: skip


def _gap(w_rs, half_length, angle=0.0):
    """A gap ``w_rs`` r_s wide centred at (1, 2), crossed along ``angle`` (radians)."""
    u = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-u[1], u[0]])
    c = np.array([1.0, 2.0])
    return Passage(c - 0.5 * w_rs * RS * n, c + 0.5 * w_rs * RS * n, half_length)


@pytest.mark.parametrize("angle", [0.0, 0.7, -2.0])
def test_deep_gaps_give_a_rectangle_along_their_axis(angle):
    gaps = [_gap(5.0, 2.0, angle), _gap(5.0, 0.4, angle), _gap(5.0, 0.0, angle)]  # 20, 4 and 0 r_s deep
    rects = two_way_lane_rectangles(gaps, 2.0)
    assert len(rects) == 1
    centre, axis, width, length = corridor_axes(rects[0])
    assert abs(abs(float(axis @ gaps[0].u)) - 1.0) < 1e-9  # the lane axis is the crossing direction
    assert np.allclose(centre, gaps[0].center) and np.isclose(width, 1.0) and np.isclose(length, 4.0)
    e1, e2 = rects[0][1] - rects[0][0], rects[0][2] - rects[0][1]
    assert e1[0] * e2[1] - e1[1] * e2[0] > 0  # CCW


def test_navigator_gives_the_two_way_tunnel_lanes_and_no_token():
    sim = bvcnav.Simulator(_tunnel())
    assert sim._nav.passages is None or not sim._nav.passages.passages
    assert len(sim._nav._two_way_lanes) == 1
    token = bvcnav.Simulator(_tunnel(), deadlock={"passage_two_way_rs": 4.0})._nav
    assert token.passages is not None and len(token.passages.passages) == 1 and not token._two_way_lanes


def test_oncoming_files_cross_a_two_way_tunnel_in_their_lanes():
    """4 + 4 robots through a 5 r_s x 20 r_s tunnel: all arrive within 150 steps, every step in its cell."""
    sim = bvcnav.Simulator(_tunnel(), "geometric")
    assert_steps_stay_in_cells(sim, 150, RS, label="tunnel")
    assert (np.asarray(sim.status) == "reached").all()


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    w_rs=st.sampled_from([5.0, 5.5]),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 30),
    steps=st.integers(1, 3),
)
def test_two_way_tunnel_keeps_every_robot_in_its_cell(controller, w_rs, seed, warmup, steps):
    """Robots anywhere along the tunnel, both ways, in their lanes: every step stays in its cell."""
    rng = np.random.default_rng(seed)
    w = w_rs * RS
    x = rng.uniform(0.1, 2.6, 8) * np.repeat([-1.0, 1.0], 4)
    starts = np.column_stack([x, rng.uniform(-0.5 * w + 1.05 * RS, 0.5 * w - 1.05 * RS, 8)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(_tunnel(w_rs, starts=starts), controller)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=(controller, w_rs))


def test_only_gaps_crossed_both_ways_get_lanes():
    """Routes crossing the tunnel's middle both ways: lanes; all one way (a maze towards its exit): none."""
    gap = _gap(5.0, 2.0)
    both = np.array([[[0.0, 2.0], [2.0, 2.1]], [[2.0, 1.9], [0.0, 2.0]]])  # (N, m, 2) polylines
    one = both.copy()
    one[1] = one[1][::-1]
    ro = np.asarray(both, dtype=np.float32)
    ro.setflags(write=False)
    assert crossed_both_ways([gap], both).tolist() == [True]
    assert crossed_both_ways([gap], ro).tolist() == [True]
    assert crossed_both_ways([gap], one).tolist() == [False]
    assert crossed_both_ways([gap], both + [0.0, 1.0]).tolist() == [False]  # beside the gap: not crossing
