"""The batched 3D MPC solve (bvcnav.space3d.qp_batch3d) against per-robot DAQP.

Zhou et al. 2017, Problem 1 in space: the batched dual active-set kernel must
reach DAQP's optimum (the QP is strictly convex, so the optimum is unique), and
every executed step must stay inside the robot's buffered cell, so pairs stay
>= 2 r_s apart in the downwash-scaled metric (Lemma 1, Theorem 1).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav.controllers.qp_batch import BatchedQP
from bvcnav.space3d import Simulator3D, builtin
from bvcnav.space3d.cells import box_halfspaces, buffered_cells_3d, scale_z
from bvcnav.space3d.mpc import MPC3D
from bvcnav.tolerances import INSIDE_TOL

R = 0.2
#: agreement of the executed steps, m (the kernel stops at 1e-9 row violation in steps of 0.2 m)
STEP_ATOL = 1e-7


def _crowd(n: int, seed: int, density: float, downwash: float) -> tuple[np.ndarray, float]:
    """n robots in a cube of half side ``side``, pairwise >= 2 r_s (+ 1 mm) apart in the scaled metric.

    ``density``: cube volume per robot in units of (2 r_s)^3 (>= 4: rejection sampling ends quickly).
    """
    side = 0.5 * 2 * R * (density * n * downwash) ** (1 / 3)
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        x = rng.uniform(-side, side, 3)
        if all(np.linalg.norm(scale_z(x - y, downwash)) >= 2 * R + 1e-3 for y in pts):
            pts.append(x)
    return np.array(pts), side


def _inside_and_apart(cells, p, p_next, downwash):
    assert np.array_equal(cells.positions, p)
    assert cells.violation(p_next).max() <= INSIDE_TOL  # every robot inside its own cell
    d = np.linalg.norm(scale_z(p_next[:, None] - p_next[None], downwash), axis=2)
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 2 * R - 1e-9


crowds = st.tuples(
    st.integers(2, 40),  # robots
    st.integers(0, 2**31 - 1),  # seed
    st.sampled_from([4.0, 8.0, 30.0]),  # cube volume per robot / (2 r_s)^3 (dense to sparse)
    st.sampled_from([1.0, 2.0]),  # downwash
    st.booleans(),  # a box workspace
    st.sampled_from([1, 5, 10]),  # horizon
)


@settings(max_examples=40, deadline=None)
@given(crowds)
def test_batched_steps_equal_daqp_and_stay_in_their_cells(cfg):
    n, seed, density, c, boxed, T = cfg
    p, side = _crowd(n, seed, density, c)
    ws = box_halfspaces([-side - 0.3] * 3, [side + 0.3] * 3) if boxed else None
    cells = buffered_cells_3d(p, R, downwash=c, workspace=ws)
    rng = np.random.default_rng(seed + 1)
    targets = p + rng.uniform(-4, 4, p.shape) * rng.uniform(0, 1, (n, 1))
    batch, ref = MPC3D(horizon=T), MPC3D(horizon=T, solver="daqp")
    xb, fb = batch.step(cells, targets, 1.0, 0.2)
    xd, fd = ref.step(cells, targets, 1.0, 0.2)
    assert fb == fd
    np.testing.assert_allclose(xb, xd, rtol=0, atol=STEP_ATOL)
    _inside_and_apart(cells, p, xb, c)


def test_hot_started_steps_equal_daqp_along_a_run():
    # the sphere swap of 40 robots with the batched MPC; every step re-solved by DAQP on the same cells
    sim = Simulator3D(builtin.sphere(n=40), "mpc")
    ref = MPC3D(solver="daqp")
    sc = sim.scenario
    iters = []
    for _ in range(60):
        p, cells, targets = sim.positions.copy(), sim.cells, sim.targets
        xd, _ = ref.step(cells, targets, sc.max_speed, sc.dt)
        xb = sim.step().copy()
        iters.append(sim._mpc.iterations.mean())
        np.testing.assert_allclose(xb, xd, rtol=0, atol=STEP_ATOL)
        _inside_and_apart(cells, p, xb, sc.downwash)
    assert np.mean(iters[10:]) < 0.5 * iters[0]  # the hot start saves iterations once the run settles


def test_cold_and_hot_starts_reach_the_same_optimum():
    sc = builtin.layers(per_layer=9)
    p = np.array(sc.starts)
    cells = buffered_cells_3d(p, sc.safety_radius, downwash=sc.downwash, workspace=sc.workspace_halfspaces)
    goals = np.array(sc.goals)
    hot, cold = MPC3D(), MPC3D(hot_start=False)
    for k in range(3):  # the same problem again: the hot start begins at its optimum
        xh, _ = hot.step(cells, p + (0.3 + 0.2 * k) * (goals - p), sc.max_speed, sc.dt)
        xc, _ = cold.step(cells, p + (0.3 + 0.2 * k) * (goals - p), sc.max_speed, sc.dt)
        np.testing.assert_allclose(xh, xc, rtol=0, atol=STEP_ATOL)
    assert hot.iterations.sum() < cold.iterations.sum()


def test_plans_do_not_depend_on_the_scale_and_inputs_are_not_modified():
    p, _ = _crowd(20, 3, 8.0, 1.0)
    targets = -p
    cells = buffered_cells_3d(p, R)
    x1, _ = MPC3D().step(cells, targets, 1.0, 0.2)
    k = 7.0
    big = buffered_cells_3d(k * p, k * R)
    ro = (k * targets).copy()
    ro.setflags(write=False)
    xk, _ = MPC3D().step(big, ro, k * 1.0, 0.2)
    np.testing.assert_allclose(xk, k * x1, rtol=0, atol=k * STEP_ATOL)
    np.testing.assert_array_equal(ro, -k * p)


def test_a_cell_too_tight_to_plan_falls_back_to_the_geometric_step():
    # two robots touching (2 r_s + 1e-4 m): their cells leave no room for the 1 mm plan margin
    p = np.array([[0.0, 0.0, 0.0], [2 * R + 1e-4, 0.0, 0.0], [5.0, 0.0, 0.0]])
    cells = buffered_cells_3d(p, R)
    x, failures = MPC3D().step(cells, p + [1.0, 0.0, 0.0], 1.0, 0.2)
    assert failures == 2
    _inside_and_apart(cells, p, x, 1.0)
    assert x[2, 0] > p[2, 0] + 0.1  # the free robot still moves


def test_unknown_solver_and_2d_workspace_with_3d_rows_are_refused():
    with pytest.raises(ValueError, match="^solver: expected one of batch, daqp, got 'osqp'"):
        MPC3D(solver="osqp")
    with pytest.raises(ValueError, match="^solver: expected one of batch, daqp"):
        Simulator3D(builtin.sphere(n=10), "mpc", solver="qp")
    m = MPC3D(horizon=2)
    m._setup(0.2)
    assert m._batch is not None
    with pytest.raises(ValueError, match="^pattern: expected rows of dimension"):
        BatchedQP(m._batch.pattern)
