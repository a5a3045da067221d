"""Single-file queues at one-lane passage mouths (``passage_queue``).

Geometry: the queue slots of each side form a file along the approach,
``2 r_s + max_speed dt`` apart, clear of the exit strip. Rule: at most one
admitted robot per passage is on its way to the staging point on the axis,
only one direction is admitted at a time, and an admitted robot aims at the
staging point until it is in line with the passage. Progress: six each way
through a region corridor one robot wide finish within a measured step bound
(100 and 105 steps on seeds 0 and 1; 321 and 152 without the queue). Safety:
targets only, so every step of geometric, mpc and orca+shield lands inside
the cell it started in and pairs stay >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario
from bvcnav.navigation.passage_queue import LANE_RS

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "orca+shield") if c in bvcnav.available_controllers()]
#: Steps for six each way (measured 100 / 105 on seeds 0 / 1), with margin.
SIX_EACH_WAY_STEPS = 160


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _region_door(k, starts=None, seed=None, max_steps=3000):
    """Two 6 m rooms and a corridor 3 r_s wide and 1 m long, all regions; ``k`` robots each way."""
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -3.5), ys])
    east = np.column_stack([np.full(k, 3.5), ys])
    if starts is None:
        starts = np.concatenate([west, east])
        if seed is not None:
            starts = starts + np.random.default_rng(seed).uniform(-0.01, 0.01, starts.shape)
    w = 3 * RS
    return Scenario(
        name=f"region_door_{k}",
        starts=starts,
        goals=np.concatenate([east, west]),
        safety_radius=RS,
        max_steps=max_steps,
        regions=(_box(-6.5, -3, -0.5, 3), _box(-1.0, -w / 2, 1.0, w / 2), _box(0.5, -3, 6.5, 3)),
    )


def test_queue_slots_are_a_file_along_the_approach_clear_of_the_exit_strip():
    sim = bvcnav.Simulator(_region_door(1))
    rule = sim._nav.passages
    assert rule.queue
    p = rule.passages[0]
    step = sim.scenario.max_speed * sim.scenario.dt
    opt = DeadlockOptions()
    for d in (1, -1):
        slots = rule._slots[0][d]
        along = -d * ((slots - p.center) @ p.u) - p.half_length  # distance back from the mouth
        lateral = (slots - p.center) @ (-d * p.n)  # to the right of the approaching robot
        first = np.isclose(lateral, p.width / 2 + opt.passage_queue_side_rs * RS)
        assert first[:3].all()  # the head of the queue starts the first file
        # the first slot passage_park_rs behind the mouth; with passage_queue_sight a lane along the wall
        # face (navigation.passage_queue.LANE_RS)
        back = opt.passage_park_rs * RS
        if opt.passage_queue_sight:
            back = max(back, LANE_RS * RS + step)
        np.testing.assert_allclose(along[first][0], back)
        np.testing.assert_allclose(np.diff(along[first]), 2 * RS + opt.passage_queue_gap_steps * step)
        assert (np.abs(lateral) >= p.width / 2 + RS - 1e-9).all()  # clear of the exit strip
        stage = rule._stage[0, (1 - d) // 2]
        assert abs((stage - p.center) @ p.n) < 1e-9  # on the axis
        np.testing.assert_allclose(-d * ((stage - p.center) @ p.u) - p.half_length, opt.passage_stage_rs * RS)


def test_one_robot_leaves_the_file_at_a_time_and_admitted_robots_aim_at_the_staging_point():
    sim = bvcnav.Simulator(_region_door(4, seed=0, max_steps=600))
    rule = sim._nav.passages
    batch_seen = 0
    while not sim.done:
        sim.step()
        mine = rule.admitted == 0
        assert len(np.unique(rule.direction[mine])) <= 1  # one direction at a time
        staging = rule.staging
        assert staging.sum() <= 1
        targets = sim._nav.targets(sim.positions)
        for i in np.flatnonzero(staging):
            np.testing.assert_allclose(targets[i], rule._stage[0, (1 - rule.direction[i]) // 2])
        w = rule.waiting >= 0
        np.testing.assert_allclose(targets[w], rule.slot[w])
        batch_seen = max(batch_seen, int(mine.sum()))
    assert sim.result().metrics["success"]
    assert batch_seen >= 2  # a turn admits a file, not a single robot


@pytest.mark.parametrize("seed", [0, 1])
def test_six_each_way_cross_a_region_corridor_within_the_measured_bound(seed):
    res = bvcnav.simulate(_region_door(6, seed=seed, max_steps=SIX_EACH_WAY_STEPS))
    m = res.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9
    assert m["workspace_violations"] == 0


@pytest.mark.parametrize(
    "bad",
    [
        {"passage_stage_rs": -1.0},
        {"passage_queue_gap_steps": float("nan")},
        {"passage_queue_side_rs": -0.5},
        {"passage_queue_batch": -1},
        {"passage_queue_batch": 1.5},
        {"passage_queue": "yes"},
    ],
)
def test_queue_options_are_validated(bad):
    with pytest.raises(ValueError, match="deadlock.passage_"):
        DeadlockOptions(**bad)


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    k=st.integers(1, 4),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 40),
    steps=st.integers(1, 3),
    batch=st.sampled_from([0, 1, 2]),
)
def test_queue_keeps_every_robot_in_its_cell(controller, k, seed, warmup, steps, batch):
    """Robots near both mouths: queueing, staging, crossing; every step stays in its cell."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(1.0, 2.8, 2 * k) * np.repeat([-1.0, 1.0], k)
    starts = np.column_stack([x, rng.uniform(-2.5, 2.5, 2 * k)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(
        _region_door(k, starts=starts), controller, deadlock=DeadlockOptions(passage_queue_batch=batch)
    )
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)
