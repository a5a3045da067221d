"""Batched dual active-set MPC solver: optimum vs DAQP and an interior-point reference, hot starts, failures."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import sparse

from bvcnav import compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers import StepInput, make_controller, qp_batch
from bvcnav.controllers.mpc_dense import OCTAGON_DIRS, CondensedSingleIntegrator, condensed_qp
from bvcnav.controllers.qp_batch import INFEASIBLE, ITERATION_LIMIT, SKIPPED, SOLVED, BatchedQP
from bvcnav.geometry.halfplanes import cell_halfplanes, inside_cells, max_violation

RS = 0.2
DT = 0.2
APO = np.cos(np.pi / 8)


def _crowded(seed, n=12, spread=1.6):
    """Robots packed near each other with scattered targets (cells bind the plans)."""
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        c = rng.uniform(-spread, spread, 2)
        if all(np.linalg.norm(c - q) >= 2 * RS + 0.02 for q in pts):
            pts.append(c)
    p = np.array(pts)
    t = -p + rng.normal(0.0, 0.5, p.shape)
    cells = compute_cells(p, RS, bounds=open_plane_bounds(p, t))
    return p, t, cells


def _solve(dynamics, p, t, cells, v0=None, T=20, margin=1e-3, **kw):
    cq = condensed_qp(dynamics, T, DT, 1.0, 0.1, 10.0)
    hp = cell_halfplanes(cells)
    n = len(p)
    v0 = np.zeros((n, 2)) if v0 is None else v0
    b_rel = np.where(hp.mask, hp.b - np.einsum("nkd,nd->nk", hp.A, p) - margin, np.inf)
    solver = BatchedQP(cq.pattern, **kw)
    sol = solver.solve(cq.linear_cost(t - p, v0), hp.A, b_rel, cq.limits(np.ones(n), 2.0), cq.offsets(v0), hp.empty)
    return cq, hp, solver, sol


def _reference(dynamics, p0, g, A, b, v0, T, margin=1e-3):
    """Zhou's Problem 1 for one robot in (states, inputs) with the dynamics as equalities (Clarabel)."""
    nx = 2 if dynamics == "single_integrator" else 4
    n = T * (nx + 2)
    ix = lambda t: (t - 1) * nx  # noqa: E731  (x_t, t = 1..T, relative to p0)
    iu = lambda t: T * nx + 2 * t  # noqa: E731
    P = np.zeros((n, n))
    q = np.zeros(n)
    for t in range(1, T + 1):
        w = 10.0 if t == T else 1.0
        for d in range(2):
            P[ix(t) + d, ix(t) + d] = 2 * w
            q[ix(t) + d] = -2 * w * (g[d] - p0[d])
    for t in range(T):
        for d in range(2):
            P[iu(t) + d, iu(t) + d] = 0.2
    eq, eq_b, ineq, ineq_b = [], [], [], []
    for t in range(T):
        for d in range(2):
            row = np.zeros(n)
            row[ix(t + 1) + d] = 1.0
            if nx == 2:
                if t > 0:
                    row[ix(t) + d] = -1.0
                row[iu(t) + d] = -DT
                eq.append(row)
                eq_b.append(0.0)
            else:
                rv = np.zeros(n)
                rv[ix(t + 1) + 2 + d] = 1.0
                if t > 0:
                    row[ix(t) + d] = -1.0
                    row[ix(t) + 2 + d] = -DT
                    rv[ix(t) + 2 + d] = -1.0
                row[iu(t) + d] = -0.5 * DT * DT
                rv[iu(t) + d] = -DT
                eq += [row, rv]
                eq_b += [DT * v0[d] if t == 0 else 0.0, v0[d] if t == 0 else 0.0]
        for t1 in [t + 1]:
            for k in range(len(b)):
                row = np.zeros(n)
                row[ix(t1) : ix(t1) + 2] = A[k]
                ineq.append(row)
                ineq_b.append(b[k] - A[k] @ p0 - margin)
        lim, col = (1.0, iu(t)) if nx == 2 else (2.0, iu(t))
        for d in OCTAGON_DIRS:
            for s in (1.0, -1.0):
                row = np.zeros(n)
                row[col : col + 2] = s * d
                ineq.append(row)
                ineq_b.append(lim * APO)
                if nx == 4 and t + 1 < T:
                    row = np.zeros(n)
                    row[ix(t + 1) + 2 : ix(t + 1) + 4] = s * d
                    ineq.append(row)
                    ineq_b.append(APO)
    if nx == 4:  # v_T = 0
        for d in range(2):
            row = np.zeros(n)
            row[ix(T) + 2 + d] = 1.0
            eq.append(row)
            eq_b.append(0.0)
    M = np.vstack(eq + ineq)
    st_ = clarabel.DefaultSettings()
    st_.verbose = False
    st_.tol_gap_abs = st_.tol_gap_rel = st_.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(
        sparse.triu(sparse.csc_matrix(P)).tocsc(),
        q,
        sparse.csc_matrix(M),
        np.array(eq_b + ineq_b),
        [clarabel.ZeroConeT(len(eq)), clarabel.NonnegativeConeT(len(ineq))],
        st_,
    )
    sol = solver.solve()
    assert str(sol.status) == "Solved", sol.status
    x = np.asarray(sol.x)[: T * nx].reshape(T, nx)
    return x[:, :2] + p0, np.asarray(sol.x)[T * nx :].reshape(T, 2)


@pytest.mark.parametrize("seed", [0, 1])
def test_batch_equals_daqp_single_integrator(seed):
    p, t, cells = _crowded(seed)
    _, hp, _, sol = _solve("single_integrator", p, t, cells)
    assert (sol.flags == SOLVED).all()
    D = CondensedSingleIntegrator(20, DT, 1.0, 0.1, 10.0, hp.n_rows, len(p), APO)
    u_daqp, ok = D.solve(hp, p, t, 1e-3)
    assert ok.all()
    # the plans bind the cells (the test would be weak otherwise)
    assert (max_violation(hp, p[:, None] + sol.channels[:, 1]).max(axis=1) > -2e-3).sum() >= 3
    np.testing.assert_allclose(sol.channels[:, 0].reshape(len(p), -1), u_daqp, atol=1e-7)


@pytest.mark.parametrize("dynamics", ["single_integrator", "double_integrator"])
def test_batch_matches_interior_point_reference(dynamics):
    p, t, cells = _crowded(3, n=8)
    rng = np.random.default_rng(4)
    v0 = 0.5 * rng.uniform(-1, 1, p.shape) if dynamics == "double_integrator" else np.zeros_like(p)
    _, hp, _, sol = _solve(dynamics, p, t, cells, v0=v0)
    assert (sol.flags == SOLVED).all()
    binding = 0
    for i in range(len(p)):
        A, b = hp.A[i][hp.mask[i]], hp.b[i][hp.mask[i]]
        pos, u = _reference(dynamics, p[i], t[i], A, b, v0[i], 20)
        np.testing.assert_allclose(p[i] + sol.channels[i, 1], pos, atol=1e-6)
        # inputs: the interior-point answer is accurate to ~1e-5 where the problem is nearly degenerate
        np.testing.assert_allclose(sol.channels[i, 0], u, atol=1e-4)
        binding += bool((pos @ A.T - b).max() > -2e-3)
    assert binding >= 2
    if dynamics == "double_integrator":
        np.testing.assert_allclose(sol.channels[:, 2, -1], 0.0, atol=1e-9)  # v_T = 0


def test_threads_do_not_change_the_result(monkeypatch):
    p, t, cells = _crowded(5, n=80, spread=5.0)
    monkeypatch.setattr(qp_batch, "PARALLEL_MIN_N", 10**9)
    _, _, _, serial = _solve("single_integrator", p, t, cells)
    monkeypatch.setattr(qp_batch, "PARALLEL_MIN_N", 2)
    _, _, _, threaded = _solve("single_integrator", p, t, cells)
    np.testing.assert_array_equal(serial.channels, threaded.channels)
    assert (serial.flags == SOLVED).all()


@pytest.mark.parametrize("dynamics", ["single_integrator", "double_integrator"])
def test_hot_start_matches_cold_start(dynamics):
    sc = scenarios.circle(n=12)
    res = [simulate(sc, "mpc", dynamics=dynamics, hot_start=hs, max_steps=30) for hs in (True, False)]
    np.testing.assert_allclose(res[0].positions, res[1].positions, atol=1e-7)
    assert res[0].metrics["collisions"] == 0


def test_batch_run_matches_daqp_run():
    sc = scenarios.circle(n=16)
    a = simulate(sc, "mpc", solver="batch", max_steps=60)
    b = simulate(sc, "mpc", solver="daqp", max_steps=60)
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-6)
    assert a.metrics["solver_failures"] == 0 and a.metrics["collisions"] == 0


def test_infeasible_and_skipped_flags():
    p, t, cells = _crowded(0, n=5)
    _, hp, _, sol = _solve("single_integrator", p, t, cells, margin=1e3)  # every shrunk cell empty
    assert (sol.flags == INFEASIBLE).all() and np.isnan(sol.channels).all()
    cq = condensed_qp("single_integrator", 20, DT, 1.0, 0.1, 10.0)
    solver = BatchedQP(cq.pattern, iter_limit=1)
    b_rel = np.where(hp.mask, hp.b - np.einsum("nkd,nd->nk", hp.A, p), np.inf)
    skip = np.zeros(len(p), dtype=bool)
    skip[0] = True
    z = np.zeros((len(p), 2))
    sol = solver.solve(cq.linear_cost(t - p, z), hp.A, b_rel, cq.limits(np.ones(len(p)), 2.0), cq.offsets(z), skip)
    assert sol.flags[0] == SKIPPED
    assert (sol.flags[1:] == ITERATION_LIMIT).all()


def test_iteration_limit_falls_back_safely():
    sc = scenarios.intersection()
    res = simulate(sc, "mpc", iter_limit=1, max_steps=30)
    assert res.metrics["solver_failures"] > 0
    assert res.metrics["collisions"] == 0


@st.composite
def configurations(draw):
    n = draw(st.integers(2, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pts: list[np.ndarray] = []
    while len(pts) < n:
        c = rng.uniform(-2.0, 2.0, 2)
        if all(np.linalg.norm(c - q) >= 2 * RS + 1e-6 for q in pts):
            pts.append(c)
    return np.array(pts), rng.uniform(-4.0, 4.0, (n, 2)), 0.8 * rng.uniform(-1, 1, (n, 2))


@settings(max_examples=30, deadline=None)
@given(configurations(), st.sampled_from(["single_integrator", "double_integrator"]))
def test_one_batch_step_is_safe_and_plans_stay_in_cell(conf, dynamics):
    p, t, v0 = conf
    sc = scenarios.Scenario(
        name="t", starts=p, goals=p + [100.0, 0.0], dt=DT, safety_radius=RS, max_speed=1.0, goal_tolerance=0.05
    )
    cells = compute_cells(p, RS, bounds=open_plane_bounds(p, t))
    ctrl = make_controller("mpc", dynamics=dynamics)
    ctrl.reset(sc)
    if dynamics == "double_integrator":
        ctrl.velocities = v0
    out = ctrl.step(StepInput(p, t, cells, 0))
    hp = cell_halfplanes(cells)
    assert inside_cells(hp, out.positions, tol=1e-9).all()
    assert np.linalg.norm(out.positions - p, axis=1).max() <= sc.max_speed * DT + 1e-12
    d = np.linalg.norm(out.positions[:, None] - out.positions[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= 2 * RS - 1e-9
    solved = np.isfinite(ctrl.diagnostics.last_plan).all(axis=(1, 2))
    viol = max_violation(hp, np.nan_to_num(ctrl.diagnostics.last_plan))  # (N, T)
    assert (viol[solved] <= -1e-3 + 1e-8).all()  # every planned point in the cell shrunk by the margin


def test_hot_started_rotating_targets_match_daqp():
    """Targets turning by 20 degrees a step switch the speed-octagon vertex of many stages, so the
    hot-started solves drop and re-add many rows (the LDL' drop update, the back substitution and the
    ratio-test ties all run); every step's optimum equals DAQP's and a cold start's."""
    p, _, cells = _crowded(7, n=10)
    n = len(p)
    cq = condensed_qp("single_integrator", 20, DT, 1.0, 0.1, 10.0)
    hp = cell_halfplanes(cells)
    b_rel = np.where(hp.mask, hp.b - np.einsum("nkd,nd->nk", hp.A, p) - 1e-3, np.inf)
    hot, z = BatchedQP(cq.pattern), np.zeros((n, 2))
    lim, off = cq.limits(np.ones(n), 2.0), cq.offsets(z)
    D = CondensedSingleIntegrator(20, DT, 1.0, 0.1, 10.0, hp.n_rows, n, APO)
    phase = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    iterations = []
    for k in range(12):
        ang = phase + np.deg2rad(20.0) * k
        t = p + 6.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        f = cq.linear_cost(t - p, z)
        sol = hot.solve(f, hp.A, b_rel, lim, off, hp.empty)
        cold = BatchedQP(cq.pattern, hot_start=False).solve(f, hp.A, b_rel, lim, off, hp.empty)
        u_daqp, ok = D.solve(hp, p, t, 1e-3)
        assert (sol.flags == SOLVED).all() and ok.all()
        np.testing.assert_allclose(sol.channels[:, 0].reshape(n, -1), u_daqp, atol=1e-7)
        np.testing.assert_allclose(sol.channels, cold.channels, atol=1e-9)
        # the plans stay in the cells
        assert max_violation(hp, p[:, None] + sol.channels[:, 1]).max() <= -1e-3 + 1e-9
        if k:
            iterations.append(sol.iterations)
    assert np.concatenate(iterations).max() >= 10  # the hot starts did have rows to exchange


@pytest.mark.parametrize("dynamics", ["single_integrator", "double_integrator"])
def test_linear_cost_equals_the_matrix_form(dynamics):
    cq = condensed_qp(dynamics, 20, DT, 1.0, 0.1, 10.0)
    rng = np.random.default_rng(0)
    g = rng.normal(size=(7, 4))[:, ::2]  # strided
    v0 = rng.normal(size=(7, 2)).astype(np.float32)
    g.flags.writeable = False
    expect = g @ cq.Fg.T + v0.astype(float) @ cq.Fv0.T
    np.testing.assert_allclose(cq.linear_cost(g, v0), expect, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cq.linear_cost(g.tolist(), v0.tolist()), expect, rtol=1e-12, atol=1e-12)


def test_failed_solves_have_no_plan_and_take_the_safe_step():
    p, t, cells = _crowded(2, n=10)
    t[:5] = p[:5]  # at their targets: solved in one iteration; the rest need more than the limit
    sc = scenarios.Scenario(
        name="t", starts=p, goals=p + [100.0, 0.0], dt=DT, safety_radius=RS, max_speed=1.0, goal_tolerance=0.05
    )
    ctrl = make_controller("mpc", iter_limit=2)
    ctrl.reset(sc)
    out = ctrl.step(StepInput(p, t, cells, 0))
    flags = ctrl._batch.flags
    assert (flags != SOLVED).any() and (flags == SOLVED).any()
    plan = ctrl.diagnostics.last_plan
    np.testing.assert_array_equal(np.isfinite(plan).all(axis=(1, 2)), flags == SOLVED)
    assert np.isnan(ctrl.diagnostics.last_inputs[flags != SOLVED]).all()
    assert out.solver_failures == int((flags != SOLVED).sum())
    assert inside_cells(cell_halfplanes(cells), out.positions, tol=1e-9).all()


def test_reversed_targets_hot_start_costs_no_more_than_a_cold_start():
    """Targets turned by 180 degrees make every stored speed-octagon vertex wrong (lambda* < 0 on
    most of the hot-started rows): they leave together at the first zero step, so the hot start
    costs about a cold start (here at most two iterations more; dropping them one lambda* solve at
    a time cost 1.6x a cold start), and the optimum equals the cold start's and DAQP's, every plan in its cell."""
    p, _, cells = _crowded(11, n=10, spread=2.5)
    n = len(p)
    cq = condensed_qp("single_integrator", 20, DT, 1.0, 0.1, 10.0)
    hp = cell_halfplanes(cells)
    b_rel = np.where(hp.mask, hp.b - np.einsum("nkd,nd->nk", hp.A, p) - 1e-3, np.inf)
    z = np.zeros((n, 2))
    lim, off = cq.limits(np.ones(n), 2.0), cq.offsets(z)
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.3
    away = 8.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    hot = BatchedQP(cq.pattern)
    first = hot.solve(cq.linear_cost(away, z), hp.A, b_rel, lim, off, hp.empty)
    assert (hot._ws_n >= 20).all() and (hot._ws_n == 40).sum() >= 5  # octagon vertices at most stages
    t = p - away
    f = cq.linear_cost(t - p, z)
    sol = hot.solve(f, hp.A, b_rel, lim, off, hp.empty)
    cold = BatchedQP(cq.pattern, hot_start=False).solve(f, hp.A, b_rel, lim, off, hp.empty)
    u_daqp, ok = CondensedSingleIntegrator(20, DT, 1.0, 0.1, 10.0, hp.n_rows, n, APO).solve(hp, p, t, 1e-3)
    assert (first.flags == SOLVED).all() and (sol.flags == SOLVED).all() and ok.all()
    np.testing.assert_allclose(sol.channels[:, 0].reshape(n, -1), u_daqp, atol=1e-7)
    np.testing.assert_allclose(sol.channels, cold.channels, atol=1e-9)
    assert max_violation(hp, p[:, None] + sol.channels[:, 1]).max() <= -1e-3 + 1e-9
    assert (sol.iterations <= cold.iterations + 2).all(), (sol.iterations, cold.iterations)
