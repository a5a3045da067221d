"""Multi-threaded kernels give bit-identical results to the serial ones."""

import threading

import numpy as np
import pytest

from bvcnav import compute_cells, scenarios
from bvcnav import threads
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
