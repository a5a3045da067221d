"""Multi-threaded kernels give bit-identical results to the serial ones."""

import threading

import numpy as np
import pytest

from bvcnav import compute_cells, scenarios, threads
from bvcnav.controllers.geometric import geometric_step


def run_pair(n, seed):
    sc = scenarios.random(n, seed=seed)
    p = np.array(sc.starts)
    threads.set_threads(1)
    try:
        serial = compute_cells(p, sc.safety_radius, sc.workspace)
        step_serial, _ = geometric_step(serial, p, sc.goals, 0.2)
    finally:
        threads.set_threads(None)
    threaded = compute_cells(p, sc.safety_radius, sc.workspace)
    step_threaded, _ = geometric_step(threaded, p, sc.goals, 0.2)
    return serial, threaded, step_serial, step_threaded


@pytest.mark.parametrize("seed", [0, 1])
def test_threaded_cells_and_steps_equal_serial(seed):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core: nothing to compare")
    n = threads.PARALLEL_MIN_N + 500
    assert threads.use_threads(n)
    serial, threaded, a, b = run_pair(n, seed)
    assert np.array_equal(serial.offsets, threaded.offsets)
    assert np.array_equal(serial.vertices, threaded.vertices)
    assert np.array_equal(a, b)
    # and the step keeps every robot in its own cell's box of moves: pairwise >= 2 r_s
    from scipy.spatial import cKDTree

    sc = scenarios.random(n, seed=seed)
    assert len(cKDTree(b).query_pairs(2 * sc.safety_radius - 1e-9)) == 0


def test_no_threads_below_the_threshold_or_off_the_main_thread():
    assert not threads.use_threads(threads.PARALLEL_MIN_N - 1)
    seen = []
    t = threading.Thread(target=lambda: seen.append(threads.use_threads(10**6)))
    t.start()
    t.join()
    assert seen == [False]


def test_set_threads_rejects_zero():
    with pytest.raises(ValueError, match="threads"):
        threads.set_threads(0)


def test_threaded_cells_with_per_robot_base_polygons_equal_serial():
    """Mixed-size per-robot base polygons (as for obstacles / unions of regions)."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core: nothing to compare")
    rng = np.random.default_rng(3)
    n = threads.PARALLEL_MIN_N + 300
    p = np.array(scenarios.random(n, seed=3).starts)  # collision-free: every robot is in its cell
    polys, ptr = [], [0]
    for i in range(n):  # a regular k-gon of radius 3 m around each robot, k = 3..8
        k = int(rng.integers(3, 9))
        a = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(k) / k
        polys.append(p[i] + 3.0 * np.column_stack([np.cos(a), np.sin(a)]))
        ptr.append(ptr[-1] + k)
    base = (np.vstack(polys), np.array(ptr))
    threads.set_threads(1)
    try:
        serial = compute_cells(p, 0.1, base_polygons=base)
    finally:
        threads.set_threads(None)
    threaded = compute_cells(p, 0.1, base_polygons=base)
    assert np.array_equal(serial.offsets, threaded.offsets)
    assert np.array_equal(serial.vertices, threaded.vertices)
    # every robot lies in its own cell (when not empty): cells are the safe regions
    for i in range(0, n, 97):
        c = threaded.cell(i)
        if len(c):
            e = np.roll(c, -1, axis=0) - c
            assert np.all(e[:, 0] * (p[i, 1] - c[:, 1]) - e[:, 1] * (p[i, 0] - c[:, 0]) >= -1e-9)
