"""Re-routing a robot pushed past its door waypoint behind the wall (navigation.reroute).

Scene: a room whose east wall has a door; a robot routed through the door (waypoints: the door's
mouth, then the goal outside) is pushed along the inside of the wall past the mouth point. It sees
the mouth point ``w_0`` but not its goal ``w_1`` (the wall is in between), and it is past ``w_0``
along the leg, so going back a leg would turn it round and the router keeps its leg: the closest
point of its cell to the goal presses it against the wall (seen with mpc: 39 of 40 robots out of a
room in the open plane, the last one pressed there for 2,500 steps).

Progress: a robot standing still there is re-routed after the patience and its new first waypoint
is in sight (before: it never was); one still moving there (sliding along the wall in a crowd) is
not.
Safety: every step of geometric, mpc and ilqr from such places keeps each robot in its buffered
Voronoi cell and every pair >= 2 r_s apart (hypothesis).
"""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator
from bvcnav.navigation.reroute import STILL_STEPS, Rerouter, hidden_waypoints
from bvcnav.navigation.routing import Router

from .stepchecks import assert_steps_stay_in_cells, min_pair

RS = 0.2
ROOM = 6.0  # a closed room [0, 6]^2 in the open plane; a door 1 m wide in its east wall at y = 3
WALLS = [
    [[6.0, -0.3], [6.3, -0.3], [6.3, 2.5], [6.0, 2.5]],
    [[6.0, 3.5], [6.3, 3.5], [6.3, 6.3], [6.0, 6.3]],
    [[-0.3, -0.3], [6.0, -0.3], [6.0, 0.0], [-0.3, 0.0]],
    [[-0.3, 6.0], [6.0, 6.0], [6.0, 6.3], [-0.3, 6.3]],
    [[-0.3, 0.0], [0.0, 0.0], [0.0, 6.0], [-0.3, 6.0]],
]
GOAL = [14.0, 2.8]


def _room(starts, goals, max_steps: int = 300) -> Scenario:
    return Scenario(
        name="room_door", starts=starts, goals=goals, safety_radius=RS, obstacles=WALLS, max_steps=max_steps
    )


def _pushed_past(router: Router) -> np.ndarray:
    """A point on the inside of the east wall, past the mouth point along the leg to the goal."""
    w0, w1 = router._wp[0, 0], router._wp[0, 1]
    u = (w1 - w0) / np.linalg.norm(w1 - w0)
    p = np.array([6.0 - RS, 1.8])
    assert np.dot(p - w0, u) > 0  # past w0 along its leg
    return p[None]


def test_a_still_robot_past_its_door_waypoint_behind_the_wall_is_rerouted():
    sc = _room([[3.0, 1.0]], [GOAL])
    r = Router(sc)
    assert len(r.routes[0]) == 2  # the mouth, then the goal
    r.leg[0] = 1  # it switched to the goal at the mouth
    p = _pushed_past(r)
    past = np.zeros(1, dtype=bool)
    assert hidden_waypoints(r, p, None, past)[0] and past[0]
    rr = Rerouter(1, patience=3)
    for _ in range(2):
        assert len(rr.update(r, p, [True])) == 0
    assert list(rr.update(r, p, [True])) == [0]
    assert not hidden_waypoints(r, p)[0]  # the new first waypoint (the mouth) is in sight
    assert np.allclose(r.routes[0][-1], GOAL)


def test_a_robot_sliding_past_its_door_waypoint_is_not_rerouted():
    sc = _room([[3.0, 1.0]], [GOAL])
    r = Router(sc)
    r.leg[0] = 1
    p = _pushed_past(r)
    rr = Rerouter(1, patience=2)
    step = sc.max_speed * sc.dt
    for k in range(6):  # moving by more than STILL_STEPS of its step every time
        q = p + [0.0, (-1) ** k * 0.5 * (STILL_STEPS + 0.1) * step]
        assert len(rr.update(r, q, [True])) == 0
    assert rr.reroutes == 0 and r.leg[0] == 1


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(["geometric", "mpc", "ilqr"]),
    st.floats(0.6, 2.4),
    st.integers(0, 2**16),
)
def test_every_step_stays_in_its_cell_near_the_door(controller, y, seed):
    rng = np.random.default_rng(seed)
    starts = [[6.0 - RS, y], [6.0 - RS - 0.5, y + 0.6], [4.5, 3.0 + rng.uniform(-0.5, 0.5)]]
    goals = [GOAL, [14.0, 1.8], [14.0, 3.8]]
    sim = Simulator(_room(starts, goals, max_steps=40), controller=controller)
    sim._nav.router.leg[0] = 1  # robot 0 as if pushed past the mouth after switching to the goal
    assert_steps_stay_in_cells(sim, 40, RS)
    assert min_pair(sim.positions) >= 2 * RS - 1e-9


def test_a_robot_held_there_by_a_neighbour_is_left_to_the_deadlock_rules():
    sc = _room([[3.0, 1.0], [3.0, 2.0]], [GOAL, [14.0, 1.8]])
    r = Router(sc)
    r.leg[0] = 1
    p = np.vstack([_pushed_past(r), [6.0 - RS - 2.1 * RS, 1.8]])  # a neighbour beside it
    rr = Rerouter(2, patience=2)
    for _ in range(5):
        assert 0 not in rr.update(r, p, [True, False])
    assert r.leg[0] == 1


def test_a_robot_is_rerouted_so_again_only_after_progress():
    sc = _room([[3.0, 1.0]], [GOAL])
    r = Router(sc)
    r.leg[0] = 1
    p = _pushed_past(r)
    rr = Rerouter(1, patience=1)
    assert list(rr.update(r, p, [True])) == [0]
    r.leg[0] = len(r.routes[0]) - 1  # pushed past its new mouth point again, at the same place
    for _ in range(4):  # no closer to its goal: left to the deadlock rules
        assert len(rr.update(r, p, [True])) == 0
