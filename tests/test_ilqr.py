"""iLQR barrier controller: derivatives vs finite differences, optima, scenarios."""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
from scipy import sparse

from bvcnav import Simulator, compute_cells, scenarios, simulate
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.ilqr import (
    BarrierProblem,
    ilqr_solve,
    ilqr_solve_numpy,
    interior_inputs,
    rollout,
    stage_derivatives,
    trajectory_cost,
)
from bvcnav.geometry.halfplanes import cell_halfplanes
from bvcnav.geometry.polygon import polygon_halfplanes

RS = 0.2
DT = 0.2


def _problem(T=6, mu=1e-2, targets=None, v_max=1.0):
    p = np.array([[0.0, 0.0], [1.0, 0.6], [-0.2, 1.2], [1.5, -0.9]])
    g = np.array([[3.0, 2.5], [0.4, 0.5], [-2.0, 0.1], [1.2, -1.0]]) if targets is None else targets
    cells = compute_cells(p, RS, bounds=open_plane_bounds(p, g))
    hp = cell_halfplanes(cells)
    pb = BarrierProblem(hp.A, hp.b, hp.mask, p, g, DT, v_max, 1.0, 0.1, 10.0, mu)
    u0 = interior_inputs(cells, hp, p, T, DT, v_max)
    return pb, u0, cells


def test_interior_start_is_strictly_feasible():
    pb, u0, _ = _problem()
    assert np.isfinite(trajectory_cost(pb, rollout(pb.x0, u0, DT), u0)).all()


def test_stage_derivatives_match_finite_differences():
    pb, u0, _ = _problem(mu=0.05)
    rng = np.random.default_rng(0)
    u = u0 + 0.05 * rng.standard_normal(u0.shape)
    x = rollout(pb.x0, u, DT)
    assert np.isfinite(trajectory_cost(pb, x, u)).all()
    lx, lxx, lu, luu = stage_derivatives(pb, x, u)
    h = 1e-6
    for t in range(x.shape[1]):
        for d in range(2):
            e = np.zeros_like(x)
            e[:, t, d] = h
            fd = (trajectory_cost(pb, x + e, u) - trajectory_cost(pb, x - e, u)) / (2 * h)
            np.testing.assert_allclose(lx[:, t, d], fd, rtol=1e-5, atol=1e-6)
            gp = stage_derivatives(pb, x + e, u)[0][:, t]
            gm = stage_derivatives(pb, x - e, u)[0][:, t]
            np.testing.assert_allclose(lxx[:, t, :, d], (gp - gm) / (2 * h), rtol=1e-5, atol=1e-5)
    for t in range(u.shape[1]):
        for d in range(2):
            e = np.zeros_like(u)
            e[:, t, d] = h
            fd = (trajectory_cost(pb, x, u + e) - trajectory_cost(pb, x, u - e)) / (2 * h)
            np.testing.assert_allclose(lu[:, t, d], fd, rtol=1e-5, atol=1e-6)
            gp = stage_derivatives(pb, x, u + e)[2][:, t]
            gm = stage_derivatives(pb, x, u - e)[2][:, t]
            np.testing.assert_allclose(luu[:, t, :, d], (gp - gm) / (2 * h), rtol=1e-5, atol=1e-5)


def test_unconstrained_limit_matches_lq_optimum():
    # targets well inside the cells and a huge speed limit: the barriers are
    # negligible and the optimum is the LQ solution of a linear system in u
    g = np.array([[0.1, 0.05], [0.95, 0.55], [-0.15, 1.1], [1.45, -0.85]])
    T = 6
    pb, u0, _ = _problem(T=T, targets=g, v_max=50.0)
    res = ilqr_solve(pb, u0, mu_schedule=(1e-3, 1e-6, 1e-9), iters_per_mu=10)
    L = np.tril(np.ones((T, T)))
    w = np.full(T, 1.0)
    w[-1] = 10.0
    # J(u) = sum_t w_t ||x0 + dt L u - g||^2 + r ||u||^2 per axis
    H = DT**2 * L.T @ np.diag(w) @ L + 0.1 * np.eye(T)
    for i in range(len(g)):
        rhs = DT * L.T @ np.diag(w) @ (g[i] - pb.x0[i])[None, :].repeat(T, 0)
        u_star = np.linalg.solve(H, rhs)
        np.testing.assert_allclose(res.u[i], u_star, atol=1e-5)


def _reference_socp(x0, goal, A, b, T, v_max=1.0):
    """Robot 0's barrier-free problem as a second-order cone program (Clarabel).

    min sum_t w_t |p_t - g|^2 + 0.1 |u_t|^2  s.t.  A p_t <= b,  |u_t| <= v_max,
    with p_t = x0 + dt sum_{s<=t} u_s. Strongly convex, so the optimum is unique
    and an interior-point solver reaches it to ~1e-8 on any release.
    """
    w = np.full(T, 1.0)
    w[-1] = 10.0
    M = DT * np.kron(np.tril(np.ones((T, T))), np.eye(2))  # (2T, 2T): u -> p - x0
    W = np.kron(np.diag(w), np.eye(2))
    H = M.T @ W @ M + 0.1 * np.eye(2 * T)
    q = 2.0 * M.T @ W @ np.tile(x0 - goal, T)
    A_cell = np.kron(np.eye(T), A) @ M  # cell rows for every p_t
    b_cell = np.tile(b - A @ x0, T)
    rows, rhs = [A_cell], [b_cell]
    cones = [clarabel.NonnegativeConeT(len(b_cell))]
    for t in range(T):  # s = (v_max, u_t) in the second-order cone
        blk = np.zeros((3, 2 * T))
        blk[1, 2 * t] = blk[2, 2 * t + 1] = -1.0
        rows.append(blk)
        rhs.append(np.array([v_max, 0.0, 0.0]))
        cones.append(clarabel.SecondOrderConeT(3))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    solver = clarabel.DefaultSolver(
        sparse.triu(sparse.csc_matrix(2.0 * H)).tocsc(),
        q,
        sparse.csc_matrix(np.vstack(rows)),
        np.concatenate(rhs),
        cones,
        settings,
    )
    sol = solver.solve()
    assert str(sol.status) in ("Solved", "AlmostSolved"), sol.status
    u = np.asarray(sol.x)
    return x0 + (M @ u).reshape(T, 2), u


def test_matches_constrained_reference():
    T = 6
    pb, u0, cells = _problem(T=T)
    res = ilqr_solve(pb, u0, mu_schedule=(1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6), iters_per_mu=15)
    i = 0  # robot 0's target (3, 2.5) lies outside its cell: the cell constraint is active
    A, b = polygon_halfplanes(cells.cell(i))
    ref_pos, ref_u = _reference_socp(pb.x0[i], pb.goal[i], A, b, T)
    # the reference is feasible and the cell constraint binds (not a trivial optimum)
    slack = b[None] - ref_pos @ A.T
    assert slack.min() > -1e-7 and slack.min() < 1e-4
    assert np.linalg.norm(ref_u.reshape(T, 2), axis=1).max() <= 1.0 + 1e-7
    # a barrier at mu = 1e-6 lies within ~sqrt(mu) of the constrained optimum
    np.testing.assert_allclose(res.x[i, 1:], ref_pos, atol=2e-3)
    # the barrier keeps every iterate strictly inside
    assert ((b[None] - res.x[i, 1:] @ A.T) > 0).all()


def test_batched_equals_one_at_a_time():
    pb, u0, _ = _problem()
    full = ilqr_solve(pb, u0)
    for i in range(len(pb.x0)):
        sub = BarrierProblem(
            pb.A[i : i + 1],
            pb.b[i : i + 1],
            pb.mask[i : i + 1],
            pb.x0[i : i + 1],
            pb.goal[i : i + 1],
            DT,
            pb.v_max,
            pb.q,
            pb.r,
            pb.qf,
            pb.mu,
        )
        one = ilqr_solve(sub, u0[i : i + 1])
        np.testing.assert_allclose(one.x[0], full.x[i], atol=1e-9)


def test_cost_never_increases():
    pb, u0, _ = _problem()
    J0 = trajectory_cost(pb.with_mu(1e-1), rollout(pb.x0, u0, DT), u0)
    res = ilqr_solve(pb, u0, mu_schedule=(1e-1,), iters_per_mu=5)
    assert (res.cost <= J0 + 1e-12).all()


@pytest.mark.parametrize("opts", [{}, {"horizon": 10, "iters_per_mu": 3}])
def test_ilqr_runs_intersection(opts):
    res = simulate(scenarios.intersection(), "ilqr", **opts)
    assert res.metrics["success"]
    assert res.metrics["min_distance"] >= 0.4
    assert res.metrics["collisions"] == 0
    v = np.linalg.norm(np.diff(res.positions, axis=0), axis=2) / res.scenario.dt
    assert v.max() <= res.scenario.max_speed + 1e-9


@pytest.mark.parametrize("steps", [0, 40, 120])
def test_compiled_iterates_equal_numpy_reference(steps):
    # snapshots of a circle run: free motion, then the crowded centre (cells and speed bind)
    sc = scenarios.circle(n=24, radius=4.0)
    sim = Simulator(sc, "geometric")
    for _ in range(steps):
        sim.step()
    hp = cell_halfplanes(sim.cells)
    pb = BarrierProblem(hp.A, hp.b, hp.mask, sim.positions, sim.targets, sc.dt, sc.max_speed, 1.0, 0.1, 10.0, 0.1)
    u0 = interior_inputs(sim.cells, hp, sim.positions, 20, sc.dt, sc.max_speed)
    for opts in ({"iters_per_mu": 6}, {"mu_schedule": (1e-1,), "iters_per_mu": 3}):
        ref = ilqr_solve_numpy(pb, u0, **opts)
        got = ilqr_solve(pb, u0, **opts)
        assert got.iterations == ref.iterations
        np.testing.assert_allclose(got.x, ref.x, atol=1e-9)
        np.testing.assert_allclose(got.u, ref.u, atol=1e-9)
        # the log barrier amplifies the last bits of slacks near a cell edge (1.5e-11 relative seen)
        np.testing.assert_allclose(got.cost, ref.cost, rtol=1e-9, atol=1e-9)
        # every iterate stays strictly inside the cells (the barrier's guarantee)
        s = hp.b[:, None, :] - np.einsum("nkd,ntd->ntk", hp.A, got.x[:, 1:])
        assert (np.where(hp.mask[:, None, :], s, 1.0) > 0).all()


def test_compiled_threads_equal_serial(monkeypatch):
    from bvcnav.controllers import ilqr

    pb, u0, _ = _problem()
    monkeypatch.setattr(ilqr, "PARALLEL_MIN_N", 10**9)
    a = ilqr_solve(pb, u0)
    monkeypatch.setattr(ilqr, "PARALLEL_MIN_N", 1)
    b = ilqr_solve(pb, u0)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.isfinite(a.cost).all()
