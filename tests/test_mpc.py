"""MPC controller: reference optimum, safety property, fallbacks, scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from bvcnav import Cells, compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers import StepInput, make_controller
from bvcnav.controllers.geometric import geometric_step
from bvcnav.controllers.mpc import OCTAGON_APOTHEM, OCTAGON_DIRS, speed_octagon_scale
from bvcnav.geometry.halfplanes import cell_halfplanes, inside_cells
from bvcnav.geometry.polygon import points_in_polygon, polygon_halfplanes

RS = 0.2


def _snapshot(positions, targets, workspace=None, *, max_speed=1.0, dt=0.2):
    p = np.asarray(positions, float)
    t = np.asarray(targets, float)
    # goals only need to be valid; the controllers aim at the targets of the StepInput
    sc = scenarios.Scenario(
        name="t",
        starts=p,
        goals=p + [100.0, 0.0],
        dt=dt,
        safety_radius=RS,
        max_speed=max_speed,
        goal_tolerance=0.05,
        max_steps=10,
        workspace=workspace,
    )
    bounds = None if workspace is not None else open_plane_bounds(p, t)
    return sc, compute_cells(p, RS, workspace, bounds=bounds), t


def _one_step(name, sc, cells, targets=None, **opts):
    ctrl = make_controller(name, **opts)
    ctrl.reset(sc)
    out = ctrl.step(StepInput(sc.starts, sc.goals if targets is None else targets, cells, 0))
    return ctrl, out


def _assert_safe(sc, cells, nxt):
    for i in range(len(nxt)):
        assert points_in_polygon(nxt[i : i + 1], cells.cell(i), tol=1e-9)[0], f"robot {i} left its cell"
    d = np.linalg.norm(nxt[:, None] - nxt[None], axis=2) + np.eye(len(nxt)) * 1e9
    assert d.min() >= 2 * RS - 1e-9
    step = np.linalg.norm(nxt - sc.starts, axis=1)
    assert step.max() <= sc.max_speed * sc.dt + 1e-12


def _reference_plan(p0, g, cell, T, dt, vmax, q, r, qf):
    """Problem 1 solved by SLSQP in the inputs only (a different formulation)."""
    A, b = polygon_halfplanes(cell)
    L = np.tril(np.ones((T, T)))

    def positions(u):
        return p0 + dt * L @ u.reshape(T, 2)

    def cost(u):
        x = positions(u)
        w = np.full(T, q)
        w[-1] = qf
        return float(np.sum(w * np.sum((x - g) ** 2, axis=1)) + r * np.sum(u**2))

    cons = [
        {"type": "ineq", "fun": lambda u: (b[None, :] - positions(u) @ A.T).ravel()},
        {"type": "ineq", "fun": lambda u: (vmax * OCTAGON_APOTHEM - np.abs(u.reshape(T, 2) @ OCTAGON_DIRS.T)).ravel()},
    ]
    res = minimize(cost, np.zeros(2 * T), method="SLSQP", constraints=cons, options={"ftol": 1e-12, "maxiter": 500})
    assert res.success, res.message
    return positions(res.x)


@pytest.mark.parametrize("solver", ["osqp", "daqp", "batch"])
@pytest.mark.parametrize("target", [[3.0, 2.5], [0.3, -0.2], [-2.0, 0.1]])
def test_mpc_matches_dense_reference(target, solver):
    # robot 0 between two neighbours; its cell constrains the plan for some targets
    p = [[0.0, 0.0], [1.0, 0.6], [-0.2, 1.2]]
    t = [target, [1.0, 0.6], [-0.2, 1.2]]
    sc, cells, t = _snapshot(p, t)
    T = 5
    ctrl, out = _one_step(
        "mpc", sc, cells, t, horizon=T, eps_abs=1e-8, eps_rel=1e-8, cell_margin=0.0, polish=True, solver=solver
    )
    # the controller's defaults: r = q dt^2, speed octagon circumscribed about the speed disc
    assert ctrl.r_ == pytest.approx(sc.dt**2)
    vmax = sc.max_speed * speed_octagon_scale(ctrl.octagon, ctrl.dynamics)
    ref = _reference_plan(np.array(p[0]), np.array(target), cells.cell(0), T, sc.dt, vmax, 1.0, ctrl.r_, 10.0)
    np.testing.assert_allclose(ctrl.diagnostics.last_plan[0], ref, atol=1e-4)
    # the executed step is the plan's first, shortened to max_speed dt (the octagon reaches past the disc)
    d = ref[0] - np.array(p[0])
    d *= min(1.0, sc.max_speed * sc.dt / np.linalg.norm(d))
    np.testing.assert_allclose(out.positions[0], np.array(p[0]) + d, atol=1e-4)
    assert out.solver_failures == 0


@pytest.mark.parametrize("layout", ["batched", "per_robot"])
def test_layouts_agree(layout):
    sc = scenarios.random(8, seed=3)
    p = sc.starts
    cells = compute_cells(
        p, sc.safety_radius, sc.workspace, bounds=None if sc.workspace is not None else open_plane_bounds(p, sc.goals)
    )
    _, a = _one_step("mpc", sc, cells, layout=layout, eps_abs=1e-7, eps_rel=1e-7, solver="osqp")
    _, b = _one_step("mpc", sc, cells, layout="per_robot", eps_abs=1e-7, eps_rel=1e-7, solver="osqp")
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-5)


def _crowded(seed, n=12, spread=1.6):
    """Robots packed near each other with scattered targets (cells bind the plans)."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        c = rng.uniform(-spread, spread, 2)
        if all(np.linalg.norm(c - q) >= 2 * RS + 0.02 for q in pts):
            pts.append(c)
    p = np.array(pts)
    return _snapshot(p, -p + rng.normal(0.0, 0.5, p.shape))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_daqp_agrees_with_osqp(seed):
    sc, cells, t = _crowded(seed)
    a, oa = _one_step("mpc", sc, cells, t, solver="daqp", horizon=20)
    b, ob = _one_step("mpc", sc, cells, t, solver="osqp", horizon=20, eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
    assert oa.solver_failures == ob.solver_failures == 0
    # the cell binds somewhere in the plans (otherwise this would test little)
    hp = cell_halfplanes(cells)
    from bvcnav.geometry.halfplanes import max_violation

    assert (max_violation(hp, a.diagnostics.last_plan).max(axis=1) > -2e-3).sum() >= 3
    np.testing.assert_allclose(
        a.diagnostics.last_inputs[:, :2], (b.diagnostics.last_plan[:, 0] - sc.starts) / sc.dt, atol=1e-4
    )
    np.testing.assert_allclose(a.diagnostics.last_plan, b.diagnostics.last_plan, atol=1e-4)
    np.testing.assert_allclose(oa.positions, ob.positions, atol=1e-4)


def test_batch_is_default_and_daqp_single_integrator_only():
    sc = scenarios.intersection()
    for opts, backend in [({}, "batch"), ({"dynamics": "double_integrator"}, "batch"), ({"solver": "osqp"}, "osqp")]:
        ctrl = make_controller("mpc", **opts)
        ctrl.reset(sc)
        assert ctrl.backend == backend
    ctrl = make_controller("mpc", solver="daqp", dynamics="double_integrator")
    with pytest.raises(ValueError, match="supports only"):
        ctrl.reset(sc)
    ctrl = make_controller("mpc", solver="qpoases")
    with pytest.raises(ValueError, match="solver: expected one of"):
        ctrl.reset(sc)


def test_daqp_hot_start_matches_cold_start():
    sc = scenarios.circle(n=12)
    res = [simulate(sc, "mpc", solver="daqp", hot_start=hs, max_steps=25) for hs in (True, False)]
    np.testing.assert_allclose(res[0].positions, res[1].positions, atol=1e-6)


@st.composite
def configurations(draw):
    n = draw(st.integers(2, 6))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        c = rng.uniform(-2.0, 2.0, 2)
        if all(np.linalg.norm(c - q) >= 2 * RS + 1e-6 for q in pts):
            pts.append(c)
    targets = rng.uniform(-4.0, 4.0, (n, 2))
    return np.array(pts), targets


@settings(max_examples=25, deadline=None)
@given(
    configurations(),
    st.sampled_from(
        [
            ("single_integrator", "batch"),
            ("single_integrator", "daqp"),
            ("single_integrator", "osqp"),
            ("double_integrator", "batch"),
            ("double_integrator", "osqp"),
        ]
    ),
)
def test_one_mpc_step_is_safe(conf, case):
    dynamics, solver = case
    p, t = conf
    sc, cells, t = _snapshot(p, t)
    _, out = _one_step("mpc", sc, cells, t, dynamics=dynamics, horizon=8, solver=solver)
    _assert_safe(sc, cells, out.positions)


@settings(max_examples=25, deadline=None)
@given(configurations())
def test_one_daqp_step_is_safe_at_full_horizon(conf):
    p, t = conf
    sc, cells, t = _snapshot(p, t)
    for solver in ("daqp", "batch"):
        _, out = _one_step("mpc", sc, cells, t, solver=solver, horizon=20)
        _assert_safe(sc, cells, out.positions)


@settings(max_examples=25, deadline=None)
@given(configurations())
def test_one_ilqr_step_is_safe(conf):
    p, t = conf
    sc, cells, t = _snapshot(p, t)
    _, out = _one_step("ilqr", sc, cells, t, horizon=8)
    _assert_safe(sc, cells, out.positions)


def test_solver_failure_falls_back_to_geometric_step():
    sc = scenarios.random(6, seed=1)
    p = sc.starts
    cells = compute_cells(
        p, sc.safety_radius, sc.workspace, bounds=None if sc.workspace is not None else open_plane_bounds(p, sc.goals)
    )
    _, out = _one_step("mpc", sc, cells, max_iter=1, polish=False, eps_abs=1e-9, eps_rel=1e-9, solver="osqp")
    assert out.solver_failures == 6
    geo, _ = geometric_step(cells, p, sc.goals, sc.max_speed * sc.dt)
    np.testing.assert_allclose(out.positions, geo)
    res = simulate(scenarios.intersection(), "mpc", max_iter=1, polish=False, max_steps=30, solver="osqp")
    assert res.metrics["solver_failures"] > 0
    assert res.metrics["collisions"] == 0


@pytest.mark.parametrize("solver", ["batch", "daqp", "osqp"])
def test_infeasible_qp_falls_back_and_is_counted(solver):
    # a margin larger than any cell: every shrunk cell is empty, every QP infeasible
    sc = scenarios.random(6, seed=1)
    p = sc.starts
    cells = compute_cells(
        p, sc.safety_radius, sc.workspace, bounds=None if sc.workspace is not None else open_plane_bounds(p, sc.goals)
    )
    ctrl, out = _one_step("mpc", sc, cells, cell_margin=1e3, solver=solver)
    assert out.solver_failures == 6
    geo, _ = geometric_step(cells, p, sc.goals, sc.max_speed * sc.dt)
    np.testing.assert_allclose(out.positions, geo)
    assert np.isnan(ctrl.diagnostics.last_plan).all()
    if solver == "daqp":
        assert (ctrl._dense.exitflags < 0).all()
    if solver == "batch":
        assert (ctrl._batch.flags < 0).all()


def test_daqp_iteration_limit_falls_back():
    sc, cells, t = _crowded(0)
    ctrl, out = _one_step("mpc", sc, cells, t, solver="daqp", daqp_iter_limit=1)
    assert out.solver_failures > 0
    assert out.solver_failures == int((ctrl._dense.exitflags < 1).sum())
    _assert_safe(sc, cells, out.positions)
    res = simulate(scenarios.intersection(), "mpc", solver="daqp", daqp_iter_limit=2, max_steps=30)
    assert res.metrics["solver_failures"] > 0
    assert res.metrics["collisions"] == 0


@pytest.mark.parametrize(
    "opts",
    [
        {"solver": "osqp", "max_iter": 1, "polish": False, "eps_abs": 1e-9, "eps_rel": 1e-9},
        {"solver": "batch", "iter_limit": 1},
    ],
)
def test_double_integrator_fallback_brakes(opts):
    sc, cells, t = _snapshot([[0.0, 0.0], [2.0, 0.0]], [[5.0, 0.0], [-5.0, 0.0]])
    ctrl = make_controller("mpc", dynamics="double_integrator", **opts)
    ctrl.reset(sc)
    ctrl.velocities = np.array([[0.5, 0.0], [-0.5, 0.0]])
    out = ctrl.step(StepInput(sc.starts, t, cells, 0))
    assert out.solver_failures == 2
    np.testing.assert_allclose(np.abs(ctrl.velocities[:, 0]), 0.5 - 2.0 * sc.dt)
    _assert_safe(sc, cells, out.positions)


@pytest.mark.parametrize("solver", ["batch", "osqp"])
def test_double_integrator_plan_stops_in_cell(solver):
    sc, cells, t = _snapshot([[0.0, 0.0], [1.5, 0.0]], [[5.0, 0.0], [-5.0, 0.0]])
    # refine: the plan (not only the executed step) is held to the cell even
    # when OSQP's polishing fails on this degenerate, symmetric problem
    ctrl, out = _one_step("mpc", sc, cells, t, dynamics="double_integrator", horizon=20, refine=True, solver=solver)
    assert out.solver_failures == 0
    hp = cell_halfplanes(cells)
    plan = ctrl.diagnostics.last_plan
    for t in range(plan.shape[1]):
        assert inside_cells(hp, plan[:, t], tol=1e-6).all()
    vel = ctrl.diagnostics.last_plan_velocities
    np.testing.assert_allclose(vel[:, -1], 0.0, atol=1e-6)  # v_T = 0 (equality rows)
    assert np.linalg.norm(vel, axis=2).max() <= sc.max_speed + 1e-4
    _assert_safe(sc, cells, out.positions)


def test_empty_cell_stays_put():
    sc, cells, t = _snapshot([[0.0, 0.0], [1.0, 0.0], [3.0, 3.0]], [[1.0, 1.0], [2.0, 2.0], [4.0, 4.0]])
    # robot 0's cell emptied by hand (as happens only in a non-collision-free state)
    c = cells.counts[0]
    emptied = Cells(
        cells.vertices[c:], cells.offsets - np.r_[0, np.full(3, c)], cells.neighbour_ptr, cells.neighbour_idx
    )
    assert emptied.counts.tolist() == [0] + cells.counts[1:].tolist()
    for name in ("mpc", "ilqr"):
        ctrl = make_controller(name)
        ctrl.reset(sc)
        out = ctrl.step(StepInput(sc.starts, t, emptied, 0))
        np.testing.assert_array_equal(out.positions[0], sc.starts[0])
        assert out.solver_failures == 0
        _assert_safe(sc, cells, out.positions)


@pytest.mark.parametrize(
    "opts",
    [
        {},
        {"solver": "daqp"},
        {"solver": "osqp"},
        {"dynamics": "double_integrator"},
        {"dynamics": "double_integrator", "solver": "osqp"},
        {"solver": "osqp", "layout": "batched"},
    ],
)
def test_mpc_runs_intersection(opts):
    res = simulate(scenarios.intersection(), "mpc", **opts)
    assert res.metrics["success"]
    assert res.metrics["min_distance"] >= 0.4
    assert res.metrics["collisions"] == 0
    v = np.linalg.norm(np.diff(res.positions, axis=0), axis=2) / res.scenario.dt
    assert v.max() <= res.scenario.max_speed + 1e-9


def test_bad_options_raise():
    with pytest.raises(ValueError, match="unknown option 'horizn'"):
        make_controller("mpc", horizn=5)
    ctrl = make_controller("mpc", dynamics="unicycle")
    with pytest.raises(ValueError, match="dynamics: expected one of"):
        ctrl.reset(scenarios.intersection())
    assert math.isclose(OCTAGON_APOTHEM, math.cos(math.pi / 8))
