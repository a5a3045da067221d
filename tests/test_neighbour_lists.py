"""Neighbour lists kept across steps give the grid search's neighbours, bit for bit, and the same runs.

:class:`bvcnav.geometry.hashgrid.NeighbourLists` lets each robot of the
predictive right offset (:mod:`bvcnav.navigation.flow`) scan the candidates of
its last grid search while a displacement bound proves they hold its k nearest
(Verlet lists). Two checks: (a) on crowds that move, jump, tie on a lattice
and get relabelled, every query's answer (indices *and* order) equals
:func:`~bvcnav.geometry.hashgrid.nearest`'s; (b) whole simulator runs (circle,
random, obstacles, a door) end where they ended before the lists existed:
the digests below were recorded from the step without them (same scenes,
same steps), and every step kept every pair >= 2 r_s apart.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from bvcnav import Simulator, scenarios
from bvcnav.geometry.hashgrid import NeighbourLists, hash_grid, list_holds, nearest, refresh_list, scan_list
from bvcnav.navigation.flow import right_offset_angles_until
from bvcnav.threads import set_threads

from .stepchecks import crowd_points


@njit(cache=True)
def _both(p, h, reach, k, lists):
    """Every robot's answer by the grid search and through the lists: (N, k) indices, (N, k) d2, counts, twice."""
    n = p.shape[0]
    x0, y0 = p[:, 0].min(), p[:, 1].min()
    mask = (1 << 12) - 1
    grid = hash_grid(p, x0, y0, h, mask)
    gx_max, gy_max = grid[0].max(), grid[1].max()
    cand, n_cand, built, r_k, r_cover, drift, reach_factor = lists
    big_d2 = np.empty(cand.shape[1])
    big_j = np.empty(cand.shape[1], dtype=np.int64)
    out_j = np.full((2, n, k), -1, dtype=np.int64)
    out_d = np.full((2, n, k), np.nan)
    count = np.zeros((2, n), dtype=np.int64)
    nb_d2 = np.empty(k)
    nb_j = np.empty(k, dtype=np.int64)
    for i in range(n):
        c = nearest(i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j)
        count[0, i] = c
        out_j[0, i, :c] = nb_j[:c]
        out_d[0, i, :c] = nb_d2[:c]
        if list_holds(i, reach, built, r_k, r_cover, drift):
            c = scan_list(i, p, cand, n_cand, reach, big_d2, big_j, nb_d2, nb_j)
        else:
            c = refresh_list(
                i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j,
                cand, n_cand, built, r_k, r_cover, drift, reach_factor, big_d2, big_j,
            )  # fmt: skip
        count[1, i] = c
        out_j[1, i, :c] = nb_j[:c]
        out_d[1, i, :c] = nb_d2[:c]
    return out_j, out_d, count


def _assert_same(p, lists, h, reach, k):
    out_j, out_d, count = _both(p, h, reach, k, lists)
    np.testing.assert_array_equal(count[1], count[0])
    np.testing.assert_array_equal(out_j[1], out_j[0])
    np.testing.assert_array_equal(out_d[1], out_d[0])


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 60),
    k=st.integers(1, 10),
    width=st.integers(1, 24),
    lattice=st.booleans(),
    reach=st.floats(0.5, 6.0),
    speed=st.floats(0.0, 0.6),
    seed=st.integers(0, 2**31 - 1),
)
def test_listed_neighbours_equal_the_grid_search(n, k, width, lattice, reach, speed, seed):
    """Over 12 rounds of motion (with a jump and a relabelling), every answer is the grid's, in order."""
    rng = np.random.default_rng(seed)
    p = crowd_points(n, lattice, rng)  # lattice: exact ties at equal distances, the order by index must survive
    k = min(k, n - 1)
    lists = NeighbourLists(width=width, reach_factor=1.0 + rng.uniform(0.0, 1.0))
    for rnd in range(12):
        if rnd == 6:
            p = p[rng.permutation(n)]  # the same slots now hold other robots
        elif rnd == 9:
            p[rng.integers(n)] += 3.0  # one robot jumps
        elif rnd > 0:
            step = rng.uniform(-1.0, 1.0, (n, 2))
            p = p + speed * step / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1.0)
        arrays = lists.arrays(p, k, ())
        _assert_same(p, arrays, h=max(reach / 3.0, 0.3), reach=reach, k=k)


def test_lists_reset_when_the_robots_or_k_change():
    """A round of another size or k starts from fresh lists: the answers stay the grid's."""
    rng = np.random.default_rng(3)
    lists = NeighbourLists(width=6)
    for n, k in ((30, 4), (30, 4), (31, 4), (31, 5), (20, 5)):
        p = rng.uniform(0, 6, (n, 2))
        _assert_same(p, lists.arrays(p, k, ()), h=1.0, reach=3.0, k=k)


def test_a_jump_through_nan_does_not_escape_the_bound():
    """A slot that goes A -> NaN -> B (far away): the NaN round searches the grid, the next starts anew."""
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 10, (40, 2))
    lists = NeighbourLists(width=8)
    without = ("grid only",)
    _assert_same(p, lists.arrays(p, 4, without), h=1.0, reach=3.0, k=4)
    q = p.copy()
    q[0] = np.nan
    assert lists.arrays(q, 4, without) is without
    r = p.copy()
    r[0] = p[5] + 0.3  # back, next to robot 5
    _assert_same(r, lists.arrays(r, 4, without), h=1.0, reach=3.0, k=4)


def test_lists_refuse_bad_parameters():
    with pytest.raises(ValueError, match="width: expected a count >= 1, got 0"):
        NeighbourLists(width=0)
    with pytest.raises(ValueError, match="reach_factor: expected a number >= 1, got 0.5"):
        NeighbourLists(reach_factor=0.5)


def test_offset_angles_with_lists_equal_without_on_a_moving_ring():
    """The public offset function: the same angles with and without lists, round after round."""
    n = 400
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = 60.0 * np.column_stack([np.cos(a), np.sin(a)])
    goal = -p
    lists = NeighbourLists()
    kw = dict(clearance=0.6, max_angle=np.pi / 3, n_angles=4, k_neighbours=8, penalty=0.4)
    for _ in range(15):
        rel = goal - p
        steps = 0.2 * rel / np.linalg.norm(rel, axis=1, keepdims=True)
        active = np.ones(n, dtype=bool)
        horizons = np.full(n, 10.0)
        plain = right_offset_angles_until(p, steps, steps, active, horizons, **kw)
        listed = right_offset_angles_until(p, steps, steps, active, horizons, neighbour_lists=lists, **kw)
        np.testing.assert_array_equal(listed, plain)
        c, s = np.cos(-plain), np.sin(-plain)
        p = p + np.column_stack([c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]])
    assert lists.rounds_listed == 15  # a ring's lists last: no back-off
    queries, refreshed = lists.last_refreshed
    assert queries == n and refreshed < n // 2  # and served most robots from the lists


def _digest(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float64).tobytes()).hexdigest()[:16]


#: sha256 (first 16 hex digits) of the positions every 40 steps and at the end, recorded from the
#: simulator step before the neighbour lists (the same on 1 and 2 threads).
RECORDED = {
    "circle60": ["a4a3456ea16f8cc0", "54bf66a1568c836f", "96e49c78224b89c8", "88b1e89e2615fed1"],
    # random80 re-recorded when the open carrot became the default (other trajectories, same end), from
    # the step with the offset's neighbour lists switched off (the same digests as with them)
    "random80": ["e23f394c8567c24b", "815c8fff7cf3656d", "eaf3d1ae2b42f2e5", "eaf3d1ae2b42f2e5"],
    "obstacles30": ["c2fe908139908251", "429901e5b88f6324", "a5ee9dce6fe7f798", "d55afd3addba83e0"],
    "bottleneck5": ["f87693b496dc4b10", "f8caf11ae458f1e2", "7680f27b3fbc61a7", "7680f27b3fbc61a7"],
    "circle3000": ["496630e7edfed592"],
}
SCENES = {
    "circle60": (lambda: scenarios.circle(60, seed=0), 160, 1),
    "random80": (lambda: scenarios.random(80, seed=1), 160, 1),
    "obstacles30": (lambda: scenarios.obstacles(30, seed=0), 160, 1),
    "bottleneck5": (lambda: scenarios.bottleneck(5), 160, 1),
    "circle3000": (lambda: scenarios.circle(3000, radius=600.0, seed=0), 25, None),  # threaded kernels
}


@pytest.mark.parametrize("name", list(SCENES))
def test_runs_end_where_they_ended_before_the_lists(name):
    make, steps, threads = SCENES[name]
    sc = make()
    set_threads(threads)
    try:
        # re-routing out of pockets (a later navigation rule) off: the digests are those of the code
        # before the neighbour lists, which had no such rule (it re-routes a robot of obstacles30)
        sim = Simulator(sc, deadlock={"route_reroute_steps": 0})
        marks = []
        for k in range(steps):
            sim.step()
            p = sim.positions
            d = np.linalg.norm(p[:, None] - p[None], axis=-1) if len(p) <= 100 else None
            if d is not None:  # safety on the way (the simulator checks the large scene itself)
                np.fill_diagonal(d, np.inf)
                assert d.min() >= 2 * sc.safety_radius - 1e-9
            if (k + 1) % 40 == 0 or k + 1 == steps:
                marks.append(_digest(p))
    finally:
        set_threads(None)
    assert marks == RECORDED[name]
