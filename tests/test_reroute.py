"""Re-routing robots whose waypoint is hidden in a concave pocket of an obstacle (navigation.reroute).

Scene: a wall across a room with a fin (one non-convex obstacle) and 0.5 m gaps at both ends.
A robot routed round the fin's tip to the south gap, pushed into the pocket between the wall and
the fin, sees neither its waypoint (behind the fin) nor the one before (the fin's corner).

Progress: from the pocket it arrives within a few steps of the free-flow time of the shortest
route from there and is never flagged stuck (before: it pressed against the fin until the
deadlock rules detoured it, 127 steps for 60, flagged stuck once).
Safety: re-routing changes targets and the base region only; a re-routed robot lies inside its new
base region, and every step of geometric, mpc and ilqr keeps each robot in its buffered Voronoi
cell and every pair >= 2 r_s apart (hypothesis over robots placed in and round the pocket).
"""

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from bvcnav import Scenario, Simulator
from bvcnav.navigation.reroute import Rerouter, hidden_waypoints
from bvcnav.navigation.routing import Router

from .stepchecks import assert_steps_stay_in_cells, min_pair

RS = 0.2
FIN = [[-0.2, -5], [0.2, -5], [0.2, -0.6], [1.5, -0.6], [1.5, -0.4], [0.2, -0.4], [0.2, 5], [-0.2, 5]]
ROOM = [[-5, -5.5], [5, -5.5], [5, 5.5], [-5, 5.5]]
POCKET = np.array([[0.45, -0.15]])  # above the fin, beside the wall: the pocket's corner


def _fin_wall(starts, goals, max_steps: int = 400) -> Scenario:
    return Scenario(
        name="fin_wall",
        starts=starts,
        goals=goals,
        safety_radius=RS,
        obstacles=[FIN],
        workspace=ROOM,
        erode=True,
        max_steps=max_steps,
    )


def _route_length(p: np.ndarray, route: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.vstack([p, route]), axis=0), axis=1).sum())


def test_a_robot_in_the_pocket_sees_no_waypoint_and_a_new_route_leads_out():
    sc = _fin_wall([[4.0, 1.5]], [[-4.0, -4.0]])
    r = Router(sc)
    assert np.allclose(r.targets()[0], [0.45, -5.25], atol=0.05)  # the south gap, past the fin's tip
    assert not hidden_waypoints(r, sc.starts)[0]
    assert hidden_waypoints(r, POCKET)[0]  # the fin hides it
    rr = Rerouter(1, patience=2)
    assert len(rr.update(r, POCKET, [True])) == 0  # one hidden step: not yet
    assert list(rr.update(r, POCKET, [True])) == [0]
    assert rr.reroutes == 1 and rr.hidden_steps[0] == 0
    assert not hidden_waypoints(r, POCKET)[0]  # the new first waypoint is in sight
    assert r.ws.in_regions(POCKET)[0, r.region[0]]  # inside its new base region (the cell guarantee holds)
    assert np.allclose(r.routes[0][-1], sc.goals[0])
    # robots not following their route (rows False) are never counted
    rr2 = Rerouter(1, patience=1)
    r2 = Router(sc)
    assert len(rr2.update(r2, POCKET, [False])) == 0 and r2.leg[0] == 0


def _from_the_pocket(steps: int):
    """Steps to the goal of a robot pushed into the pocket, its final route, and the run's metrics."""
    sc = _fin_wall([[4.0, 1.5]], [[-4.0, -4.0]])
    sim = Simulator(sc, "geometric", deadlock={"route_reroute_steps": steps})
    sim.step()
    sim.step(positions=POCKET)  # pushed into the pocket (measured positions)
    n = 0
    while not sim.done and n < sc.max_steps:
        sim.step()
        n += 1
    return n, sim._nav.router.routes[0], sim.result().metrics


def test_a_robot_pushed_into_the_pocket_arrives_near_free_flow_and_is_never_stuck():
    sc = _fin_wall([[4.0, 1.5]], [[-4.0, -4.0]])
    step = sc.max_speed * sc.dt
    patience = 5  # the default
    n, route, m = _from_the_pocket(patience)
    assert m["success"] and m["collisions"] == 0 and m["workspace_violations"] == 0
    assert m["robots_ever_stuck"] == 0
    assert len(route) > 3  # re-routed round the fin's tip
    free_flow = _route_length(POCKET, route) / step
    assert n <= free_flow + patience + 5
    # without re-routing it presses against the fin until the deadlock rules detour it
    n_off, _, m_off = _from_the_pocket(0)
    assert m_off["success"] and n_off > free_flow + 30 and m_off["robots_ever_stuck"] == 1


def test_a_robot_with_no_route_from_where_it_stands_keeps_its_route():
    # a controller without cells (plain ORCA) can push a robot into an obstacle's margin
    sc = _fin_wall([[4.0, 1.5], [4.0, 0.5]], [[-4.0, -4.0], [-4.0, -3.0]])
    r = Router(sc)
    before = [w.copy() for w in r.routes]
    p = np.array([[0.8, -0.45], [0.45, -0.15]])  # inside the fin; in the pocket
    rr = Rerouter(2, patience=1)
    assert list(rr.update(r, p, [True, True])) == [1]
    assert np.array_equal(r.routes[0], before[0]) and r.leg[0] == 0
    assert rr.hidden_steps.tolist() == [0, 0]


_POINT = st.tuples(st.floats(0.45, 1.9), st.floats(-0.15, 1.2))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(pts=st.lists(_POINT, min_size=1, max_size=4), controller=st.sampled_from(["geometric", "mpc", "ilqr"]))
def test_steps_keep_every_robot_in_its_cell_across_reroutes(pts, controller):
    p = np.array(pts, dtype=float)
    assume(min_pair(p) >= 2 * RS + 0.02)
    n = len(p)
    starts = np.column_stack([np.full(n, 4.0), 1.5 - 0.6 * np.arange(n)])
    goals = np.column_stack([-4.0 + 0.6 * np.arange(n), np.full(n, -4.5)])
    sim = Simulator(_fin_wall(starts, goals), controller, deadlock={"route_reroute_steps": 1})
    sim.step()
    sim.step(positions=p)  # robots pushed into and round the pocket
    assert sim.world.violations(sim.positions) == 0
    assert_steps_stay_in_cells(sim, 4, RS, label=controller)
    r = sim._nav.router
    here = r.ws.in_regions(np.asarray(sim.positions))
    assert here[np.arange(n), r.region].all()  # every base region holds its robot
