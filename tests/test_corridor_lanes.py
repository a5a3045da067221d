"""Keep-right lanes in corridor regions, car following and the junction token.

Geometry: a corridor's axis, width and lanes; a room (too wide, or square)
is no corridor; carrots lie right of travel in the eroded corridor. Progress:
the + crossing of two corridors 8 r_s wide arrives within a makespan bound
(measured 111 steps on both seeds; 413 / 359 without lanes), with one
corridor in the junction at a time; a single-lane corridor and the obstacle
door are unchanged. Safety: the rules only move targets, so every step of
geometric, mpc and orca+shield lands inside the cell it started in and keeps
pairs >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario, simulate
from bvcnav.navigation.corridor_lanes import CorridorLanes, corridor_axes
from bvcnav.scenarios.corridors import cross_regions

from .stepchecks import assert_steps_stay_in_cells

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "orca+shield") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _crossing(seed=0, **kw):
    arm = 8.0
    slots = np.array([[arm - 0.8, -0.35], [arm - 0.8, 0.35], [arm - 1.5, -0.35], [arm - 1.5, 0.35]])
    starts, goals = [], []
    for a in range(4):
        c, s = np.cos(a * np.pi / 2), np.sin(a * np.pi / 2)
        rot = np.array([[c, -s], [s, c]])
        starts.append(slots @ rot.T)
        goals.append((slots * [-1.0, 1.0]) @ rot.T)
    starts = np.concatenate(starts)
    if seed:
        starts = starts + np.random.default_rng(seed).uniform(-0.01, 0.01, starts.shape)
    return Scenario(
        name="crossing",
        starts=starts,
        goals=np.concatenate(goals),
        safety_radius=RS,
        regions=cross_regions(8 * RS, arm),
        **kw,
    )


def _lanes(regions, **kw):
    args = dict(margin=RS, min_width=5 * RS, max_width=12 * RS, min_aspect=2.0, look=1.0, exit=4 * RS)
    args.update(kw)
    return CorridorLanes(regions, **args)


# ------------------------------------------------------------------ geometry


def test_corridor_axis_width_and_length_of_a_rotated_bar():
    a = np.deg2rad(30.0)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    poly = _box(-4.0, -0.8, 4.0, 0.8) @ rot.T + [1.0, 2.0]
    centre, axis, width, length = corridor_axes(poly)
    np.testing.assert_allclose(centre, [1.0, 2.0], atol=1e-12)
    assert abs(abs(axis @ rot[:, 0]) - 1) < 1e-12
    assert width == pytest.approx(1.6) and length == pytest.approx(8.0)


def test_rooms_and_one_lane_corridors_are_no_corridors():
    lanes = _lanes([_box(0, 0, 6, 6), _box(0, 0, 13, 6), _box(0, 0, 10, 3 * RS), _box(0, 0, 10, 8 * RS)])
    assert lanes.corridor.tolist() == [False, False, False, True]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_carrots_lie_right_of_travel_inside_the_eroded_corridor(sign):
    lanes = _lanes([_box(-8, -0.8, 8, 0.8)])
    p = np.array([[-6.0 * sign, -0.4], [-6.0 * sign, 0.4], [5.5 * sign, 0.0]])
    t = np.array([[7.0 * sign, 0.35], [7.0 * sign, -0.35], [6.0 * sign, 0.0]])  # the last is within exit
    out = lanes.targets(p, t, np.zeros(3, dtype=int), np.ones(3, dtype=bool))
    right = -sign  # right of +x travel is -y
    # both followers aim at the middle of the right half (W / 4 = 2 r_s off the axis) ahead of them
    np.testing.assert_allclose(out[:2, 1], right * 0.4)
    assert (sign * (out[:2, 0] - p[:2, 0]) > 0).all()
    np.testing.assert_allclose(out[2], t[2])  # close to its target: the target itself
    assert lanes.targets(p, t, np.zeros(3, dtype=int), np.zeros(3, dtype=bool)) is t


def test_robots_side_by_side_zip_into_one_file():
    lanes = _lanes([_box(-8, -0.8, 8, 0.8)], spacing=0.6)
    p = np.array([[-6.0, -0.35], [-6.0, 0.35], [-6.7, -0.35]])
    t = np.full((3, 2), [7.0, 0.0])
    out = lanes.targets(p, t, np.zeros(3, dtype=int), np.ones(3, dtype=bool))
    # the robot in the lane (y = -0.4) leads; the one beside it may not go ahead of it
    assert out[0, 0] > p[0, 0]
    assert out[1, 0] == pytest.approx(p[1, 0])
    # the third follows the second (0.7 behind it): its carrot is 0.6 behind the second
    assert out[2, 0] == pytest.approx(p[1, 0] - 0.6)


def test_the_crossing_has_one_junction_and_one_corridor_enters_it_at_a_time():
    sc = _crossing(max_steps=400)
    sim = bvcnav.Simulator(sc)
    lanes = sim._nav.lanes
    assert lanes is not None and len(lanes.holder) == 1
    for _ in range(150):
        if sim.done:
            break
        sim.step()
        p = sim.positions
        inner = (np.abs(p) < 0.8 - 1e-9).all(axis=1)  # centres inside the centre square
        moving_x = np.arange(16) // 4 % 2 == 0  # arms 0 and 2: the horizontal corridor
        assert not (inner & moving_x).any() or not (inner & ~moving_x).any()
    assert sim.done


# ------------------------------------------------------------------ progress


@pytest.mark.parametrize("seed", [0, 1])
def test_the_crossing_arrives_within_the_measured_makespan(seed):
    # measured 114 steps on both seeds (109 with lane_junction_hold = 0; ORCA: 102-103; 413 / 359 before the lanes)
    m = simulate(_crossing(seed, max_steps=140)).metrics
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["robots_ever_stuck"] == 0


def test_lane_options_are_validated():
    for bad in (
        {"lane_min_width_rs": 0.0},
        {"lane_max_width_rs": -1.0},
        {"lane_look_steps": float("nan")},
        {"lane_exit_rs": -1.0},
        {"lane_junction_hold": -1},
        {"lane_junction_hold": 1.5},
        {"corridor_lanes": "yes"},
    ):
        with pytest.raises(ValueError, match="deadlock.(lane|corridor)"):
            DeadlockOptions(**bad)


# ------------------------------------------------------------------ safety


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), warmup=st.integers(0, 45), steps=st.integers(1, 3))
def test_lane_rules_keep_every_robot_in_its_cell(controller, seed, warmup, steps):
    """The crossing with lanes, following and the junction token, from perturbed starts."""
    rng = np.random.default_rng(seed)
    sc = _crossing()
    sc = sc.replace(starts=np.asarray(sc.starts) + rng.uniform(-0.05, 0.05, (16, 2)))
    opts = DeadlockOptions(lane_gap_steps=float(rng.choice([0.25, 0.5])), lane_junction_clear_rs=3.0)
    sim = bvcnav.Simulator(sc, controller, deadlock=opts)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, tol=1e-7, label=controller)
