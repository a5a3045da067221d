"""The junction token is handed over after ``lane_junction_hold`` steps (corridor lanes).

Progress: at a 4-way cross of two corridors with traffic on both axes, the corridor
holding the junction used to keep it while it had claimants, so one axis drained while
the other waited; handing it over after 15 steps (the default) lets both flow. Safety:
targets only; every step of the run stays collision-free and inside the corridors, and
through hand-overs every step of geometric, MPC and iLQR stays inside its cell (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator, simulate

from .stepchecks import assert_steps_stay_in_cells


def _cross(per_arm: int, width: float, seed: int = 0, rs: float = 0.3) -> Scenario:
    """Two bars ``width`` wide crossing at the origin; robots in one file per arm go straight across."""
    rng = np.random.default_rng(seed)
    h, arm = width / 2, 23.0
    bars = [[[-arm, -h], [arm, -h], [arm, h], [-arm, h]], [[-h, -arm], [h, -arm], [h, arm], [-h, arm]]]
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    starts = [d * (5.0 + 1.5 * k) + rng.uniform(-0.05, 0.05, 2) for d in dirs for k in range(per_arm)]
    goals = [-d * (5.0 + 1.5 * k) for d in dirs for k in range(per_arm)]
    return Scenario(
        name="cross", starts=np.array(starts), goals=np.array(goals), dt=0.2, safety_radius=rs,
        max_speed=1.0, regions=bars, erode=True, max_steps=1500,
    )  # fmt: skip


def test_handing_the_junction_over_lets_both_axes_flow():
    sc = _cross(8, 2.4)  # 32 robots, one file per arm
    now = simulate(sc)  # lane_junction_hold = 15
    before = simulate(sc, deadlock={"lane_junction_hold": 0})
    for res in (now, before):
        assert res.metrics["collisions"] == 0 and res.metrics["workspace_violations"] == 0
    assert now.metrics["success"]
    assert now.metrics["steps"] <= 0.9 * before.metrics["steps"]  # measured: 216 vs 269 steps (seeds 0-3)


@pytest.mark.parametrize("controller", ["geometric", "mpc", "ilqr"])
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**16), hold=st.sampled_from([3, 15]), steps=st.integers(40, 70))
def test_the_hand_over_keeps_every_robot_in_its_cell(controller, seed, hold, steps):
    """Safety (Zhou et al. 2017, Theorem 1): the token only moves targets, so through hand-overs every
    step of geometric, MPC and iLQR ends inside the cell it started in and keeps pairs >= 2 r_s."""
    sc = _cross(4, 2.4, seed=seed)  # 16 robots, one file per arm, corridors 8 r_s wide
    sim = Simulator(sc, controller, deadlock={"lane_junction_hold": hold})
    lanes = sim._nav.lanes
    assert lanes is not None and len(lanes.holder) == 1
    holders = set()
    for _ in range(steps):
        assert_steps_stay_in_cells(sim, 1, sc.safety_radius, label=(controller, seed, hold))
        holders.add(int(lanes.holder[0]))
    assert {0, 1} <= holders  # both corridors held the junction: the token was handed over
