"""Neighbour lists through back-off rounds and crowds that lose robots: the grid search's answers, bit for bit.

:class:`bvcnav.geometry.hashgrid.NeighbourLists` keeps its buffers across resets
and makes no lists in the rounds it backs off (grid search only). A crowd whose
robots arrive hands the right offset fewer rows at almost every step (the
navigator passes only the robots not parked), so the lists start anew often.
Checked here: (a) over rounds that move, shrink, grow and back off, every
listed answer (indices *and* order) equals :func:`~bvcnav.geometry.hashgrid.nearest`'s;
(b) a whole run of a random crowd whose robots arrive gives the same positions
at every step with the lists and without them, every pair >= 2 r_s apart
(Zhou et al. 2017, Theorem 1), robots arriving.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import Simulator, scenarios
from bvcnav.geometry.hashgrid import NeighbourLists

from .stepchecks import crowd_points
from .test_neighbour_lists import _assert_same

_WITHOUT = ("grid only",)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(12, 50),
    k=st.integers(1, 8),
    width=st.integers(1, 24),
    lattice=st.booleans(),
    reach=st.floats(0.5, 6.0),
    speed=st.floats(0.0, 0.6),
    seed=st.integers(0, 2**31 - 1),
)
def test_lists_through_back_off_and_shrinking_crowds_equal_the_grid(n, k, width, lattice, reach, speed, seed):
    """14 rounds: robots leave (in listed and in backed-off rounds), others join; every listed answer is the grid's."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    p = crowd_points(n, lattice, rng)  # lattice: exact ties at equal distances, the order by index must survive
    lists = NeighbourLists(width=width, reach_factor=1.0 + rng.uniform(0.0, 1.0))
    listed = skipped = 0
    for rnd in range(14):
        if rnd in (3, 8):
            lists._skip = 2  # a back-off: the next two rounds search the grid only
        if rnd in (4, 6, 9, 11) and len(p) > k + 4:  # robots arrive: the others' rows, in order
            keep = np.sort(rng.choice(len(p), len(p) - int(rng.integers(1, 4)), replace=False))
            p = p[keep]
        elif rnd == 12:  # a larger crowd than any before: new buffers
            p = np.concatenate([p, rng.uniform(0.0, 1.2 * side, (n, 2))])
        elif rnd > 0:
            step = rng.uniform(-1.0, 1.0, p.shape)
            p = p + speed * step / np.maximum(np.linalg.norm(step, axis=1, keepdims=True), 1.0)
        kk = min(k, len(p) - 1)
        arrays = lists.arrays(p, kk, _WITHOUT)
        if arrays is _WITHOUT:
            skipped += 1
            continue
        listed += 1
        _assert_same(p, arrays, h=max(reach / 3.0, 0.3), reach=reach, k=kk)  # its lists serve the next round
    assert skipped == 4 and listed == 10


def test_buffers_are_kept_when_the_crowd_shrinks():
    """A smaller round reuses the rows of the buffers (no new arrays); a larger one makes them anew."""
    rng = np.random.default_rng(2)
    lists = NeighbourLists(width=6)
    p = rng.uniform(0, 8, (40, 2))
    first = lists.arrays(p, 4, _WITHOUT)[0]
    _assert_same(p, lists.arrays(p, 4, _WITHOUT), h=1.0, reach=3.0, k=4)
    q = p[2:]
    smaller = lists.arrays(q, 4, _WITHOUT)
    assert np.shares_memory(smaller[0], first) and smaller[0].shape == (38, 6) and smaller[0].flags.c_contiguous
    _assert_same(q, smaller, h=1.0, reach=3.0, k=4)
    r = rng.uniform(0, 8, (50, 2))
    larger = lists.arrays(r, 4, _WITHOUT)
    assert not np.shares_memory(larger[0], first)
    _assert_same(r, larger, h=1.0, reach=3.0, k=4)


def test_a_random_crowd_that_arrives_runs_the_same_with_and_without_lists():
    """Positions at every step equal with the offset's lists and with none; pairs >= 2 r_s; robots arrive."""
    sc = scenarios.random(60, seed=4)
    with_lists, without = Simulator(sc), Simulator(sc)
    without._nav._offset_kw["neighbour_lists"] = None  # every query searches the grid
    lists = with_lists._nav._offset_kw["neighbour_lists"]
    sizes = set()
    for _ in range(150):
        with_lists.step()
        without.step()
        np.testing.assert_array_equal(with_lists.positions, without.positions)
        p = with_lists.positions
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 2 * sc.safety_radius - 1e-9
        sizes.add(lists._n)
    assert (with_lists.status == without.status).all()
    assert with_lists.reached.sum() >= 20  # progress: robots arrive (and leave the offset's rows)
    assert lists.rounds_listed > 0 and len(sizes) > 2  # the lists were used, and the rows changed
