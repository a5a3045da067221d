"""One-lane doors between wall obstacles in a box workspace (no queue files): throughput rules.

Geometry: the first row of parking slots is ``3 r_s + max_speed dt`` back from the mouth, so a robot
leaving a slot further out passes between the wall and a parked robot. Rule: of the admitted robots of
a door at most one is still on its way into line with the mouth (one robot at a time enters), and one
direction at a time. Progress: doors of a width, depth and robot count the suite does not use, on
seeds not tuned on, finish within a measured bound. Safety: targets only, so every step of geometric,
mpc and ilqr lands inside the cell it started in and pairs stay >= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _door(k, width_rs=3.0, length=1.0, seed=None, starts=None, max_steps=1500):
    """Two 6 m rooms in a box joined by a door ``width_rs`` r_s wide and ``length`` deep (two wall
    obstacles); ``k`` robots each way, 3 m from the door."""
    h, d, w = 3.0, length / 2, width_rs * RS
    ys = (np.arange(k) - (k - 1) / 2) * 0.8
    west = np.column_stack([np.full(k, -d - 3.0), ys])
    east = np.column_stack([np.full(k, d + 3.0), ys])
    if starts is None:
        starts = np.concatenate([west, east])
        if seed is not None:
            starts = starts + np.random.default_rng(seed).uniform(-0.01, 0.01, starts.shape)
    return Scenario(
        name=f"door_{k}",
        starts=starts,
        goals=np.concatenate([east, west]),
        safety_radius=RS,
        max_steps=max_steps,
        workspace=_box(-d - 6.0, -h, d + 6.0, h),
        obstacles=(_box(-d, -h, d, -w / 2), _box(-d, w / 2, d, h)),
    )


def test_parking_row_leaves_a_lane_along_the_wall():
    sim = bvcnav.Simulator(_door(1))
    rule = sim._nav.passages
    assert rule is not None and not rule.queue
    p = rule.passages[0]
    step = sim.scenario.max_speed * sim.scenario.dt
    for d in (1, -1):
        slots = rule._slots[0][d]
        back = -d * ((slots - p.center) @ p.u) - p.half_length  # distance back from the mouth
        assert back.min() >= 3 * RS + step - 1e-9
        assert (np.abs((slots - p.center) @ p.n) >= p.width / 2 + RS - 1e-9).all()  # clear of the exit strip


def test_one_robot_at_a_time_enters_and_one_direction_at_a_time():
    sim = bvcnav.Simulator(_door(4, seed=5, max_steps=400))
    rule = sim._nav.passages
    batch_seen = 0
    while not sim.done and sim.step_count < 400:
        sim.step()
        mine = rule.admitted == 0
        assert len(np.unique(rule.direction[mine])) <= 1
        assert (mine & ~rule.staged).sum() <= 1  # at most one admitted robot not yet in line
        batch_seen = max(batch_seen, int(mine.sum()))
    assert sim.result().metrics["success"]
    assert batch_seen >= 2  # followers enter behind the leader (a turn is a batch)


# (k each way, width r_s, depth m, seed) -> steps: measured 104, 59, 95 with the deck (without it 114, 60,
# 100; before the throughput rules 106, 57, 165); the bound leaves 25 % over the run without the deck
@pytest.mark.parametrize(
    ("k", "width_rs", "length", "seed", "bound"),
    [(3, 2.5, 1.0, 11, 143), (2, 3.5, 0.6, 12, 75), (4, 3.0, 2.0, 13, 125)],
)
def test_doors_the_suite_does_not_use_finish_within_the_measured_bound(k, width_rs, length, seed, bound):
    res = bvcnav.simulate(_door(k, width_rs, length, seed=seed, max_steps=bound))
    m = res.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9
    assert m["workspace_violations"] == 0


@pytest.mark.parametrize("deck", [False, True])
@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    k=st.integers(1, 3),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 40),
    steps=st.integers(1, 3),
)
def test_door_rule_keeps_every_robot_in_its_cell(deck, controller, k, seed, warmup, steps):
    """Robots near both mouths: parking (or heads on deck and moving up to it), entering one at a
    time, batches; every step stays in its cell."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(1.0, 2.8, 2 * k) * np.repeat([-1.0, 1.0], k)
    starts = np.column_stack([x, rng.uniform(-2.5, 2.5, 2 * k)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sim = bvcnav.Simulator(_door(k, starts=starts), controller, deadlock={"passage_door_deck": deck})
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=(controller, deck))


def _with_deck(sc, controller="geometric"):
    """A simulator of ``sc`` with the on-deck head on (``DeadlockOptions.passage_door_deck``)."""
    return bvcnav.Simulator(sc, controller, deadlock={"passage_door_deck": True})


@pytest.mark.parametrize("width_rs", [2.5, 3.0, 3.5])
def test_deck_is_beside_the_exit_strip_and_its_way_clears_the_corner(width_rs):
    """Deck: 2 r_s from robots leaving along the axis (within w/2 - r_s/2); the straight way from the deck
    to the mouth's centre stays r_s off the door's corner."""
    rule = _with_deck(_door(1, width_rs))._nav.passages
    p = rule.passages[0]
    for d in (1, -1):
        deck = rule._deck[0][d]
        assert deck is not None
        lat = abs((deck - p.center) @ p.n)
        assert lat - (p.width / 2 - RS / 2) >= 2 * RS - 1e-9
        mouth = p.center - d * p.half_length * p.u
        corner = mouth + np.sign((deck - p.center) @ p.n) * p.width / 2 * p.n
        e = mouth - deck
        t = np.clip((corner - deck) @ e / (e @ e), 0.0, 1.0)
        assert np.hypot(*(deck + t * e - corner)) >= RS - 1e-9


@pytest.mark.parametrize("width_rs", [2.5, 3.0, 3.5])
def test_parking_slots_keep_a_robot_apart_from_the_deck(width_rs):
    """A robot parked in a slot and one on deck are 2 r_s + max_speed dt apart (neither blocks the other's
    place)."""
    sim = _with_deck(_door(1, width_rs))
    rule = sim._nav.passages
    step = rule.step
    for d in (1, -1):
        gap = np.hypot(*(rule._slots[0][d] - rule._deck[0][d]).T)
        assert gap.min() >= 2 * RS + step - 1e-9


def _check_deck_run(sim, limit):
    """Step ``sim`` to the end; every step: one direction and at most one robot on its way into line; no
    waiter of its side both nearer the staging point (by a step) and within 2 r_s + step of its way there."""
    rule = sim._nav.passages
    while not sim.done and sim.step_count < limit:
        sim.step()
        mine = rule.admitted == 0
        assert len(np.unique(rule.direction[mine])) <= 1
        moving = np.flatnonzero(mine & ~rule.staged)
        assert len(moving) <= 1
        if len(moving):
            a = moving[0]
            x = sim.positions
            stage = rule._stage[0, (1 - rule.direction[a]) // 2]
            w = np.flatnonzero((rule.waiting == 0) & (rule.direction == rule.direction[a]))
            seg = stage - x[a]
            t = np.clip((x[w] - x[a]) @ seg / max(seg @ seg, 1e-12), 0, 1)
            off = np.hypot(*(x[w] - x[a] - t[:, None] * seg).T)
            ahead = np.hypot(*(x[w] - stage).T) + rule.step < np.hypot(*(x[a] - stage))
            assert not (ahead & (off < 2 * RS + rule.step - 1e-9)).any()
    return sim.result().metrics


# measured 83 and 107 steps; the limit leaves 25 %
@pytest.mark.parametrize(("k", "width_rs", "length", "seed", "limit"), [(4, 3.0, 1.0, 5, 104), (6, 3.5, 0.6, 3, 134)])
def test_deck_admits_one_robot_at_a_time_and_nobody_waits_in_its_way(k, width_rs, length, seed, limit):
    m = _check_deck_run(_with_deck(_door(k, width_rs, length, seed=seed, max_steps=limit)), limit)
    assert m["success"], m


# door_w2.5_d0.6_1_s6 (held out): 42 steps without the deck, 69 with the first three deck rules (the waiter
# beside the mouth dropped its place and queued again), 45 now; the bound leaves 20 % over 45
def test_a_waiter_beside_the_mouth_keeps_its_place_until_admitted():
    sim = _with_deck(_door(1, 2.5, 0.6, seed=6, max_steps=54))
    rule = sim._nav.passages
    was = np.zeros(2, dtype=bool)
    while not sim.done and sim.step_count < 54:
        sim.step()
        now = rule.waiting >= 0
        assert not (was & ~now & (rule.admitted < 0)).any()  # left the queue only by admission
        was = now
    assert sim.result().metrics["success"]


# benchmarks/doors_extra.py scenes (k each way, width r_s, depth m, seed) -> steps, without the deck / with the
# deck of round two / now (the default): 122 / 69 / 80, 119 / 122 / 120, 114 / 134 / 101; and the runs the
# round-two deck lost: door_w3.5_d0.6_6_s3 121 / never / 107 (an admitted robot behind one parked in a slot
# overlapping the deck), door_w3_d0.6_6_s3 113 / 187 / 102, door_w2.5_d0.6_5_s5 108 / 136 / 99. The bound
# leaves 20 % over the larger of the runs with and without the deck
@pytest.mark.parametrize(
    ("k", "width_rs", "length", "seed", "bound"),
    [
        (3, 2.5, 1.0, 3, 147),
        (5, 3.5, 1.0, 3, 144),
        (6, 3.0, 0.6, 4, 137),
        (6, 3.5, 0.6, 3, 145),
        (6, 3.0, 0.6, 3, 136),
        (5, 2.5, 0.6, 5, 130),
    ],
)
def test_untuned_doors_of_the_extra_benchmark_finish_within_the_measured_bound(k, width_rs, length, seed, bound):
    res = bvcnav.simulate(_door(k, width_rs, length, seed=seed, max_steps=bound))
    m = res.metrics
    assert m["success"], m
    assert m["collisions"] == 0 and m["min_normalised_distance"] >= 1 - 1e-9


def test_deadlock_option_passage_door_deck_switches_the_deck_on_and_the_run_finishes():
    """``DeadlockOptions.passage_door_deck`` (on by default) reaches the door rule; door_4 (seed 0) arrives
    with it."""
    sc = _door(4, seed=0)
    sim = bvcnav.Simulator(sc)
    assert sim._nav.passages._deck is not None
    assert bvcnav.Simulator(sc, deadlock={"passage_door_deck": False})._nav.passages._deck is None
    res = sim.run()
    assert res.metrics["success"] and res.metrics["collisions"] == 0
