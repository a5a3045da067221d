"""The BVC safety shield: shielded steps keep every pair >= 2 r_s apart."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

import bvcnav
from bvcnav import safe_velocities

RS = 0.2


@st.composite
def configurations(draw):
    n = draw(st.integers(2, 12))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    scale = draw(st.sampled_from([0.5, 1.0, 3.0]))  # crowded to sparse
    pts = []
    while len(pts) < n:  # rejection sampling: collision-free (some pairs nearly touching)
        q = rng.uniform(-scale * n**0.5, scale * n**0.5, size=2)
        if all(np.hypot(*(q - p)) >= 2 * RS for p in pts):
            pts.append(q)
    p = np.array(pts)
    speed = draw(st.sampled_from([0.1, 1.0, 10.0, 100.0]))
    v = rng.normal(size=(n, 2)) * speed
    if draw(st.booleans()):  # everybody rushes to the centroid: the worst case
        v = (p.mean(axis=0) - p) * speed
    return p, v


@settings(max_examples=150, deadline=None)
@given(configurations(), st.sampled_from([0.1, 0.2, 1.0]), st.booleans())
def test_shielded_next_positions_keep_separation(conf, dt, box):
    p, v = conf
    ws = None
    if box:  # a workspace polygon holding every robot with a margin
        lo, hi = p.min(axis=0) - 1.0, p.max(axis=0) + 1.0
        ws = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    u = safe_velocities(p, v, RS, dt, workspace=ws)
    q = p + u * dt
    assert np.isfinite(q).all()
    assert pdist(q).min() >= 2 * RS - 1e-9


@settings(max_examples=60, deadline=None)
@given(configurations())
def test_safe_velocities_keep_safe_commands(conf):
    p, v = conf
    small = v / max(np.linalg.norm(v, axis=1).max(), 1e-12) * 1e-3  # tiny steps are inside the cells
    d = pdist(p).min()
    if d > 2 * RS + 0.01:
        np.testing.assert_allclose(safe_velocities(p, small, RS, 1.0), small, atol=1e-12)


def test_safe_velocities_is_exported_and_head_on_stops_at_buffer():
    p = np.array([[-1.0, 0.0], [1.0, 0.0]])
    v = np.array([[2.0, 0.0], [-2.0, 0.0]])
    u = bvcnav.safe_velocities(p, v, RS, 1.0)
    np.testing.assert_allclose(u, [[0.8, 0.0], [-0.8, 0.0]], atol=1e-8)
    # Translation invariance: shifting the scene shifts nothing in the velocities.
    np.testing.assert_allclose(bvcnav.safe_velocities(p + 100.0, v, RS, 1.0), u, atol=1e-8)


def test_safe_velocities_validates_shapes():
    import pytest

    with pytest.raises(ValueError, match="velocities: expected shape"):
        safe_velocities(np.zeros((2, 2)) + [[0, 0], [1, 0]], np.zeros((3, 2)), RS, 1.0)


def test_shielded_controller_long_run_dense_random():
    """Many steps of straight+shield in a dense random swap: never below 2 r_s."""
    sc = bvcnav.scenarios.random(n=30, seed=3, max_steps=300)
    r = bvcnav.simulate(sc, "straight+shield")
    assert r.metrics["collisions"] == 0
    assert r.metrics["min_distance"] >= 2 * sc.safety_radius - 1e-9
    unshielded = bvcnav.simulate(sc, "straight")
    assert unshielded.metrics["collisions"] > 0  # the shield did real work
