"""Capped-miter offsets: they contain the disc-grown polygon and have no long spikes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bvcnav.geometry.convex import capped_offset_halfplanes, offset_polygon
from bvcnav.geometry.polygon import polygon_halfplanes


def _distance_to_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Euclidean distance of points (K, 2) to a convex CCW polygon (0 inside)."""
    A, b = polygon_halfplanes(poly)
    inside = (pts @ A.T - b <= 0).all(axis=1)
    p, q = poly[None], np.roll(poly, -1, axis=0)[None]
    d = q - p
    t = np.clip(np.einsum("kej,kej->ke", pts[:, None] - p, d) / np.einsum("kej,kej->ke", d, d), 0, 1)
    dist = np.linalg.norm(pts[:, None] - p - t[..., None] * d, axis=2).min(axis=1)
    return np.where(inside, 0.0, dist)


@st.composite
def convex_polygons(draw):
    """Triangles to octagons, including slivers (one very short axis) and sharp corners."""
    m = draw(st.integers(3, 8))
    angles = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=m, max_size=m, unique=True))))
    sx = draw(st.floats(0.1, 10.0))
    sy = sx * draw(st.sampled_from([1.0, 0.3, 0.02, 0.002]))
    pts = np.c_[sx * np.cos(angles), sy * np.sin(angles)]
    e0, e1 = np.roll(pts, -1, axis=0) - pts, np.roll(pts, -2, axis=0) - np.roll(pts, -1, axis=0)
    c = e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0]
    if len(pts) < 3 or (c <= 1e-9 * sx * sx).any():  # keep strictly convex CCW ones
        pts = np.array([[0.0, 0.0], [sx, 0.0], [0.0, max(sy, 1e-3)]])
    return pts


@settings(max_examples=150, deadline=None)
@given(poly=convex_polygons(), distance=st.floats(0.01, 2.0), seed=st.integers(0, 2**31 - 1))
def test_capped_offset_contains_disc_grown_polygon(poly, distance, seed):
    # every point within ``distance`` of the polygon satisfies every capped half-plane
    A, b = capped_offset_halfplanes(poly, distance)
    rng = np.random.default_rng(seed)
    # points on the boundary of the disc-grown polygon: vertices and edge points pushed out by ``distance``
    ang = rng.uniform(0, 2 * np.pi, 200)
    base = poly[rng.integers(0, len(poly), 200)]
    edge = poly + rng.uniform(0, 1, (len(poly), 1)) * (np.roll(poly, -1, axis=0) - poly)
    pts = np.vstack([base + distance * np.c_[np.cos(ang), np.sin(ang)], edge])
    assert (pts @ A.T - b <= 1e-9 * (1 + np.abs(b))).all()
    grown = offset_polygon(poly, distance)
    assert len(grown) >= len(poly)


@settings(max_examples=150, deadline=None)
@given(poly=convex_polygons(), distance=st.floats(0.01, 2.0))
def test_capped_offset_has_no_spike(poly, distance):
    # the plain miter of a sliver's corner reaches distance / sin(half its angle); the cap keeps
    # every corner within sqrt(limit^2 + 1) distance = sqrt(3) distance of the polygon
    grown = offset_polygon(poly, distance)
    far = _distance_to_polygon(grown, poly)
    assert far.max() <= np.sqrt(3.0) * distance * (1 + 1e-7) + 1e-9


def test_right_angle_corners_keep_their_miter():
    # a box grows into the box (the miter of a right angle is within the cap): routes round boxes do not change
    box = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    grown = offset_polygon(box, 0.5)
    assert len(grown) == 4
    assert np.allclose(grown.min(axis=0), [-0.5, -0.5]) and np.allclose(grown.max(axis=0), [2.5, 1.5])


def test_sliver_spike_is_cut():
    # a 13 mm x 9 m sliver (the maze's export noise): the plain miter spears metres into the corridor
    sliver = np.array([[0.0, 0.0], [9.0, 0.0], [9.0, 0.013]])
    plain = offset_polygon(sliver, 0.3, miter_limit=np.inf)
    capped = offset_polygon(sliver, 0.3)
    assert _distance_to_polygon(plain, sliver).max() > 10.0
    assert _distance_to_polygon(capped, sliver).max() <= np.sqrt(3.0) * 0.3 + 1e-9
