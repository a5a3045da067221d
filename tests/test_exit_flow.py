"""Flow through a bottleneck exit (:func:`.passage_queue.head_follows`, :func:`.passage_admission.narrow_approach`).

Rule: the head of a queue file in sight of a room leaves for the staging point once it is a file's pitch
(``2 r_s + step``) further from it than every robot admitted before it that is still on its way there,
not only once they have reached it; a one-way file is admitted whole at an exit two robots wide
(``6 r_s``) whose approach narrows to the mouth (a funnel); at a door in a flat wall as many robots
walk to the staging point at once as files fit abreast (two at ``6 r_s``, one below).
Progress: a room of 30 through an exit 5 r_s wide and a funnel of 24 through one 6 r_s wide empty
within measured bounds. Safety: targets only, so every step lands in its cell and pairs stay
>= 2 r_s (hypothesis).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import bvcnav
from bvcnav import Scenario
from bvcnav.navigation.passage_admission import files_abreast, narrow_approach
from bvcnav.navigation.passage_queue import LANE_RS, head_follows

from .stepchecks import assert_steps_stay_in_cells
from .stepchecks import min_pair as _min_pair

RS = 0.2
STEP = 0.2  # max_speed dt at the defaults (1 m/s, 0.2 s)
#: Steps for 30 robots to leave the 5 r_s room (measured 154; 177 when the head waits for the staging point).
ROOM_STEPS = 190
#: Steps for 24 robots to leave the funnel (measured 140; 223 one at a time) and the flat-walled door (148; 156 one at
#: a time).
FUNNEL_STEPS = 180


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _room(n=30, exit_rs=5.0, starts=None, seed=0):
    """A 6 m room as regions (room | door ``exit_rs r_s`` wide | outside), ``n`` robots, goals outside."""
    room, w = 6.0, exit_rs * RS
    rng = np.random.default_rng(seed)
    g = np.arange(0.5, room - 0.5 + 1e-9, 0.9)
    s = np.array([(x, y) for y in g for x in g])[:n] + rng.uniform(-0.02, 0.02, (n, 2))
    goals = np.array([(x, y) for y in np.linspace(0.3, room - 0.3, 6) for x in room + 1.5 + 0.9 * np.arange(5)])[:n]
    regions = (
        _box(0.0, 0.0, room, room),
        _box(room - 0.6, room / 2 - w / 2, room + 0.9, room / 2 + w / 2),
        _box(room + 0.3, 0.0, 2 * room + 0.3, room),
    )
    s = s[np.argsort(s[:, 1], kind="stable")] if starts is None else starts
    goals = goals[np.argsort(goals[:, 1], kind="stable")]
    return Scenario(name="exit_room", starts=s, goals=goals, regions=regions, erode=True, safety_radius=RS,
                    max_steps=1000)  # fmt: skip


def _funnel(n=24, flat=False):
    """A 16 x 8 m hall whose east side narrows in a V (or ends in a flat wall) to one exit 6 r_s wide."""
    w = 6.0 * RS
    if flat:
        walls = (_box(8.0, 4.0 + w / 2, 8.3, 8.0), _box(8.0, 0.0, 8.3, 4.0 - w / 2))
    else:
        walls = (
            np.array([[5.0, 8.0], [8.0, 4.0 + w / 2], [8.3, 4.0 + w / 2], [8.3, 8.0]]),
            np.array([[5.0, 0.0], [8.3, 0.0], [8.3, 4.0 - w / 2], [8.0, 4.0 - w / 2]]),
        )
    ys = np.arange(0.5, 7.6, 0.45)
    s = np.array([(x, y) for y in ys for x in np.arange(0.5, 4.6, 0.45)])[:n]
    g = np.array([(x, y) for y in ys for x in np.arange(10.0, 15.6, 0.45)])[:n]
    return Scenario(name="funnel", starts=s[np.argsort(s[:, 1], kind="stable")],
                    goals=g[np.argsort(g[:, 1], kind="stable")], workspace=_box(0.0, 0.0, 16.0, 8.0),
                    obstacles=walls, erode=True, safety_radius=RS, max_steps=1000)  # fmt: skip


@settings(max_examples=50, deadline=None)
@given(
    head=st.floats(0.0, 5.0),
    ahead=st.lists(st.floats(0.0, 5.0), max_size=4),
    lead=st.floats(0.0, 4.0),
)
def test_the_head_follows_a_pitch_behind_every_robot_still_walking_to_the_staging_point(head, ahead, lead):
    go = head_follows(head, np.array(ahead, dtype=np.float32), RS, STEP, lead)
    assert go == all(head >= a + lead * RS + STEP for a in ahead)
    assert head_follows(head, [], RS, STEP)  # nobody ahead: the plain rule (the head goes)


def test_files_abreast_counts_one_file_per_two_rs_of_free_width():
    assert [files_abreast(k * RS, RS) for k in (3, 4, 5, 6, 7, 8)] == [1, 1, 1, 2, 2, 3]
    assert files_abreast(6 * 0.19, 0.19) == 2  # to rounding


def test_a_funnel_approach_is_narrow_and_a_flat_wall_is_not():
    for flat in (False, True):
        rule = bvcnav.Simulator(_funnel(flat=flat))._nav.passages
        p = rule.passages[0]
        room_side = 1 if p.u[0] > 0 else -1  # the hall is west of the exit
        args = (p.center, p.u, p.n, p.width, p.half_length)
        assert narrow_approach(*args, room_side, RS, STEP, rule._free) is not flat
        assert not narrow_approach(*args, -room_side, RS, STEP, rule._free)  # the open goal area
        assert not narrow_approach(*args, room_side, RS, STEP, None)  # no walls: nothing narrows
        assert rule._narrow[0, (1 - room_side) // 2] is np.bool_(not flat)
    assert LANE_RS * RS + STEP > 2 * RS  # the test depth lies beyond a parking centre's wall clearance


def test_thirty_leave_a_room_through_a_five_rs_exit_within_the_measured_bound():
    sim = bvcnav.Simulator(_room())
    rule = sim._nav.passages
    assert rule.queue and rule._sight[0].all()
    most = 0
    for _ in range(ROOM_STEPS):
        sim.step()
        most = max(most, int(rule.staging.sum()))
        if sim.done:
            break
    m = sim.result().metrics
    assert m["reached"] == 30, m["reached"]
    assert m["collisions"] == 0 and m["min_distance"] >= 2 * RS - 1e-9
    assert most >= 2  # heads left while the robot before them still walked to the staging point


@pytest.mark.parametrize("flat", [False, True])
def test_a_funnel_admits_the_file_whole_and_a_flat_wall_one_per_file_abreast(flat):
    sim = bvcnav.Simulator(_funnel(flat=flat))
    rule = sim._nav.passages
    most = 0
    for _ in range(FUNNEL_STEPS):
        sim.step()
        most = max(most, int(((rule.admitted == 0) & ~rule.staged).sum()))
        if sim.done:
            break
    m = sim.result().metrics
    assert m["reached"] == 24, m["reached"]
    assert m["collisions"] == 0 and m["min_distance"] >= 2 * RS - 1e-9
    assert (most == files_abreast(6 * RS, RS) == 2) if flat else (most >= 3)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(
    funnel=st.booleans(),
    n=st.integers(4, 12),
    seed=st.integers(0, 2**16),
    warmup=st.integers(0, 40),
    steps=st.integers(1, 3),
)
def test_exit_flow_keeps_every_robot_in_its_cell(funnel, n, seed, warmup, steps):
    """Robots near the exit (a 5 r_s room door, or a funnel exit) leave; every step stays in its cell."""
    rng = np.random.default_rng(seed)
    if funnel:
        starts = np.column_stack([rng.uniform(3.0, 5.5, n), rng.uniform(2.5, 5.5, n)])
    else:
        starts = np.column_stack([rng.uniform(3.5, 5.6, n), rng.uniform(0.5, 5.5, n)])
    assume(_min_pair(starts) >= 2 * RS + 1e-3)
    sc = _funnel(n) if funnel else _room(n, starts=starts)
    if funnel:
        sc = Scenario(name="funnel", starts=starts, goals=sc.goals, workspace=sc.workspace, obstacles=sc.obstacles,
                      erode=True, safety_radius=RS, max_steps=1000)  # fmt: skip
    sim = bvcnav.Simulator(sc, "geometric")
    for _ in range(warmup):
        sim.step()
    assert_steps_stay_in_cells(sim, steps, RS, label="funnel" if funnel else "room")
