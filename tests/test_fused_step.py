"""The one-pass cells + geometric step against the two-pass path it replaces, bit for bit.

``geometric_cells_step`` clips each robot's buffered Voronoi cell into a scratch
polygon and takes Zhou's capped step toward its closest point at once; the
simulator uses it for the plain geometric controller. It must give exactly the
next positions of ``geometric_step(compute_cells(...))``, keep every robot in its
own cell (Zhou et al. 2017, Theorem 1), and the branch-free Sutherland-Hodgman
clip under both must equal the branching one it replaced.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit
from scipy.spatial.distance import pdist

from bvcnav import Simulator, compute_cells, scenarios, set_threads
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_cells_step, geometric_step
from bvcnav.geometry.clipping import clip_buffer
from bvcnav.geometry.polygon import points_in_polygon
from bvcnav.metrics import separation
from bvcnav.threads import PARALLEL_MIN_N

from .test_cells import collision_free


@njit(cache=True)
def _clip_buffer_branching(buf, src, m, nx, ny, c):
    """The Sutherland-Hodgman clip with branches, as before the branch-free one (the reference)."""
    outside = False
    for k in range(m):
        s = nx * buf[src, 0, k] + ny * buf[src, 1, k] - c
        buf[src, 2, k] = s
        if s > 0.0:
            outside = True
    if not outside:
        return -1
    dst = 1 - src
    q = 0
    s1 = buf[src, 2, 0]
    for k in range(m):
        k2 = k + 1 if k + 1 < m else 0
        s2 = buf[src, 2, k2]
        x1 = buf[src, 0, k]
        y1 = buf[src, 1, k]
        if s1 <= 0.0:
            buf[dst, 0, q] = x1
            buf[dst, 1, q] = y1
            q += 1
        if (s1 <= 0.0) != (s2 <= 0.0):
            t = s1 / (s1 - s2)
            buf[dst, 0, q] = x1 + t * (buf[src, 0, k2] - x1)
            buf[dst, 1, q] = y1 + t * (buf[src, 1, k2] - y1)
            q += 1
        s1 = s2
    return q


@njit(cache=True)
def _clip_branch_free(buf, src, m, nx, ny, c):
    return clip_buffer(buf, src, m, nx, ny, c)


@settings(max_examples=300, deadline=None)
@given(
    st.integers(3, 12),
    st.integers(0, 2**32 - 1),
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, 1.0, -0.5]),  # planes through vertices, parallel to edges
)
def test_branch_free_clip_equals_branching_clip(m, seed, c, snap):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, m))
    poly = np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(0.5, 2.0)
    if snap:  # axis-aligned lines through a vertex: zero signed distances, s1 == s2 on edges
        poly = np.round(poly * 4) / 4
    a = rng.uniform(0, 2 * np.pi)
    nx, ny = (np.cos(a), np.sin(a)) if not snap else (1.0, 0.0)
    cc = poly[0, 0] if snap else c
    size = 2 * m + 2
    ref = np.zeros((2, 3, size))
    ref[0, 0, :m], ref[0, 1, :m] = poly[:, 0], poly[:, 1]
    new = ref.copy()
    q_ref = _clip_buffer_branching(ref, 0, m, nx, ny, cc)
    q_new = _clip_branch_free(new, 0, m, nx, ny, cc)
    assert q_new == q_ref
    if q_ref > 0:  # the kept polygon, bit for bit
        np.testing.assert_array_equal(new[1, :2, :q_ref], ref[1, :2, :q_ref])


@st.composite
def crowds(draw):
    n = draw(st.integers(2, 70))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rs = draw(st.floats(0.05, 0.4))
    pts = collision_free(n, rng, side=draw(st.floats(1.6, 3.0)) * rs * np.sqrt(n) * 2, rs=rs)
    pts = pts + draw(st.sampled_from([0.0, 1234.5, -1e6]))  # the local frame: a shift or none
    targets = pts + rng.uniform(-6, 6, size=(n, 2))
    return pts, targets, rs, draw(st.floats(0.01, 3.0))


@settings(max_examples=80, deadline=None)
@given(crowds())
def test_fused_step_equals_two_pass_and_stays_in_each_cell(case):
    pts, targets, rs, max_step = case
    bounds = open_plane_bounds(pts, targets)
    cells = compute_cells(pts, rs, bounds=bounds)
    ref, proj = geometric_step(cells, pts, targets, max_step)
    got = geometric_cells_step(pts, rs, targets, max_step, bounds=bounds)
    np.testing.assert_array_equal(got.positions, ref)
    assert got.projections == proj
    np.testing.assert_array_equal(got.counts, cells.counts)
    np.testing.assert_array_equal(got.neighbour_idx, cells.neighbour_idx)
    assert got.min_distance == separation(pts, 0.0, cells.neighbour_ptr, cells.neighbour_idx)[0] == pdist(pts).min()
    # safety: every robot inside its own cell, so every pair >= 2 r_s apart (Zhou et al., Theorem 1)
    for i, q in enumerate(got.positions):
        assert points_in_polygon(q[None], cells.cell(i), 1e-9)[0]
    assert pdist(got.positions).min() >= 2 * rs - 1e-9
    assert np.all(np.linalg.norm(got.positions - pts, axis=1) <= max_step + 1e-9)  # (rounding at 1e6 m)


def test_fused_step_in_a_workspace_with_read_only_float32_input_equals_two_pass():
    rng = np.random.default_rng(3)
    pts = collision_free(40, rng, side=4.0, rs=0.2)
    box = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    targets = rng.uniform(-8, 8, (40, 2)).astype(np.float32)
    p32 = pts.astype(np.float32)
    p32.setflags(write=False)
    before = p32.copy()
    step = np.full(40, 0.1)
    ref, _ = geometric_step(compute_cells(p32, 0.2, box), p32, targets, step)
    got = geometric_cells_step(p32, 0.2, targets, step, box)
    np.testing.assert_array_equal(got.positions, ref)
    np.testing.assert_array_equal(p32, before)
    assert pdist(got.positions).min() >= 0.4 - 1e-9
    assert np.all(np.abs(got.positions) <= 5.0 + 1e-12)


def test_fused_step_refuses_unequal_radii():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert geometric_cells_step(pts, [0.1, 0.2, 0.1], pts[::-1], 0.1) is None


def test_fused_step_threaded_equals_serial():
    side = int(np.ceil(np.sqrt(PARALLEL_MIN_N))) + 1
    g = np.stack(np.meshgrid(np.arange(float(side)), np.arange(float(side))), -1).reshape(-1, 2)
    pts = g + np.random.default_rng(1).uniform(-0.2, 0.2, g.shape)
    targets = pts[::-1] + 0.3
    try:
        set_threads(1)
        serial = geometric_cells_step(pts, 0.2, targets, 0.2)
        set_threads(None)
        threaded = geometric_cells_step(pts, 0.2, targets, 0.2)
    finally:
        set_threads(None)
    cells = compute_cells(pts, 0.2)
    ref, _ = geometric_step(cells, pts, targets, 0.2)
    np.testing.assert_array_equal(threaded.positions, serial.positions)
    np.testing.assert_array_equal(serial.positions, ref)
    shortest = separation(pts, 0.0, cells.neighbour_ptr, cells.neighbour_idx)[0]
    assert threaded.min_distance == serial.min_distance == shortest
    assert pdist(serial.positions).min() >= 0.4 - 1e-9


def _run(sc, fused: bool, steps: int, monkeypatch):
    if not fused:
        monkeypatch.setattr(Simulator, "_fused_step", lambda self, p, t, region: None)
    sim = Simulator(sc)
    for _ in range(steps):
        if sim.done:
            break
        sim.step()
    monkeypatch.undo()
    return sim.result()


@pytest.mark.parametrize(
    "sc",
    [
        scenarios.circle(60, seed=0),
        scenarios.random(80, seed=1),
        scenarios.intersection(),
        scenarios.cross_convex(),
        scenarios.bottleneck(),
    ],
    ids=["circle60", "random80", "intersection", "convex", "regions"],
)
def test_simulator_fused_path_gives_the_same_run(sc, monkeypatch):
    a = _run(sc, True, 120, monkeypatch)
    b = _run(sc, False, 120, monkeypatch)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.metrics["min_distance"] == b.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    assert a.metrics["collisions"] == b.metrics["collisions"] == 0
    assert a.steps > 0 and np.linalg.norm(a.positions[-1] - a.positions[0], axis=1).max() > 0  # they moved


def test_simulator_fused_steps_stay_in_cells_and_cells_stay_available():
    sc = scenarios.random(60, seed=4)
    sim = Simulator(sc)
    for _ in range(40):
        p = sim.positions.copy()
        cells = sim.world.cells(p, sim.targets)  # independent of the simulator's cache and triangulation
        q = sim.step()
        for i in range(len(p)):  # Zhou et al., Theorem 1: each move stays in the robot's own cell
            assert points_in_polygon(q[i][None], cells.cell(i), 1e-9)[0]
        assert pdist(q).min() >= 2 * sc.safety_radius - 1e-9
    lazy = sim.cells  # cells of the current positions, on demand
    assert lazy.n_robots == sim.n_robots
    assert all(points_in_polygon(sim.positions[i][None], lazy.cell(i), 1e-9)[0] for i in range(sim.n_robots))


def test_simulator_fused_path_counts_collisions_of_measured_positions(monkeypatch):
    sc = scenarios.random(30, seed=5)
    p = np.array(sc.starts, dtype=float)
    p[1] = p[0] + [0.5 * sc.safety_radius, 0.0]  # a measured configuration with one pair too close
    got = []
    for fused in (True, False):
        if not fused:
            monkeypatch.setattr(Simulator, "_fused_step", lambda self, p, t, region: None)
        sim = Simulator(sc)
        with pytest.warns(RuntimeWarning, match="1 pair"):
            sim.step(positions=p)
        for _ in range(5):
            sim.step()
        got.append(sim.result())
    a, b = got
    assert a.metrics["collisions"] == b.metrics["collisions"] >= 1
    assert a.metrics["min_distance"] == b.metrics["min_distance"] < 2 * sc.safety_radius
    np.testing.assert_array_equal(a.positions, b.positions)
