"""MPC / iLQR route tracking: a lone robot keeps the geometric pace; the new cost paths stay in the cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers import StepInput, make_controller
from bvcnav.controllers.mpc import input_weight, speed_octagon_scale
from bvcnav.geometry.polygon import points_in_polygon

RS = 0.2


def _box(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _around_obstacles(speed: float, dt: float) -> scenarios.Scenario:
    """One robot from (-6, 0.3) to (6, -0.3) round a 2 m x 3 m block and a wall stub: a routed path with corners."""
    return scenarios.Scenario(
        name="around",
        starts=[[-6.0, 0.3]],
        goals=[[6.0, -0.3]],
        dt=dt,
        safety_radius=RS,
        max_speed=speed,
        goal_tolerance=0.05,
        max_steps=2000,
        workspace=_box(-8.0, -5.0, 8.0, 5.0),
        obstacles=(_box(-1.0, -1.5, 1.0, 1.5), _box(3.0, -0.5, 3.4, 5.0)),
    )


@pytest.mark.parametrize("speed, dt", [(1.0, 0.1), (1.5, 0.05)])
@pytest.mark.parametrize("controller", ["mpc", "ilqr"])
def test_lone_robot_follows_a_route_at_the_geometric_pace(controller, speed, dt):
    # progress: one robot, so only the controller's tracking of the route carrots decides the time
    sc = _around_obstacles(speed, dt)
    geo = simulate(sc, "geometric")
    opt = simulate(sc, controller)
    for res in (geo, opt):
        assert res.metrics["success"]
        assert res.metrics["workspace_violations"] == 0
    steps_geo = len(geo.positions) - 1
    steps_opt = len(opt.positions) - 1
    assert steps_opt <= 1.1 * steps_geo, (steps_opt, steps_geo)


def test_default_input_weight_is_one_step():
    # r = q dt^2: the unconstrained gain closes (sqrt 5 - 1)/2 of the distance per step
    assert input_weight(None, 2.0, 0.1) == pytest.approx(0.02)
    assert input_weight(0.3, 2.0, 0.1) == 0.3
    assert input_weight(None, 1.0, 0.1, "double_integrator") == 0.1
    assert speed_octagon_scale(None, "single_integrator") == pytest.approx(1.0 / np.cos(np.pi / 8))
    assert speed_octagon_scale("inscribed", "single_integrator") == 1.0
    assert speed_octagon_scale(None, "double_integrator") == 1.0


def test_new_options_are_checked():
    sc = _around_obstacles(1.0, 0.1)
    for bad, field in (
        ({"octagon": "round"}, "octagon"),
        ({"octagon": "circumscribed", "dynamics": "double_integrator"}, "octagon"),
        ({"q": 0.0}, "q, r"),  # r = None resolves to q dt^2 = 0: the cost would not be strictly convex
    ):
        ctrl = make_controller("mpc", **bad)
        with pytest.raises(ValueError, match=field):
            ctrl.reset(sc)
    with pytest.raises(ValueError, match="r: expected"):
        make_controller("ilqr", r=-1.0).reset(sc)


@st.composite
def snapshots(draw):
    n = draw(st.integers(1, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pts: list[np.ndarray] = []
    while len(pts) < n:
        c = rng.uniform(-1.5, 1.5, 2)
        if all(np.linalg.norm(c - q) >= 2 * RS + 1e-6 for q in pts):
            pts.append(c)
    # targets near (carrots: 1-3 steps) or far (the plan saturates the octagon's corners)
    far = draw(st.booleans())
    targets = np.array(pts) + rng.uniform(-1.0, 1.0, (n, 2)) * (5.0 if far else 0.4)
    return np.array(pts), targets


def _scenario(p, dt=0.1, speed=1.2):
    return scenarios.Scenario(
        name="t",
        starts=p,
        goals=p + [100.0, 0.0],
        dt=dt,
        safety_radius=RS,
        max_speed=speed,
        goal_tolerance=0.05,
        max_steps=10,
    )


def _cells(p, t):
    return compute_cells(p, RS, None, bounds=open_plane_bounds(p, t))


def _assert_in_cells(sc, cells, p, nxt):
    for i in range(len(nxt)):
        assert points_in_polygon(nxt[i : i + 1], cells.cell(i), tol=1e-9)[0], f"robot {i} left its cell"
    assert np.linalg.norm(nxt - p, axis=1).max() <= sc.max_speed * sc.dt + 1e-12


@settings(max_examples=30, deadline=None)
@given(
    snapshots(),
    st.sampled_from(["batch", "daqp", "osqp"]),
    st.sampled_from([None, "inscribed", "circumscribed"]),
    st.floats(1e-4, 0.2),
)
def test_mpc_step_with_any_weight_and_octagon_stays_in_cell(snap, solver, octagon, r):
    p, t = snap
    sc = _scenario(p)
    cells = _cells(p, t)
    ctrl = make_controller("mpc", solver=solver, octagon=octagon, r=r, horizon=8)
    ctrl.reset(sc)
    out = ctrl.step(StepInput(p, t, cells, 0))
    _assert_in_cells(sc, cells, p, out.positions)


@settings(max_examples=20, deadline=None)
@given(snapshots(), st.sampled_from([None, 1e-3, 0.1]))
def test_ilqr_warm_started_steps_stay_in_cells(snap, r):
    # three steps from the same controller: steps 2 and 3 start from the shrunk warm start
    p, t = snap
    sc = _scenario(p)
    ctrl = make_controller("ilqr", r=r, horizon=8)
    ctrl.reset(sc)
    for k in range(3):
        cells = _cells(p, t)
        out = ctrl.step(StepInput(p, t, cells, k))
        _assert_in_cells(sc, cells, p, out.positions)
        p = out.positions
