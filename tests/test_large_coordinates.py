"""Safety far from the origin: the guarantee holds in global float64 coordinates.

Scenes translated by up to 1e9 m must keep every pair >= 2 r_s apart *as
float64 numbers*, through compute_cells + geometric_step and through
safe_velocities followed by the caller's own ``p + v dt``; coordinates too
large for float64 to resolve the buffer are refused with a clear error.
"""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from bvcnav import compute_cells, safe_velocities
from bvcnav.cells import MAX_MARGIN_FRACTION, ROUNDING_ULPS, effective_margin, max_safe_coordinate
from bvcnav.controllers.geometric import geometric_step
from bvcnav.geometry.halfplanes import cell_halfplanes, max_violation

from .test_cells import collision_free

RS = 0.2


def offset_of(k, angle):
    """A translation of length 10^k m in direction ``angle``, rounded to float64."""
    return 10.0**k * np.array([np.cos(angle), np.sin(angle)])


def crowd(seed, n, offset):
    """A dense collision-free crowd translated by ``offset``, targets on the far side (forced contacts)."""
    rng = np.random.default_rng(seed)
    local = collision_free(n, rng, side=0.35 * np.sqrt(n) + 0.5)
    p = local + offset  # rounding to float64 here is part of the scene: pairs may now be a hair closer
    keep = [0]
    for i in range(1, n):  # drop robots that rounding brought below 2 r_s (the start must be collision-free)
        if np.min(np.linalg.norm(p[keep] - p[i], axis=1)) >= 2 * RS:
            keep.append(i)
    p = p[keep]
    return p, p[::-1].copy() + rng.normal(scale=0.3, size=p.shape)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 9), st.floats(0, 2 * np.pi), st.integers(0, 2**32 - 1), st.integers(2, 60))
@example(0, 5.861270829344716, 0, 34)  # a robot 8 ulps outside a short cell edge (safe: margin 1e-9 m)
def test_geometric_steps_keep_separation_in_global_coordinates(k, angle, seed, n):
    p, targets = crowd(seed, n, offset_of(k, angle))
    for _ in range(8):
        cells = compute_cells(p, RS, bounds=None)
        p, _ = geometric_step(cells, p, targets, 0.3)
        if len(p) > 1:
            assert pdist(p).min() >= 2 * RS, f"offset 1e{k}: pair closer than 2 r_s"
        # every robot ends in its own cell, up to the rounding the margin was built for (ROUNDING_ULPS
        # ulps of the largest coordinate; this check's own half-plane form of a short edge rounds
        # too: 8 ulps were seen at k = 0, where the margin is 1e-9 m)
        hp = cell_halfplanes(cells)
        viol = max_violation(hp, p)[~hp.empty]
        assert np.all(viol <= ROUNDING_ULPS * np.spacing(np.abs(p).max())), "robot outside its cell"


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 9),
    st.floats(0, 2 * np.pi),
    st.integers(0, 2**32 - 1),
    st.integers(2, 60),
    st.floats(0.05, 2.0),
    st.integers(-3, 200),
)
def test_safe_velocities_keep_separation_in_global_coordinates(k, angle, seed, n, dt, speed_exp):
    p, _ = crowd(seed, n, offset_of(k, angle))
    rng = np.random.default_rng(seed)
    v = rng.normal(size=p.shape) * 10.0 ** rng.uniform(-3, min(speed_exp, 300) / 10 if speed_exp < 0 else speed_exp)
    # huge commands get one step: the displacement cap is relative to the scene, which they would blow up
    for _ in range(3 if speed_exp <= 1 else 1):
        u = safe_velocities(p, v, RS, dt)
        assert np.all(np.isfinite(u))
        p = p + u * dt  # the caller's own integration, in global float64
        if len(p) > 1:
            assert pdist(p).min() >= 2 * RS, f"offset 1e{k}: pair closer than 2 r_s"


@pytest.mark.parametrize("k", [7, 8, 9, 10])
def test_head_on_pairs_far_away_stop_at_the_buffer(k):
    """Two robots pushed straight into each other for many steps (the reported 1e8 / 1e9 failures)."""
    c = np.array([10.0**k, -(10.0**k) / 3])
    p = c + np.array([[-1.0, 0.0], [1.0, 0.0]])
    for _ in range(50):
        p, _ = geometric_step(compute_cells(p, RS), p, p[::-1] + [[1e-3, 0], [-1e-3, 0]], 0.25)
        assert np.linalg.norm(p[0] - p[1]) >= 2 * RS
    # and they do get close: the margin is a tiny fraction of r_s
    assert np.linalg.norm(p[0] - p[1]) <= 2 * RS * (1 + 2 * MAX_MARGIN_FRACTION)


@pytest.mark.parametrize("offset", [1e12, 1e15, -3e11])
def test_coordinates_beyond_float64_resolution_are_refused(offset):
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]) + offset
    with pytest.raises(ValueError, match=r"^positions: coordinates up to .* too large"):
        compute_cells(p, RS)
    with pytest.raises(ValueError, match=r"^positions: "):
        safe_velocities(p, np.zeros_like(p), RS, 0.1)


def test_scale_limits_follow_from_the_margin_budget():
    limit = max_safe_coordinate(RS)
    # the rounding floor just below the limit stays within the allowed fraction of r_s, and doubles above it
    assert ROUNDING_ULPS * np.spacing(np.nextafter(limit, 0)) <= MAX_MARGIN_FRACTION * RS
    assert ROUNDING_ULPS * np.spacing(limit) > MAX_MARGIN_FRACTION * RS
    assert 1e9 < limit < 1e12
    assert effective_margin(1.0) == 1e-9  # small scenes keep the fixed default
    assert effective_margin(1e9) == ROUNDING_ULPS * np.spacing(1e9)


def test_cells_are_translation_equivariant_far_from_the_origin():
    rng = np.random.default_rng(3)
    local = collision_free(40, rng, side=4.0)
    offset = np.array([7.0e8, -2.5e8])
    near = compute_cells(local, RS)
    far = compute_cells(local + offset, RS)
    np.testing.assert_array_equal(near.counts, far.counts)
    # equal up to the margin difference and the rounding of the translation
    assert np.abs(far.vertices - offset - near.vertices).max() < 1e-5
