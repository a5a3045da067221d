"""Measured positions that break the cells' assumptions, and robots that leave before arriving.

A robot measured outside its cell (inside an obstacle, or overlapping another)
recovers towards its cell no faster than its speed allows, with a warning;
a robot removed from the run before it arrived ends ``removed`` and does not
count against ``success``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Simulator
from bvcnav.io import save_result

RS, V, DT = 0.2, 1.0, 0.2
SQUARE = [[-0.8, -0.8], [0.8, -0.8], [0.8, 0.8], [-0.8, 0.8]]


def _swap_around_a_square(n: int = 8) -> bvcnav.Scenario:
    """``n`` robots on a ring of radius 3 m around a square obstacle, to their antipodes."""
    a = 2 * np.pi * np.arange(n) / n
    starts = 3.0 * np.column_stack([np.cos(a), np.sin(a)])
    return bvcnav.Scenario(
        name="square_swap",
        starts=starts,
        goals=-starts,
        safety_radius=RS,
        max_speed=V,
        dt=DT,
        obstacles=[SQUARE],
        workspace=[[-5, -5], [5, -5], [5, 5], [-5, 5]],
        max_steps=300,
    )


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    controller=st.sampled_from(["geometric", "mpc", "ilqr"]),
    inside=st.tuples(st.floats(-0.75, 0.75), st.floats(-0.75, 0.75)),
    overlap=st.floats(0.0, 1.9 * RS),
    steps=st.integers(1, 4),
)
def test_robots_measured_outside_their_cells_move_no_faster_than_their_speed(controller, inside, overlap, steps):
    sim = Simulator(_swap_around_a_square(), controller)
    for _ in range(steps):
        sim.step()
    p = np.array(sim.positions)
    p[0] = inside  # in the obstacle
    p[2] = p[1] + [overlap, 0.0]  # closer than 2 r_s to robot 1
    with pytest.warns(RuntimeWarning, match="positions:"):
        nxt = np.array(sim.step(p))
    assert np.linalg.norm(nxt - p, axis=1).max() <= V * DT * (1 + 1e-9)


def test_a_robot_measured_in_an_obstacle_walks_out_at_full_speed():
    sim = Simulator(_swap_around_a_square(), "geometric")
    p = np.array(sim.positions)
    p[0] = [0.5, 0.0]  # 0.3 m deep in the square; its cell begins r_s beyond the edge, 0.5 m away
    with pytest.warns(RuntimeWarning, match="1 robot"):
        sim.step(p)
    path = [p[0], np.array(sim.positions[0])]
    for _ in range(3):
        path.append(np.array(sim.step()[0]))
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= V * DT * (1 + 1e-9)
    assert np.abs(path[-1]).max() >= 0.8 + RS - 1e-9  # out of the obstacle and its margin after 4 steps


def test_safe_measured_positions_give_no_warning():
    sim = Simulator(_swap_around_a_square(), "geometric")
    sim.step()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sim.step(np.array(sim.positions) + 1e-3)
    assert sim.result().metrics["collisions"] == 0


def test_robots_removed_before_arriving_end_removed_and_the_run_can_succeed(tmp_path):
    sim = Simulator(_swap_around_a_square(), "geometric")
    for _ in range(5):
        sim.step()
    assert sim.status[3] != "reached"
    sim.remove_robots([3, 5])
    res = sim.run()
    assert sim.done
    assert res.status[3] == res.status[5] == "removed"
    assert (np.delete(res.status, [3, 5]) == "reached").all()
    m = res.metrics
    assert m["success"] and m["removed"] == 2 and m["reached"] == 6 and m["timed_out"] == 0
    assert m["makespan_s"] == pytest.approx(res.steps * DT)
    save_result(res, tmp_path)
    with np.load(tmp_path / "trajectory.npz") as saved:
        assert list(saved["status"]) == list(res.status)


def test_a_robot_removed_after_arriving_stays_reached():
    sim = Simulator(_swap_around_a_square(), "geometric")
    res = sim.run()
    assert res.metrics["success"]
    sim2 = Simulator(_swap_around_a_square(), "geometric")
    while sim2.status[0] != "reached":
        sim2.step()
    sim2.remove_robots([0])
    res2 = sim2.run()
    assert res2.status[0] == "reached" and res2.metrics["removed"] == 0 and res2.metrics["success"]
