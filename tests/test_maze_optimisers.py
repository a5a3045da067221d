"""Queue-mode hand-over at a one-robot-wide approach (Menge's maze of 1 m corridors, r_s = 0.19 m).

In a corridor one robot wide the queue slots of a passage lie in the approach itself, and two
robots there touch across the whole free width (1 m - 2 r_s = 0.62 m < 4 r_s): a robot admitted
from further back than a robot parked ahead of it can never pass it, under any controller (their
buffered Voronoi cells meet in a point). In Menge's maze that happened with mpc and ilqr: the robot
ahead was still admitted to the previous passage when the one behind requested the next, so the
one behind was admitted first and 18 robots stood in the corridor behind the pair for the rest of
the run (12/30 arrived). Rule: an admitted robot not yet in line hands its admission to a waiter
of its side ahead of it and in its way, in queue mode as on deck. Progress: the waiter ahead is
admitted one update later, and the pair then clears the passage under geometric, mpc and ilqr.
"""

import numpy as np
import pytest

import bvcnav
from bvcnav.navigation.passages import Passage, PassageRule

RS = 0.19
STEP = 1.04 * 0.1  # max_speed dt of the maze
CONTROLLERS = [c for c in ("geometric", "mpc", "ilqr") if c in bvcnav.available_controllers()]
#: Steps for the pair to reach its goals after the hand-over (measured 93 / 91 / 90: geometric, mpc,
#: ilqr), with margin; without the hand-over none arrives in 600 steps (the robots stop at
#: (-1.57, 18.19) and (-1.19, 18.19), as in the maze).
PAIR_STEPS = 130


def _rule():
    # a passage 1 m wide and 4 m deep along +x through the origin (the maze's corridor at (1, 17.5))
    p = Passage(a=(0.0, -0.5), b=(0.0, 0.5), half_length=2.0)
    return PassageRule([p], 2, RS, STEP, queue=True, patience=60)


def _routes(x):
    # both robots come down a corridor west of the mouth, turn into the passage and leave it east
    wp = np.broadcast_to(np.array([[-2.5, 0.0], [5.0, 0.0]]), (len(x), 2, 2)).copy()
    return wp, np.zeros(len(x), dtype=np.int64)


def test_an_admitted_robot_hands_its_admission_to_the_waiter_ahead_of_it_in_queue_mode():
    rule = _rule()
    assert rule.queue
    behind, ahead = 0, 1
    # update 1: only the robot behind is within the request box: it is admitted
    x = np.array([[-2.45, 1.5], [-2.45, 6.0]])
    rule.update(x, *_routes(x))
    assert rule.admitted[behind] == 0 and rule.waiting[ahead] < 0
    # update 2: the other robot has come out ahead of it (nearer the staging point, in its way): it waits,
    # since one robot at a time is admitted before it is in line
    x = np.array([[-2.45, 1.45], [-2.4, 0.75]])
    rule.update(x, *_routes(x))
    assert rule.waiting[ahead] == 0 and rule.admitted[behind] == 0
    # update 3: the admission goes to the robot ahead; the one behind takes its place in the queue
    rule.update(x, *_routes(x))
    assert rule.admitted[ahead] == 0 and rule.waiting[behind] == 0
    assert (rule.token[0], rule.direction[ahead]) == (1, 1)  # the same side keeps the passage
    assert np.isfinite(rule.slot[behind]).all() and np.isnan(rule.slot[ahead]).all()


def test_no_hand_over_to_a_waiter_behind_or_off_the_way():
    rule = _rule()
    x = np.array([[-2.45, 1.5], [-2.45, 6.0]])
    rule.update(x, *_routes(x))
    # the other robot is further from the staging point than the admitted one: it waits, nothing swaps
    x = np.array([[-2.45, 0.9], [-2.45, 2.2]])
    for _ in range(3):
        rule.update(x, *_routes(x))
        assert rule.admitted[0] == 0 and rule.waiting[1] == 0


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _maze_corner():
    """The maze's corner at (-1.5, 17.5): a room (y > 19) above a 1 m corridor x in [-2, -1] that turns
    east along y in [17, 18] (the passage, 4 m deep) and leaves south along x in [3, 4]."""
    walls = (
        _box(-10, 2, -2, 19), _box(-1, 18, 12, 19), _box(-2, 2, 3, 17), _box(4, 2, 12, 18), _box(3, 2, 4, 11),
        _box(-10, 19, -5, 30), _box(2, 19, 12, 30), _box(-5, 25, 2, 30),
    )  # fmt: skip
    return bvcnav.Scenario(
        name="maze_corner",
        # robot 0 on the passage's first queue slot, robot 1 behind it in the corridor
        starts=np.array([[-1.57, 18.19], [-1.33, 19.45]]),
        goals=np.array([[3.5, 13.0], [3.5, 14.0]]),
        dt=0.1,
        safety_radius=RS,
        max_speed=1.04,
        goal_tolerance=0.25,
        max_steps=PAIR_STEPS,
        obstacles=walls,
    )


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_pair_admitted_in_the_wrong_order_clears_the_corner(controller):
    # the corner's 1 m corridor (5.3 r_s) is two-way by default (passage_two_way_rs): keep it one lane
    sim = bvcnav.Simulator(_maze_corner(), controller=controller, deadlock={"passage_two_way_rs": 4.0})
    rule = sim._nav.passages
    q = next(i for i, p in enumerate(rule.passages) if np.allclose(p.center, (1.0, 17.5)))
    d = -1  # both enter from the west mouth (u points west)
    assert rule.queue and np.allclose(rule._slots[q][d][0], (-1.57, 18.19))  # the slot is in the corridor
    # the maze's state at step 470 (ilqr): the robot behind admitted, the one ahead waiting on the slot
    rule.admitted[1], rule.direction[1], rule.staged[1] = q, d, False
    rule.token[q] = rule.last_served[q] = d
    rule.waiting[0], rule.direction[0], rule.joined[0], rule.slot[0] = q, d, 0, rule._slots[q][d][0]
    res = sim.run()
    assert res.metrics["success"], f"{controller}: {sim.positions.round(2).tolist()}"
    assert res.metrics["collisions"] == 0
