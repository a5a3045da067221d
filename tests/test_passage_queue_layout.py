"""Queue files that never block their own head (:mod:`bvcnav.navigation.passage_queue`).

A room of 30 robots leaves through one exit 4 r_s wide (one lane), the room
given as regions (room | door | outside) or as four wall slabs in the open
plane. Layout: every slot is free, in sight of the approach on the axis (no
slot behind the room's back wall), at least ``4 r_s + step`` behind the mouth
(a lane along the wall face), and the head's way to the staging point and
every move up one slot pass no other slot. Scope: only a mouth whose
approach has room for a file gets this layout (``has_room``); a mouth whose
approach is a corridor keeps the plain file and first-come admission.
Progress: both rooms empty within a measured bound (see ``EVAC_STEPS``) by
default. Safety: targets only, so geometric, mpc and ilqr steps land in
their cells (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import DeadlockOptions, Scenario
from bvcnav.navigation.passage_queue import LANE_RS, ROOM_SLOTS, has_room, in_sight, queue_file

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
ROOM = 6.0
#: Steps for the 30-robot rooms to empty (measured 181 regions / 235 open plane, geometric), with margin.
EVAC_STEPS = 300
SIGHT = {"passage_queue_sight": True}  # the layout under test (the default)
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _crowd(n, rng):
    """``n`` starts on a jittered grid ``2.2 r_s`` apart in the room, goals on a grid outside, both in y order."""
    g = np.arange(0.5, ROOM - 0.5 + 1e-9, 0.9)
    starts = np.array([(x, y) for y in g for x in g])[:n] + rng.uniform(-0.02, 0.02, (n, 2))
    gy = np.linspace(0.3, ROOM - 0.3, 6)
    goals = np.array([(x, y) for y in gy for x in np.arange(ROOM + 1.5, ROOM + 1.5 + 5 * 0.9, 0.9)])[:n]
    return starts[np.argsort(starts[:, 1], kind="stable")], goals[np.argsort(goals[:, 1], kind="stable")]


def _evac_regions(n=30, exit_rs=4.0, starts=None, seed=0):
    """The room as regions: room | door region ``exit_rs r_s`` wide | outside."""
    w = exit_rs * RS
    s, g = _crowd(n, np.random.default_rng(seed))
    regions = (
        _box(0.0, 0.0, ROOM, ROOM),
        _box(ROOM - 0.6, ROOM / 2 - w / 2, ROOM + 0.9, ROOM / 2 + w / 2),
        _box(ROOM + 0.3, 0.0, 2 * ROOM + 0.3, ROOM),
    )
    return Scenario(
        name="evac_regions", starts=s if starts is None else starts, goals=g, regions=regions, erode=True,
        safety_radius=RS, max_steps=1000,
    )  # fmt: skip


def _evac_open(n=30, exit_rs=4.0, starts=None, seed=0):
    """A closed room of four wall slabs 0.3 m thick in the open plane, the exit in its east wall."""
    w, t, cy = exit_rs * RS, 0.3, ROOM / 2
    s, g = _crowd(n, np.random.default_rng(seed))
    walls = (
        _box(ROOM, -t, ROOM + t, cy - w / 2),
        _box(ROOM, cy + w / 2, ROOM + t, ROOM + t),
        _box(-t, -t, ROOM, 0.0),
        _box(-t, ROOM, ROOM, ROOM + t),
        _box(-t, 0.0, 0.0, ROOM),
    )
    return Scenario(
        name="evac_open", starts=s if starts is None else starts, goals=g, obstacles=walls, safety_radius=RS,
        max_steps=1000,
    )  # fmt: skip


def _room_to_corridor(n=6, corridor_rs=5.3):
    """The room's exit (4 r_s) opens into a corridor ``corridor_rs r_s`` wide (Menge's maze: 5.3), not a room."""
    w, c = 4.0 * RS, corridor_rs * RS
    regions = (
        _box(0.0, 0.0, ROOM, ROOM),
        _box(ROOM - 0.6, ROOM / 2 - w / 2, ROOM + 0.9, ROOM / 2 + w / 2),
        _box(ROOM + 0.3, ROOM / 2 - c / 2, ROOM + 8.0, ROOM / 2 + c / 2),
    )
    s, _ = _crowd(n, np.random.default_rng(0))
    goals = np.column_stack([ROOM + 7.5 - 0.6 * np.arange(n), np.full(n, ROOM / 2)])
    return Scenario(name="room_to_corridor", starts=s, goals=goals, regions=regions, erode=True, safety_radius=RS,
                    max_steps=1000)  # fmt: skip


def _segment_clearance(a, b, pts):
    """(K,) distance from each of ``pts (K, 2)`` to the segment ``a -> b``, m."""
    ab = b - a
    t = np.clip((pts - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.hypot(*(pts - a - t[:, None] * ab).T)


@pytest.mark.parametrize("build", [_evac_regions, _evac_open])
def test_every_slot_is_reachable_on_the_approach_side_and_leaves_the_head_its_way(build):
    sim = bvcnav.Simulator(build(), deadlock=SIGHT)
    rule = sim._nav.passages
    assert rule is not None and rule.queue
    step = sim.scenario.max_speed * sim.scenario.dt
    (p,) = [p for p in rule.passages if abs(p.center[1] - ROOM / 2) < 0.1]
    q = rule.passages.index(p)
    d = 1  # out of the room, along +x
    slots = rule._slots[q][d]
    assert len(slots) >= 30  # room for the whole crowd
    assert rule._free(slots).all()
    # in the room (not through its back wall), behind the mouth by the wall-face lane
    assert (slots[:, 0] > 0).all() and (slots[:, 1] > 0).all() and (slots[:, 1] < ROOM).all()
    along = -d * ((slots - p.center) @ p.u) - p.half_length
    assert (along >= LANE_RS * RS + step - 1e-9).all()
    # in sight of the axis at the first row's depth: reached without crossing a wall
    origin = p.center - d * (p.half_length + along.min()) * p.u
    assert in_sight(origin, slots, rule._free, 0.25 * RS).all()
    # clear of the exit strip
    assert (np.abs((slots - p.center) @ p.n) >= p.width / 2 + RS - 1e-9).all()
    # the head's way to the staging point passes no other slot (2 r_s)
    stage = rule._stage[q, 0]
    assert (_segment_clearance(slots[0], stage, slots[1:]) >= 2 * RS - 1e-9).all()
    # moving up one slot along a file: to the neighbour 2 r_s + step ahead, passing no other slot
    pitch = 2 * RS + step
    lateral = (slots - p.center) @ p.n
    for k in np.flatnonzero(np.isclose(lateral[1:], lateral[:-1])) + 1:
        np.testing.assert_allclose(np.hypot(*(slots[k] - slots[k - 1])), pitch)
        others = np.delete(slots, [k - 1, k], axis=0)
        assert (_segment_clearance(slots[k], slots[k - 1], others) >= 2 * RS - 1e-9).all()


def test_only_a_mouth_with_room_for_a_file_gets_the_sight_layout():
    """Room side: files in sight (every slot in the room); corridor side: the plain file, first come first."""
    sim = bvcnav.Simulator(_room_to_corridor())
    rule = sim._nav.passages
    assert rule is not None and rule.queue
    (q,) = [k for k, p in enumerate(rule.passages) if abs(p.center[1] - ROOM / 2) < 0.1]
    p = rule.passages[q]
    d_room = int(np.sign(p.u[0]))  # direction of the robots leaving the room (+x)
    k_room = (1 - d_room) // 2
    assert rule._sight[q, k_room] and not rule._sight[q, 1 - k_room]
    assert has_room(rule._slots[q][d_room]) and (rule._slots[q][d_room][:, 0] < ROOM).all()
    plain = rule._plain_queue(p, DeadlockOptions().passage_park_rs * RS, rule.step, RS, rule._free)
    np.testing.assert_array_equal(rule._slots[q][-d_room], plain[-d_room])
    assert not has_room(np.zeros((ROOM_SLOTS - 1, 2))) and has_room(np.zeros((ROOM_SLOTS, 2)))


def test_a_corridor_maze_keeps_the_plain_files_everywhere():
    """Two 1 m corridors (5.3 r_s at r_s 0.19) joined by a one-lane door: no mouth has room for a file, so
    the run is the plain file's, step for step, and every robot arrives."""
    rs, c, w = 0.19, 1.0, 0.6
    regions = (
        _box(0.0, 0.0, 6.0, c),
        _box(5.5, c / 2 - w / 2, 7.0, c / 2 + w / 2),
        _box(6.5, 0.0, 12.5, c),
    )
    starts = np.array([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5]])
    goals = np.array([[10.0, 0.5], [11.0, 0.5], [12.0, 0.5]])
    sc = Scenario(name="corridors", starts=starts, goals=goals, regions=regions, erode=True, safety_radius=rs,
                  max_steps=400)  # fmt: skip
    rule = bvcnav.Simulator(sc)._nav.passages
    assert rule is not None and rule.passages and rule.queue
    assert not rule._sight.any()
    res = bvcnav.simulate(sc, "geometric")
    plain = bvcnav.simulate(sc, "geometric", deadlock={"passage_queue_sight": False})
    assert res.metrics["success"] and res.metrics["min_distance"] >= 2 * rs - 1e-9
    np.testing.assert_array_equal(res.positions, plain.positions)


def test_a_file_ends_at_a_wall_and_a_mouth_with_no_slot_in_sight_gets_none():
    """Slots out of sight end their file; a side with none at all gets an empty file."""
    c, u, n = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.0])
    step = 0.2

    def behind_wall(x0):  # free space: x > x0 (a wall at x0 behind the approach)
        return lambda pts: np.asarray(pts, dtype=float).reshape(-1, 2)[:, 0] > x0

    args = (c, u, n, 0.8, 0.1, 1, RS, step, 3 * RS, step, RS, c - 0.4 * u)
    free_all = queue_file(*args)
    near = queue_file(*args, free=behind_wall(-2.5))
    assert 0 < len(near) < len(free_all)
    assert (near[:, 0] > -2.5).all()
    assert len(queue_file(*args, free=behind_wall(-1.0))) == 0  # the first slots are 1.1 m back


@pytest.mark.parametrize("build", [_evac_regions, _evac_open])
def test_thirty_leave_a_room_through_a_one_lane_exit_within_the_measured_bound(build):
    res = bvcnav.simulate(build(), "geometric", max_steps=EVAC_STEPS)  # the default layout
    assert res.metrics["reached"] == 30, res.metrics["reached"]
    assert res.metrics["collisions"] == 0
    assert res.metrics["min_distance"] >= 2 * RS - 1e-9


@pytest.mark.parametrize("controller", CONTROLLERS)
@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    open_plane=st.booleans(),
    n=st.integers(4, 12),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 40),
    steps=st.integers(1, 3),
)
def test_queue_files_keep_every_robot_in_its_cell(controller, open_plane, n, seed, warmup, steps):
    """Robots in the room's half next to the exit queue and leave; every step stays in its cell."""
    rng = np.random.default_rng(seed)
    starts = np.column_stack([rng.uniform(3.5, 5.6, n), rng.uniform(0.5, 5.5, n)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sc = (_evac_open if open_plane else _evac_regions)(n, starts=starts)
    sim = bvcnav.Simulator(sc, controller, deadlock=SIGHT)
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label=controller)
