"""The optimising controllers do not depend on the scene's length scale or origin.

A scene scaled by ``L`` (every length and the speed; ``dt`` unchanged) is the
same scene in units of ``r_s`` and ``max_speed dt``. The MPC and iLQR solve
their problems in robot-relative coordinates with every length-valued
constant in units of one step ``max_speed dt`` (docs/controllers.md, "Scale
invariance"), so the scaled scene must take the same number of steps, with
every robot arriving and pairs staying ``>= 2 r_s`` apart (Zhou et al. 2017,
Theorem 1), and every executed step must lie in its buffered Voronoi cell
(Lemma 1) at any scale and offset.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav import Simulator, scenarios
from bvcnav.geometry.halfplanes import cell_halfplanes, max_violation
from bvcnav.scenarios import Scenario
from bvcnav.tolerances import COLLISION_TOL, INSIDE_TOL

#: name -> controller options (the double integrator's acceleration bound scales with the lengths)
CONTROLLERS = {
    "mpc": lambda L: ("mpc", {}),
    "ilqr": lambda L: ("ilqr", {}),
    "mpc_double": lambda L: ("mpc", {"dynamics": "double_integrator", "max_accel": 2.0 * L}),
}


def scaled(sc: Scenario, L: float, offset: float = 0.0) -> Scenario:
    """``sc`` with every length times ``L`` and every coordinate shifted by ``offset`` (m)."""
    return Scenario(
        name=sc.name,
        starts=sc.starts * L + offset,
        goals=sc.goals * L + offset,
        dt=sc.dt,
        safety_radius=sc.safety_radius * L,
        max_speed=sc.max_speed * L,
        goal_tolerance=sc.goal_tolerance * L,
        max_steps=sc.max_steps,
        workspace=None if sc.workspace is None else sc.workspace * L + offset,
    )


def _run(sc: Scenario, ctrl: str, opts: dict):
    sim = Simulator(sc, ctrl, **opts)
    res = sim.run()
    return res.metrics, res.positions


BASE = scenarios.circle(8, radius=2.0, center_radius=None, max_steps=300)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_steps_to_arrival_do_not_depend_on_scale_or_offset(name):
    ctrl, opts = CONTROLLERS[name](1.0)
    ref, ref_traj = _run(BASE, ctrl, opts)
    assert ref["reached"] == BASE.n_robots
    for L, offset in [(0.01, 0.0), (0.05, 0.0), (5.0, 0.0), (100.0, 0.0), (1.0, 1e5), (0.05, 1e5)]:
        ctrl, opts = CONTROLLERS[name](L)
        sc = scaled(BASE, L, offset)
        m, traj = _run(sc, ctrl, opts)
        where = f"{name} at scale {L:g}, offset {offset:g}"
        assert m["reached"] == sc.n_robots, where
        assert abs(m["steps"] - ref["steps"]) <= 1, where
        assert m["collisions"] == 0, where
        assert m["min_distance"] >= 2 * sc.safety_radius - COLLISION_TOL, where
        if len(traj) == len(ref_traj):  # the same trajectories up to scaling (a small share of a step)
            step = BASE.max_speed * BASE.dt
            assert np.abs((traj - offset) / L - ref_traj).max() <= 0.05 * step, where


def test_default_constants_are_the_former_absolute_ones_at_the_default_step():
    from bvcnav.controllers import make_controller

    mpc = make_controller("mpc")
    mpc.reset(BASE)  # max_speed dt = 0.2 m
    assert mpc.cell_margin_ == 1e-3 and mpc.eps_abs_ == 1e-3
    mpc.reset(scaled(BASE, 0.01))
    assert mpc.cell_margin_ == pytest.approx(1e-5, rel=1e-12)
    explicit = make_controller("mpc", cell_margin=2e-3)
    explicit.reset(scaled(BASE, 0.01))
    assert explicit.cell_margin_ == 2e-3  # a given margin stays in metres


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    log_scale=st.floats(-2.0, 2.0),
    offset=st.sampled_from([0.0, 1e5, -3e4]),
    name=st.sampled_from(list(CONTROLLERS)),
    seed=st.integers(0, 2**16),
)
def test_every_step_stays_in_its_cell_at_any_scale(log_scale, offset, name, seed):
    L = 10.0**log_scale
    base = scenarios.random(12, seed=seed, max_steps=40)
    sc = scaled(base, L, offset)
    ctrl, opts = CONTROLLERS[name](L)
    sim = Simulator(sc, ctrl, **opts)
    for _ in range(12):
        hp = cell_halfplanes(sim.cells)
        before = sim.positions.copy()
        sim.step()
        p = sim.positions
        viol = max_violation(hp, p)
        assert (np.where(hp.empty, -np.inf, viol) <= INSIDE_TOL).all()
        rounding = 8 * np.spacing(np.abs(p).max())  # of the coordinates (offsets up to 1e5 m)
        assert (np.linalg.norm(p - before, axis=1) <= sc.max_speed * sc.dt * (1 + 1e-12) + rounding).all()
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 2 * sc.safety_radius - COLLISION_TOL
        if sim.done:
            break


def _scaled_3d(sc, L: float):
    """A 3D scene with every length (and the speed) times ``L``."""
    import dataclasses

    lengths = ("starts", "goals", "safety_radius", "max_speed", "goal_tolerance")
    return dataclasses.replace(sc, **{k: getattr(sc, k) * L for k in lengths})


def test_3d_mpc_takes_the_same_steps_at_any_scale():
    pytest.importorskip("daqp")
    from bvcnav.space3d import builtin, simulate_3d

    base = builtin.sphere(n=12, radius=1.6, max_steps=300)
    ref = simulate_3d(base, "mpc").metrics
    assert ref["success"]
    for L in (0.01, 100.0):
        sc = _scaled_3d(base, L)
        m = simulate_3d(sc, "mpc").metrics
        assert m["success"] and m["collisions"] == 0, L
        assert m["steps"] == ref["steps"], L  # was 58 vs 48 steps at scale 0.01 with a 1 mm margin
        assert m["min_distance"] >= 2 * sc.safety_radius - COLLISION_TOL * L, L


@pytest.mark.parametrize("controller", ["diffdrive", "diffdrive_mpc"])
def test_differential_drive_takes_the_same_steps_at_any_scale(controller):
    runs = []
    for L in (0.01, 1.0, 100.0):
        sc = scaled(BASE, L).replace(kinematics="diff_drive", max_steps=200)
        m = Simulator(sc, controller).run().metrics
        assert m["reached"] == sc.n_robots and m["collisions"] == 0, (controller, L)
        assert m["min_distance"] >= 2 * sc.safety_radius - COLLISION_TOL, (controller, L)
        runs.append(m["steps"])
    assert len(set(runs)) == 1, runs
