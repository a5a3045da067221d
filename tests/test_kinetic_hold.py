"""The compiled hold rounds of the kinetic repair equal the whole-array rounds they replaced.

When robots cross several triangle edges in one step, :class:`KineticDelaunay`
holds the vertices of inverted triangles at their old positions until no
triangle is inverted (then brings them in by halved moves). The reference is
the previous loop (a pass over every triangle per round); the compiled one
re-tests only the triangles around newly held vertices. Same held set, same
positions; and holding leaves every triangle positively oriented, so the
repair starts from a valid triangulation (its Delaunay result is what makes
the cells exact).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav.geometry.kinetic import KineticDelaunay, _flags_kernel, _hold_inverted, _inverted

pytest.importorskip("triangle")


def _reference_hold(old, new, sentinels, tri, flags):
    n = len(new)
    pts = np.vstack([new, sentinels])
    held = np.zeros(n + len(sentinels), dtype=np.bool_)
    inverted = (flags & 1).astype(np.bool_)
    while inverted.any():
        before = int(held.sum())
        held[tri[inverted].ravel()] = True
        held[n:] = False
        if int(held.sum()) == before:
            return pts, held, False
        start = np.where(held[:n, None], old, new)
        pts = np.vstack([start, sentinels])
        inverted = _inverted(pts, tri)
    return pts, held, True


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(10, 400), jump=st.sampled_from([0.5, 1.5, 4.0]))
def test_hold_rounds_equal_the_whole_array_rounds(seed, n, jump):
    rng = np.random.default_rng(seed)
    old = rng.uniform(0, np.sqrt(n), (n, 2))
    kd = KineticDelaunay()
    assert kd.neighbours(old, old.min(axis=0), old.max(axis=0), 0.0) is not None
    new = old.copy()
    movers = rng.random(n) < 0.2
    new[movers] += rng.normal(0, jump, (int(movers.sum()), 2))  # crosses several edges at once
    tri = kd._tri
    flags = _flags_kernel(np.vstack([new, kd._sentinels]), tri, kd._nbr)
    got = _hold_inverted(old, new, kd._sentinels, tri, (flags & 1).astype(np.bool_))
    want = _reference_hold(old, new, kd._sentinels, tri, flags)
    assert got[2] == want[2]
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[0], want[0])
    if got[2]:
        assert not _inverted(got[0], tri).any()  # every triangle positive again
