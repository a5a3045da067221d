"""Kinetic Delaunay neighbours give the same cells as a fresh triangulation, step after step."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import compute_cells, scenarios
from bvcnav.cells import open_plane_bounds
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.kinetic import KineticDelaunay

pytest.importorskip("triangle")


def same_cells(a, b, tol=1e-9):
    assert np.array_equal(a.counts, b.counts)
    for i in range(a.n_robots):
        x, y = np.sort(a.cell(i), axis=0), np.sort(b.cell(i), axis=0)
        assert np.allclose(x, y, atol=tol), f"cell {i} differs"


def run_and_compare(sc, steps, jitter=0.0, seed=0):
    """Move robots with the geometric controller; compare kinetic vs fresh cells every step."""
    rng = np.random.default_rng(seed)
    kd = KineticDelaunay()
    p = np.array(sc.starts)
    for _ in range(steps):
        if sc.workspace is not None:
            region, bounds = sc.workspace, None
        else:
            bounds = open_plane_bounds(p, sc.goals)
            region = bounds
        graph = kd.neighbours(p, region.min(axis=0), region.max(axis=0), sc.safety_radius)
        # None: repairs backed off, the caller triangulates afresh (tested elsewhere)
        fast = compute_cells(p, sc.safety_radius, sc.workspace, bounds=bounds, neighbour_graph=graph)
        ref = compute_cells(p, sc.safety_radius, sc.workspace, bounds=bounds, neighbours="triangle")
        same_cells(fast, ref)
        # a crowd that really crosses: targets = goals plus a random push
        targets = sc.goals + rng.normal(scale=jitter, size=p.shape)
        p, _ = geometric_step(ref, p, targets, sc.max_speed * sc.dt)
    return kd


@pytest.mark.parametrize(
    "sc,steps",
    [
        (scenarios.random(400, seed=2), 80),
        (scenarios.circle(300, radius=60.0, seed=1), 80),
        # perfectly co-circular: every incircle sign is near zero; exact predicates decide them
        (scenarios.circle(64, radius=12.8, perturbation=0.0, center_radius=None), 60),
    ],
    ids=["random-400", "circle-300", "symmetric-64"],
)
def test_kinetic_cells_equal_fresh_cells_over_a_run(sc, steps):
    kd = run_and_compare(sc, steps, jitter=0.3)
    assert kd.repairs + kd.rebuilds + kd.static_steps == steps
    assert kd.repairs > steps // 2  # the repair path really ran


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31), st.integers(60, 300), st.floats(0.05, 1.0))
def test_kinetic_matches_fresh_on_random_crowds(seed, n, jitter):
    sc = scenarios.random(n, seed=seed)
    run_and_compare(sc, 12, jitter=jitter, seed=seed)


@pytest.mark.parametrize(
    "make",
    [
        lambda: scenarios.obstacles(n=80, seed=2),
        lambda: scenarios.random(150, seed=5),
        lambda: scenarios.circle(120, radius=24.0),
    ],
    ids=["obstacles-80 (base polygons)", "random-150 (workspace)", "circle-120 (open plane)"],
)
def test_simulate_with_kinetic_neighbours_matches_static(make):
    """Same run with both neighbour paths: identical to rounding for the first steps, and safe."""
    from bvcnav import simulate

    sc = make()
    assert sc.n_robots > 48  # above SMALL_N, so the kinetic path is used

    a = simulate(sc, neighbours="kinetic", max_steps=25)
    b = simulate(sc, neighbours="triangle", max_steps=25)
    assert np.allclose(a.positions, b.positions, atol=1e-6)
    full = simulate(sc, neighbours="kinetic")
    assert full.metrics["success"] and full.metrics["collisions"] == 0
    assert full.metrics["workspace_violations"] == 0


def test_threaded_repair_of_a_large_crowd_matches_fresh_cells():
    """Above the threading threshold the triangle classification runs in parallel."""
    from bvcnav.threads import PARALLEL_MIN_N

    kd = run_and_compare(scenarios.random(PARALLEL_MIN_N + 1000, seed=3), 6, jitter=0.3, seed=3)
    assert kd.repairs >= 4


def test_threaded_and_serial_triangle_flags_agree():
    from bvcnav.geometry.kinetic import _flags_kernel, _flags_kernel_threaded

    sc = scenarios.random(3000, seed=4)
    kd = KineticDelaunay()
    p = np.array(sc.starts)
    lo, hi = sc.workspace.min(axis=0), sc.workspace.max(axis=0)
    kd.neighbours(p, lo, hi, sc.safety_radius)
    moved = np.vstack([p + np.random.default_rng(4).normal(scale=0.3, size=p.shape), kd._sentinels])
    serial = _flags_kernel(moved, kd._tri, kd._nbr)
    threaded = _flags_kernel_threaded(moved, kd._tri, kd._nbr, 2)
    assert np.array_equal(serial, threaded)
    assert (serial & 1).any() and (serial & 14).any()  # the move inverted some triangles and broke some edges


def test_neighbour_lists_are_the_delaunay_graph_of_robots_and_sentinels():
    import triangle

    sc = scenarios.random(500, seed=7)
    p = np.array(sc.starts)
    kd = KineticDelaunay()
    lo, hi = sc.workspace.min(axis=0), sc.workspace.max(axis=0)
    kd.neighbours(p, lo, hi, sc.safety_radius)
    q = p + np.random.default_rng(7).normal(scale=0.2, size=p.shape)  # one repaired step
    ptr, idx = kd.neighbours(q, lo, hi, sc.safety_radius)
    assert kd.repairs == 1
    edges = triangle.triangulate({"vertices": np.vstack([q, kd._sentinels])}, "Qe")["edges"]
    edges = edges[(edges < len(q)).all(axis=1)]
    ref = {(min(a, b), max(a, b)) for a, b in edges.tolist()}
    rows = np.repeat(np.arange(len(q)), np.diff(ptr))
    got = {(min(a, b), max(a, b)) for a, b in zip(rows.tolist(), idx.tolist())}
    assert got == ref
    assert len(idx) == 2 * len(ref)  # symmetric, no duplicates


def test_auto_repairs_from_kinetic_min_n_and_matches_fresh(monkeypatch):
    """simulate's default switches to the kinetic repair at KINETIC_MIN_N robots, with the same run."""
    from bvcnav import simulate
    from bvcnav.simulation import KINETIC_MIN_N

    calls = []
    original = KineticDelaunay.neighbours

    def counting(self, *args):
        calls.append(1)
        return original(self, *args)

    monkeypatch.setattr(KineticDelaunay, "neighbours", counting)
    sc = scenarios.random(KINETIC_MIN_N, seed=11)
    auto = simulate(sc, max_steps=6)
    assert len(calls) >= 6  # every step's cells came from the kinetic path
    calls.clear()
    fresh = simulate(sc, max_steps=6, neighbours="triangle")
    assert calls == []
    assert np.allclose(auto.positions, fresh.positions, atol=1e-9)
    assert auto.metrics["collisions"] == 0 and auto.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    calls.clear()
    simulate(scenarios.random(KINETIC_MIN_N - 1, seed=11), max_steps=2)
    assert calls == []  # below the threshold: a fresh triangulation


def test_robots_moved_in_place_are_repaired_correctly():
    """The caller may move its own array in place between calls (no aliasing of 'old')."""
    rng = np.random.default_rng(5)
    sc = scenarios.random(400, seed=5)
    p = np.array(sc.starts)
    lo, hi = sc.workspace.min(axis=0) - 5, sc.workspace.max(axis=0) + 5
    kd = KineticDelaunay()
    kd.neighbours(p, lo, hi, sc.safety_radius)
    for scale in (0.02, 0.1, 0.3, 0.6):
        p += rng.normal(scale=scale, size=p.shape)  # in place
        graph = kd.neighbours(p, lo, hi, sc.safety_radius)
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        fast = compute_cells(p, 0.0, bounds=box, neighbour_graph=graph)
        ref = compute_cells(p, 0.0, bounds=box, neighbours="all_pairs")
        same_cells(fast, ref)
    assert kd.repairs >= 1


def test_untangling_never_corrupts_links_when_a_robot_jumps_past_a_neighbour():
    """A robot moved far across a neighbour (often one of degree 3) must not leave twin
    triangles behind: every repair either succeeds with a consistent Delaunay mesh or fails
    cleanly with the mesh unchanged."""
    import triangle

    from bvcnav.geometry.kinetic import _flags_kernel, _repair

    rng = np.random.default_rng(0)
    lo, hi = np.zeros(2), np.full(2, 10.0)
    outcomes = {0: 0, 1: 0, 3: 0}
    for _ in range(400):
        n = int(rng.integers(5, 40))
        p = rng.uniform(0, 10, (n, 2))
        kd = KineticDelaunay()
        kd.neighbours(p, lo, hi, 0.0)
        tri, nbr = kd._tri.copy(), kd._nbr.copy()
        deg = np.bincount(tri.ravel(), minlength=n + 4)[:n]
        low = np.flatnonzero(deg == 3)
        i = int(rng.choice(low)) if len(low) and rng.random() < 0.7 else int(rng.integers(n))
        around = tri[np.any(tri == i, axis=1)].ravel()
        around = around[(around != i) & (around < n)]
        j = int(rng.choice(around))
        q = p.copy()
        q[i] = p[j] + (p[j] - p[i]) * rng.uniform(0.01, 1.5) + rng.normal(scale=0.05, size=2)
        pts = np.vstack([q, kd._sentinels])
        code = _repair(pts, tri, nbr, _flags_kernel(pts, tri, nbr), 10**6)
        assert code in outcomes, f"repair failed with code {code}"
        outcomes[code] += 1
        ref = triangle.triangulate({"vertices": pts}, "Qe")["edges"]
        if code != 0:
            assert np.array_equal(tri, kd._tri) and np.array_equal(nbr, kd._nbr)  # rolled back
        else:  # consistent links and exactly Triangle's Delaunay graph
            for t in range(len(tri)):
                for k in range(3):
                    u = nbr[t, k]
                    assert u < 0 or t in nbr[u]
            mine = {tuple(sorted((a, b))) for t in tri for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
            assert mine == {tuple(sorted(e)) for e in ref.tolist()}
        # the whole path (holding the jumping robot, halved moves) gives Delaunay too
        graph = kd.neighbours(q, lo, hi, 0.0)
        if graph is not None:
            ptr, idx = graph
            rows = np.repeat(np.arange(n), np.diff(ptr))
            # (a jump out of the covered region rebuilds with new sentinels)
            ref = triangle.triangulate({"vertices": np.vstack([q, kd._sentinels])}, "Qe")["edges"]
            robot_edges = {tuple(sorted(e)) for e in ref.tolist() if max(e) < n}
            assert {tuple(sorted((a, b))) for a, b in zip(rows.tolist(), idx.tolist())} == robot_edges
    assert outcomes[0] > 20 and outcomes[1] > 20  # both paths were exercised
