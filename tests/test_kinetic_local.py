"""The local kinetic repair equals the repair it replaced, step for step, bit for bit.

:class:`bvcnav.geometry.kinetic.KineticDelaunay` now (a) re-tests only the
triangles around held vertices by walking their fans instead of passing over
every triangle, (b) undoes failed halved moves from its flip journal instead of
copies of the triangulation, and (c) labels vertices internally in Z-order.
None of this may change a sign, a flip or an output: the reference
(``tests/_kinetic_reference.py``, the module before the change) must produce the
same triangles (in the caller's labels), the same neighbour links and the same
neighbour lists (whose order is the cells' clipping order, so the cells are
bit-identical too), on crowds where robots jump across several edges at once
(the hold and halved-move path), on a perfect circle (co-circular robots) and
across the periodic re-sort of the internal order. And the repaired neighbours
are the Delaunay graph, so the cells built from them are exact.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav import scenarios
from bvcnav.geometry.kinetic import KineticDelaunay

from ._kinetic_reference import KineticDelaunay as ReferenceKinetic

triangle = pytest.importorskip("triangle")


def _run_both(frames, margin=0.0, resort=None):
    """Feed both implementations the same frames; assert equal outputs and states at every step."""
    new, ref = KineticDelaunay(), ReferenceKinetic()
    if resort is not None:
        new.RESORT_EVERY = resort
    lo = np.min([f.min(axis=0) for f in frames], axis=0)
    hi = np.max([f.max(axis=0) for f in frames], axis=0)
    for q in frames:
        a = new.neighbours(q, lo, hi, margin)
        b = ref.neighbours(q, lo, hi, margin)
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])  # same lists in the same order
        np.testing.assert_array_equal(new._tri, ref._tri)
        np.testing.assert_array_equal(new._nbr, ref._nbr)
    assert (new.repairs, new.rebuilds, new.static_steps) == (ref.repairs, ref.rebuilds, ref.static_steps)
    return new, a


def _assert_delaunay(q, kd, graph):
    """The robot edges are those of Triangle's Delaunay triangulation of robots and sentinels."""
    ptr, idx = graph
    n = len(q)
    edges = triangle.triangulate({"vertices": np.vstack([q, kd._sentinels])}, "Qe")["edges"]
    want = {tuple(sorted(e)) for e in edges.tolist() if max(e) < n}
    rows = np.repeat(np.arange(n), np.diff(ptr))
    assert {tuple(sorted((a, b))) for a, b in zip(rows.tolist(), idx.tolist())} == want


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    n=st.integers(10, 400),
    jump=st.sampled_from([0.3, 1.5, 4.0]),
    movers=st.sampled_from([0.05, 0.3, 1.0]),
)
def test_local_repair_equals_the_reference_on_jumping_crowds(seed, n, jump, movers):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, np.sqrt(n), (n, 2))
    frames = [p]
    for _ in range(5):  # some robots cross several edges at once: the hold and halved moves
        q = frames[-1].copy()
        m = rng.random(n) < movers
        q[m] += rng.normal(0, jump, (int(m.sum()), 2))
        frames.append(q)
    kd, graph = _run_both(frames)
    if graph is not None:
        _assert_delaunay(frames[-1], kd, graph)


def test_local_repair_equals_the_reference_on_a_circle():
    sc = scenarios.circle(300, radius=60.0, seed=0)  # (nearly) co-circular robots
    p, g = np.array(sc.starts), np.array(sc.goals)
    u = (g - p) / np.linalg.norm(g - p, axis=1, keepdims=True)
    frames = [p + 0.2 * t * u for t in range(6)]  # full speed towards the antipodes
    kd, graph = _run_both(frames, margin=0.2)
    assert kd.repairs == 5
    assert kd._identity  # robots given in ring order keep their labels
    _assert_delaunay(frames[-1], kd, graph)


def test_resorting_the_internal_order_changes_nothing():
    rng = np.random.default_rng(11)
    n = 500
    p = rng.uniform(0, 20, (n, 2))
    goals = rng.uniform(0, 20, (n, 2))
    frames = [p + (goals - p) * t for t in np.linspace(0, 0.08, 9)]  # robots drift across the box
    kd, graph = _run_both(frames, resort=2)
    assert not kd._identity  # robots in random order are relabelled in Z-order
    assert kd.repairs >= 4  # (a few steps cross too many edges and rebuild, in both)
    _assert_delaunay(frames[-1], kd, graph)
