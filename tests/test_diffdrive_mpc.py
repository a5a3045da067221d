"""Differential drive: the unicycle MPC, acceleration limits, and the BVC guarantee along whole arcs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

import bvcnav
from bvcnav import scenarios, simulate
from bvcnav.controllers import StepInput, make_controller
from bvcnav.controllers.diffdrive_mpc import plan_jacobians, plan_rollout
from bvcnav.geometry.polygon import points_in_polygon
from bvcnav.scenarios.loader import scenario_from_dict
from bvcnav.unicycle import arc_cell_violation, arc_points, integrate, wrap_angle
from bvcnav.world import World

from .test_diffdrive import SAMPLES, diffdrive_cases


def test_plan_jacobians_match_finite_differences():
    rng = np.random.default_rng(3)
    n, T, dt = 4, 6, 0.2
    u = np.stack([rng.uniform(0, 1, (n, T)), rng.uniform(-3, 3, (n, T))], -1)
    u[0, 2, 1] = 0.0  # a straight step (the sinc series)
    th, p0 = rng.uniform(-3, 3, n), rng.normal(size=(n, 2))
    J = plan_jacobians(th, u, dt)
    x = u.reshape(n, -1)
    for j in range(2 * T):
        e = np.zeros_like(x)
        e[:, j] = 1e-6
        hi = plan_rollout(p0, th, (x + e).reshape(n, T, 2), dt)[0][:, 1:]
        lo = plan_rollout(p0, th, (x - e).reshape(n, T, 2), dt)[0][:, 1:]
        assert np.allclose(J[..., j], (hi - lo) / 2e-6, atol=1e-7)
    # the rollout is the exact unicycle step, stage by stage
    p1, th1 = integrate(p0, th, u[:, 0, 0], u[:, 0, 1], dt)
    pos, theta, _ = plan_rollout(p0, th, u, dt)
    assert np.allclose(pos[:, 1], p1, atol=1e-12) and np.allclose(wrap_angle(theta[:, 1] - th1), 0, atol=1e-12)


def _case_scenario(pts, rs, box, speed, dt, turn, acc, tacc):
    return bvcnav.Scenario(
        "prop",
        pts,
        pts,
        dt=dt,
        safety_radius=rs,
        max_speed=speed,
        workspace=box,
        kinematics="diff_drive",
        max_turn_rate=turn,
        max_acceleration=acc,
        max_turn_acceleration=tacc,
    )


@settings(max_examples=60, deadline=None)
@given(
    diffdrive_cases(),
    st.sampled_from(["diffdrive", "diffdrive_mpc"]),
    st.one_of(st.none(), st.floats(0.1, 50.0)),
    st.one_of(st.none(), st.floats(0.5, 200.0)),
    st.integers(0, 2**32 - 1),
)
def test_one_step_from_any_safe_configuration_is_safe_along_the_arcs_and_within_all_limits(case, name, acc, tacc, seed):
    pts, box, targets, headings, rs, speed, turn, turn_angle = case
    dt = 0.2
    sc = _case_scenario(pts, rs, box, speed, dt, turn, acc, tacc)
    ctrl = make_controller(name, turn_angle=turn_angle)
    ctrl.reset(sc)
    lim = ctrl.limits
    rng = np.random.default_rng(seed)
    n = len(pts)
    v_prev = rng.uniform(0, 1, n) * lim.speed_cap(dt)  # any previous command within the limits
    w_prev = rng.uniform(-1, 1, n) * lim.max_turn_rate
    ctrl.headings, ctrl.v, ctrl.omega = headings.copy(), v_prev.copy(), w_prev.copy()
    world = World(sc)
    cells = world.cells(pts, targets)
    out = ctrl.step(StepInput(pts, targets, cells, 0, world))
    v, w = ctrl.v, ctrl.omega
    eps = 1e-9
    assert np.all(v >= 0) and np.all(v <= speed * (1 + 1e-12)) and np.all(np.abs(w) <= lim.max_turn_rate * (1 + 1e-12))
    if acc is not None:  # a stop is always one step away, so even braking keeps the deceleration limit
        assert np.all(np.abs(v - v_prev) <= acc * dt + eps)
    if tacc is not None:
        assert np.all(np.abs(w - w_prev) <= tacc * dt + eps)
    assert np.allclose(wrap_angle(out.headings - headings - w * dt), 0, atol=1e-9)
    arcs = arc_points(pts, headings, v, w, dt, SAMPLES)  # (N, S, 2)
    assert np.allclose(arcs[:, -1], out.positions, atol=1e-12)
    for s in range(SAMPLES):  # every pair >= 2 r_s at every sampled instant
        assert pdist(arcs[:, s]).min() >= 2 * rs - 1e-9
    assert points_in_polygon(arcs.reshape(-1, 2), sc.workspace, 1e-9).all()
    assert (arc_cell_violation(cells, pts, headings, v, w, dt) <= 1e-12).all()  # exact: whole arc in the cell


def test_mpc_plans_are_used_and_the_intersection_succeeds():
    sc = scenarios.intersection().replace(kinematics="diff_drive")
    sim = bvcnav.Simulator(sc, controller="diffdrive_mpc")
    result = sim.run()
    m = result.metrics
    assert m["success"] and m["collisions"] == 0 and m["min_distance"] >= 2 * sc.safety_radius - 1e-9
    d = sim.controller.diagnostics
    assert d.accepted > 10  # the QP improved on the nominal plans
    plan = d.last_plan
    assert plan.shape == (sc.n_robots, sim.controller.horizon, 2) and np.isfinite(plan).all()


def test_acceleration_limits_hold_over_a_whole_run():
    sc = scenarios.intersection().replace(kinematics="diff_drive", max_acceleration=4.0, max_turn_acceleration=30.0)
    for name in ("diffdrive", "diffdrive_mpc"):
        sim = bvcnav.Simulator(sc, controller=name)
        ctrl = sim.controller
        vs, ws = [ctrl.v.copy()], [ctrl.omega.copy()]
        while not sim.done:
            sim.step()
            vs.append(ctrl.v.copy())
            ws.append(ctrl.omega.copy())
        result = sim.result()
        assert result.metrics["success"] and result.metrics["collisions"] == 0, name
        dv, dw = np.abs(np.diff(vs, axis=0)), np.abs(np.diff(ws, axis=0))
        assert dv.max() <= 4.0 * sc.dt + 1e-9 and dw.max() <= 30.0 * sc.dt + 1e-9, name
        assert np.max(vs) <= min(sc.max_speed, 4.0 * sc.dt) + 1e-12  # the stop-in-one-step cap


def test_toml_acceleration_keys_and_errors_name_the_field():
    base = {
        "name": "dd",
        "kinematics": "diff_drive",
        "max_acceleration": 2.0,
        "max_turn_acceleration": 10.0,
        "robots": [{"start": [0.0, 0.0], "goal": [3.0, 0.0]}, {"start": [0.0, 2.0], "goal": [3, 2]}],
    }
    sc = scenario_from_dict(base)
    assert sc.max_acceleration == 2.0 and sc.max_turn_acceleration == 10.0
    ctrl = bvcnav.Simulator(sc).controller
    assert ctrl.limits.max_accel == 2.0 and ctrl.limits.max_turn_accel == 10.0
    assert ctrl.limits.speed_cap(sc.dt) == pytest.approx(0.4)
    for change, field in (
        ({"max_acceleration": 0.0}, "max_acceleration"),
        ({"max_turn_acceleration": "fast"}, "max_turn_acceleration"),
        ({"kinematics": "single_integrator", "max_turn_acceleration": 10.0, "max_acceleration": None}, "max_turn"),
    ):
        data = {k: v for k, v in {**base, **change}.items() if v is not None}
        with pytest.raises(bvcnav.ScenarioError, match=field):
            scenario_from_dict(data)


def test_mpc_options_are_checked():
    for opts, key in (({"horizon": 0}, "horizon"), ({"trust": 2.0}, "trust"), ({"q": -1.0}, "q")):
        with pytest.raises(ValueError, match=key):
            make_controller("diffdrive_mpc", **opts)
    with pytest.raises(ValueError, match="unknown option"):
        make_controller("diffdrive_mpc", horizont=5)


def test_mpc_stays_safe_over_a_crowded_run():
    sc = scenarios.circle(n=12, radius=2.0).replace(kinematics="diff_drive", max_steps=150)
    result = simulate(sc, controller="diffdrive_mpc")
    m = result.metrics
    assert m["collisions"] == 0 and m["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert m["success"]


def test_a_robot_blocked_by_its_heading_turns_toward_its_aim_instead_of_freezing():
    """On its cell's edge, facing slightly out, with the aim along the edge: the arc is cut to nothing."""
    pts = np.array([[0.0, 0.0], [0.0, 0.4 + 1e-9]])  # robot 0's cell edge runs through it (y = 0)
    sc = bvcnav.Scenario("blocked", pts, pts, kinematics="diff_drive")
    world = World(sc)
    targets = np.array([[3.0, 0.0], [0.0, 0.4 + 1e-9]])
    cells = world.cells(pts, targets)
    for on in (False, True):
        ctrl = make_controller("diffdrive", turn_when_blocked=on)
        ctrl.reset(sc)
        ctrl.headings = np.array([0.2, 0.0])  # 0.2 rad left of the edge: within turn_angle, pointing out
        out = ctrl.step(StepInput(pts, targets, cells, 0, world))
        assert np.linalg.norm(out.positions[0] - pts[0]) < 0.1 * sc.max_speed * sc.dt  # cannot advance safely
        turned = wrap_angle(out.headings[0] - 0.2)
        assert (turned < -0.19) if on else (abs(turned) < 0.1 * 0.2)  # on: faces the aim; off: frozen
    step2 = ctrl.step(StepInput(out.positions, targets, world.cells(out.positions, targets), 1, world))
    assert step2.positions[0, 0] > 0.5 * sc.max_speed * sc.dt  # facing the aim, it drives along the edge


def test_saved_runs_keep_the_acceleration_limits(tmp_path):
    """trajectory.npz round trip: a loaded run has the limits it ran with (re-rendering, replay)."""
    from bvcnav.io import load_result, save_result

    sc = scenarios.intersection().replace(kinematics="diff_drive", max_acceleration=4.0, max_turn_acceleration=30.0)
    result = simulate(sc, controller="diffdrive")
    assert result.metrics["success"]
    save_result(result, tmp_path)
    loaded = load_result(tmp_path)
    assert loaded.scenario.max_acceleration == 4.0 and loaded.scenario.max_turn_acceleration == 30.0
    np.testing.assert_array_equal(loaded.positions, result.positions)
