"""Via points on a shell round predicted 3D crowds (bvcnav.space3d.via).

Targets only: every executed step must stay in the robot's buffered Voronoi
cell (Zhou et al. 2017, Lemma 1), and symmetric swarms must get through with
fewer stalls than without the rule.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bvcnav.space3d import Simulator3D, builtin, simulate_3d
from bvcnav.space3d.cells import buffered_cells_3d
from bvcnav.space3d.via import spread_normals, via_points_3d

unit_vectors = (
    st.lists(st.tuples(*(st.floats(-1, 1, allow_nan=False) for _ in range(3))), min_size=1, max_size=40)
    .map(np.array)
    .filter(lambda u: (np.linalg.norm(u, axis=1) > 1e-3).all())
)


@given(unit_vectors)
def test_spread_normals_are_unit_normals_and_odd(u):
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    t = spread_normals(u)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
    assert np.abs((t * u).sum(axis=1)).max() < 1e-12  # normal to the heading
    np.testing.assert_allclose(spread_normals(-u), -t, atol=1e-12)  # a head-on pair passes on opposite sides


def test_an_antipodal_swap_gets_via_points_spread_over_a_shell():
    sc = builtin.sphere(n=200)
    clearance = 2 * sc.safety_radius + 2.5 * sc.max_speed * sc.dt
    via = via_points_3d(sc.starts, sc.goals, sc.max_speed, clearance, 4)
    assert np.isfinite(via).all()
    r = np.linalg.norm(via, axis=1)
    shell = clearance * np.sqrt(200 / (0.8 * 4 * np.pi))  # every robot meets all 200 at the centre
    assert np.abs(r - shell).max() < clearance  # on the shell round the crowd point
    d = np.linalg.norm(via[:, None] - via[None], axis=2)
    np.fill_diagonal(d, np.inf)
    assert np.median(d.min(axis=1)) > 0.5 * clearance  # spread, not stacked on one ring


def test_no_via_points_below_the_crowd_size_and_they_scale_with_the_scene():
    s = np.array([[-5.0, 0, 0], [5.0, 0, 0]])
    assert np.isnan(via_points_3d(s, -s, 1.0, 1.0, 4)).all()  # a head-on pair is no crowd
    sc = builtin.sphere(n=40)
    a = via_points_3d(sc.starts, sc.goals, 1.0, 0.9, 4)
    b = via_points_3d(sc.starts * 8.0, sc.goals * 8.0, 8.0, 7.2, 4)
    np.testing.assert_allclose(b, 8.0 * a, rtol=1e-9, atol=1e-9)


def test_symmetric_swaps_arrive_sooner_and_stall_less():
    for n, ratio in ((30, 0.8), (100, 0.97)):
        sc = builtin.sphere(n=n)
        on = simulate_3d(sc).metrics
        off = simulate_3d(sc, deadlock={"via_offset": False}).metrics
        assert on["success"] and on["collisions"] == 0 and on["min_distance"] >= 2 * sc.safety_radius
        assert on["steps"] <= ratio * off["steps"], (n, on["steps"], off["steps"])  # 80 vs 113, 171 vs 181
        assert on["robots_ever_stuck"] < off["robots_ever_stuck"]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**31 - 1), st.integers(11, 30), st.sampled_from(["geometric", "mpc"]))
def test_every_step_with_via_points_stays_in_its_cell(seed, n, controller):
    if controller == "mpc":
        pytest.importorskip("daqp")
    rng = np.random.default_rng(seed)
    sc = builtin.sphere(n=n, seed=rng, radius=float(rng.uniform(1.5, 4.0)) * np.sqrt(n) * 0.4)
    sim = Simulator3D(sc, controller)
    assert np.isfinite(sim._nav.via).any()  # the rule is active in these swaps
    for _ in range(12):
        p = sim.positions.copy()
        cells = buffered_cells_3d(p, sc.safety_radius, downwash=sc.downwash)
        sim.step()
        q = sim.positions
        assert (cells.violation(q) <= 1e-9).all()  # every robot inside its own cell (Lemma 1)
        d = np.linalg.norm(q[:, None] - q[None], axis=2)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 2 * sc.safety_radius - 1e-9
