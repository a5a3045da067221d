"""Exact-sign predicates agree with rational arithmetic, also on (near-)degenerate inputs."""

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from bvcnav.geometry.predicates import (
    incircle,
    incircle_exact,
    orient2d,
    orient2d_exact,
)


def sign(x):
    return int(x > 0) - int(x < 0)


def orient_ref(ax, ay, bx, by, cx, cy):
    """Exact orient2d determinant as a Fraction (Fraction(float) is exact)."""
    ax, ay, bx, by, cx, cy = map(Fraction, (ax, ay, bx, by, cx, cy))
    return (ax - cx) * (by - cy) - (ay - cy) * (bx - cx)


def incircle_ref(ax, ay, bx, by, cx, cy, dx, dy):
    """Exact incircle determinant as a Fraction."""
    ax, ay, bx, by, cx, cy, dx, dy = map(Fraction, (ax, ay, bx, by, cx, cy, dx, dy))
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    return (
        (adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
        + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
        + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady)
    )


def orient_naive(ax, ay, bx, by, cx, cy):
    return (ax - cx) * (by - cy) - (ay - cy) * (bx - cx)


def incircle_naive(ax, ay, bx, by, cx, cy, dx, dy):
    adx, ady, bdx, bdy, cdx, cdy = ax - dx, ay - dy, bx - dx, by - dy, cx - dx, cy - dy
    return (
        (adx * adx + ady * ady) * (bdx * cdy - cdx * bdy)
        + (bdx * bdx + bdy * bdy) * (cdx * ady - adx * cdy)
        + (cdx * cdx + cdy * cdy) * (adx * bdy - bdx * ady)
    )


def check_orient(*p):
    """Assert both orient2d and orient2d_exact have the exact sign; return (exact, naive sign wrong)."""
    ref = orient_ref(*p)
    assert sign(orient2d(*p)) == sign(ref), p
    ex = orient2d_exact(*p)
    assert sign(ex) == sign(ref), p
    assert abs(Fraction(ex) - ref) <= abs(ref) * Fraction(1, 10**12), p
    return ref, sign(orient_naive(*p)) != sign(ref)


def check_incircle(*p):
    """Assert both incircle and incircle_exact have the exact sign; return (exact, naive sign wrong)."""
    ref = incircle_ref(*p)
    assert sign(incircle(*p)) == sign(ref), p
    ex = incircle_exact(*p)
    assert sign(ex) == sign(ref), p
    assert abs(Fraction(ex) - ref) <= abs(ref) * Fraction(1, 10**12), p
    return ref, sign(incircle_naive(*p)) != sign(ref)


def nudge(x, k):
    """``x`` moved by ``k`` ulps."""
    step = math.inf if k > 0 else -math.inf
    for _ in range(abs(k)):
        x = float(np.nextafter(x, step))
    return x


# tiny magnitudes flushed to 0: below ~1e-65 products may underflow (see module docstring)
def _flush(x):
    return x if abs(x) >= 1e-60 else 0.0


wide = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False).map(_flush)
small = st.floats(-1e-3, 1e-3, allow_nan=False, allow_infinity=False).map(_flush)
coord = st.one_of(wide, small)


def dyadic(lo, hi):
    """Floats m * 2**k with k in [lo, hi]: the full documented exponent range."""
    return st.one_of(
        st.just(0.0),
        st.builds(
            lambda m, k, s: s * math.ldexp(m, k),
            st.floats(1.0, 2.0, exclude_max=True),
            st.integers(lo, hi),
            st.sampled_from([-1.0, 1.0]),
        ),
    )


@st.composite
def near_collinear(draw):
    """a, b and c = a + t (b - a) rounded, then nudged by a few ulps."""
    ax, ay, bx, by = (draw(coord) for _ in range(4))
    t = draw(st.floats(-2.0, 3.0))
    cx = _flush(nudge(ax + t * (bx - ax), draw(st.integers(-3, 3))))
    cy = _flush(nudge(ay + t * (by - ay), draw(st.integers(-3, 3))))
    return ax, ay, bx, by, cx, cy


@st.composite
def near_cocircular(draw):
    """Four rounded points on a circle (far centre, radius 1e-3..1e4), d nudged by ulps."""
    ox = draw(st.sampled_from([0.0, 1e3, -7.5e5])) + draw(st.floats(-1.0, 1.0))
    oy = draw(st.sampled_from([0.0, -2e3, 3e5])) + draw(st.floats(-1.0, 1.0))
    r = 10.0 ** draw(st.floats(-3.0, 4.0))
    pts = []
    for _ in range(4):
        th = draw(st.floats(0.0, 2 * math.pi))
        pts += [ox + r * math.cos(th), oy + r * math.sin(th)]
    pts[6] = nudge(pts[6], draw(st.integers(-3, 3)))
    pts[7] = nudge(pts[7], draw(st.integers(-3, 3)))
    return tuple(map(_flush, pts))


# --- random inputs ------------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(st.lists(coord, min_size=6, max_size=6))
def test_orient2d_random(p):
    check_orient(*p)


@settings(max_examples=400, deadline=None)
@given(st.lists(coord, min_size=8, max_size=8))
def test_incircle_random(p):
    check_incircle(*p)


@settings(max_examples=200, deadline=None)
@given(st.lists(dyadic(-485, 500), min_size=6, max_size=6))
def test_orient2d_full_exponent_range(p):
    check_orient(*p)


@settings(max_examples=200, deadline=None)
@given(st.lists(dyadic(-216, 248), min_size=8, max_size=8))
def test_incircle_full_exponent_range(p):
    check_incircle(*p)


# --- near-degenerate inputs ---------------------------------------------------


def test_orient2d_near_collinear_grid():
    """c on the line through a, b (rounded), nudged -2..2 ulps in x and y: signs all exact."""
    rng = np.random.default_rng(1)
    n_naive_wrong = n = 0
    for scale, offset in [(1e-3, 0.0), (1.0, 0.0), (1e3, 1e6), (1e6, -3e6), (1e-3, 1e3)]:
        for _ in range(30):
            ax, ay, bx, by = (offset + scale * rng.uniform(-1, 1, 4)).tolist()
            t = float(rng.uniform(-1.0, 2.0))
            cx0, cy0 = ax + t * (bx - ax), ay + t * (by - ay)
            for kx, ky in itertools.product(range(-2, 3), repeat=2):
                _, wrong = check_orient(ax, ay, bx, by, nudge(cx0, kx), nudge(cy0, ky))
                n += 1
                n_naive_wrong += wrong
    # the inputs are hard: plain floating point gets a good share of the signs wrong;
    # the filter's float value is that same expression, so those signs came from the exact stage
    assert n_naive_wrong > 0.02 * n, (n_naive_wrong, n)


def test_incircle_near_cocircular_grid():
    """Rounded points on circles (centre (1e3, -2e3), R = 1e-3..1e4), d nudged by ulps."""
    rng = np.random.default_rng(2)
    n_naive_wrong = n = 0
    for r in np.logspace(-3, 4, 8):
        for _ in range(12):
            th = rng.uniform(0, 2 * np.pi, 4)
            x, y = 1e3 + r * np.cos(th), -2e3 + r * np.sin(th)
            for kx, ky in itertools.product(range(-2, 3), repeat=2):
                p = (x[0], y[0], x[1], y[1], x[2], y[2], nudge(x[3], kx), nudge(y[3], ky))
                _, wrong = check_incircle(*map(float, p))
                n += 1
                n_naive_wrong += wrong
    assert n_naive_wrong > 0.05 * n, (n_naive_wrong, n)


def test_incircle_huge_circle_far_point():
    """a, b, c close to the origin on a circle of radius 5e6; d about 1e7 away, near the circle."""
    rng = np.random.default_rng(3)
    r = 5e6
    n_naive_wrong = n = 0
    for _ in range(40):
        th = -np.pi / 2 + rng.uniform(-1e-6, 1e-6, 3)  # within a few units of (0, 0)
        x, y = r * np.cos(th), r + r * np.sin(th)
        phi = np.pi / 2 + rng.uniform(-0.5, 0.5)
        dx0, dy0 = r * np.cos(phi), r + r * np.sin(phi)
        for kx, ky in itertools.product(range(-2, 3), repeat=2):
            p = (x[0], y[0], x[1], y[1], x[2], y[2], nudge(dx0, kx), nudge(dy0, ky))
            _, wrong = check_incircle(*map(float, p))
            n += 1
            n_naive_wrong += wrong
    assert n_naive_wrong > 0.2 * n, (n_naive_wrong, n)


@settings(max_examples=300, deadline=None)
@given(near_collinear())
def test_orient2d_near_collinear_hypothesis(p):
    check_orient(*p)


@settings(max_examples=300, deadline=None)
@given(near_cocircular())
def test_incircle_near_cocircular_hypothesis(p):
    check_incircle(*p)


# --- exact degeneracies -------------------------------------------------------

COLLINEAR = [
    (0.0, 0.0, 1.0, 1.0, 2.0, 2.0),
    (0.0, 0.0, 2.0, 2.0, 1.0, 1.0),
    (3.0, -7.0, 5.0, -4.0, 9.0, 2.0),
    (1.0, 1.0, 1.0, 1.0, 5.0, -3.0),  # a == b
    (2.0**50, 3.0, 2.0**50 + 2.0, 5.0, 2.0**50 + 8.0, 11.0),
    (-1e6, 0.5, 0.0, 0.5, 1e6, 0.5),
    # on y = x with inexact differences (1e20 - 1e-20 rounds)
    (1e-20, 1e-20, 1.0, 1.0, 1e20, 1e20),
    (0.1, 0.1, -1e15, -1e15, 3.3e-7, 3.3e-7),
]


def _pythagorean_circle(offset_x, offset_y):
    """Integer points on x^2 + y^2 = 65^2, shifted by an integer offset."""
    pts = [(16, 63), (-25, 60), (-33, 56), (-52, -39), (60, -25), (63, 16), (-63, -16), (39, -52)]
    return [(float(x + offset_x), float(y + offset_y)) for x, y in pts]


def _cocircular_cases():
    cases = [(0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, 2.0), (0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 0.0)]
    for off in [(0, 0), (1000, -2000), (2**40, -(2**38)), (-(2**45), 12345)]:
        pts = _pythagorean_circle(*off)
        for quad in itertools.combinations(pts, 4):
            cases.append(tuple(c for pt in quad for c in pt))
    # reflections of (p, q) about the axes and the diagonal lie on one circle about 0;
    # with p << q the differences (p - q etc.) are not exact in floating point
    for p, q in [(1e-20, 1.0), (0.1, 1e10), (3.0, 2.0**-30), (1e-7, 1e7)]:
        pts = [(p, q), (-p, q), (-q, p), (-q, -p), (p, -q), (q, -p), (q, p)]
        for quad in itertools.combinations(pts, 4):
            cases.append(tuple(c for pt in quad for c in pt))
    # three collinear points with d on their line
    cases.append((0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 7.0, 7.0))
    return cases


COCIRCULAR = _cocircular_cases()


@pytest.mark.parametrize("p", COLLINEAR)
def test_orient2d_exactly_zero(p):
    assert orient_ref(*p) == 0
    assert orient2d(*p) == 0.0
    assert orient2d_exact(*p) == 0.0


def test_orient2d_random_integer_collinear_is_zero():
    rng = np.random.default_rng(4)
    for _ in range(200):
        a = rng.integers(-(2**40), 2**40, 2)
        v = rng.integers(-1000, 1000, 2)
        s, t = rng.integers(-(2**10), 2**10, 2)
        p = (a[0], a[1], a[0] + s * v[0], a[1] + s * v[1], a[0] + t * v[0], a[1] + t * v[1])
        p = tuple(map(float, p))
        assert orient_ref(*p) == 0
        assert orient2d(*p) == 0.0
        assert orient2d_exact(*p) == 0.0


def test_incircle_exactly_zero():
    assert len(COCIRCULAR) > 100
    for p in COCIRCULAR:
        assert incircle_ref(*p) == 0, p
        assert incircle(*p) == 0.0, p
        assert incircle_exact(*p) == 0.0, p


def test_known_signs():
    # counter-clockwise unit triangle
    assert orient2d(0.0, 0.0, 1.0, 0.0, 0.0, 1.0) > 0
    assert orient2d(0.0, 0.0, 0.0, 1.0, 1.0, 0.0) < 0
    # d inside / outside the circle through CCW a, b, c
    assert incircle(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.25, 0.25) > 0
    assert incircle(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 3.0, 3.0) < 0
    assert incircle_exact(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.25, 0.25) > 0
    assert incircle_exact(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 3.0, 3.0) < 0
    # one ulp off a cocircular square, both ways
    assert incircle(0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, nudge(2.0, -1)) > 0
    assert incircle(0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 0.0, nudge(2.0, 1)) < 0
    # values are close to the determinant in both stages
    assert orient2d(0.0, 0.0, 1.0, 0.0, 0.0, 1.0) == 1.0
    assert incircle(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 3.0, 3.0) == -12.0


# --- antisymmetry -------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.one_of(near_collinear(), st.lists(coord, min_size=6, max_size=6)))
def test_orient2d_antisymmetry(p):
    ax, ay, bx, by, cx, cy = p
    s = sign(orient2d(ax, ay, bx, by, cx, cy))
    assert s == sign(orient_ref(*p))
    # transpositions flip the sign, cyclic shifts keep it
    assert sign(orient2d(bx, by, ax, ay, cx, cy)) == -s
    assert sign(orient2d(ax, ay, cx, cy, bx, by)) == -s
    assert sign(orient2d(cx, cy, bx, by, ax, ay)) == -s
    assert sign(orient2d(bx, by, cx, cy, ax, ay)) == s
    assert sign(orient2d(cx, cy, ax, ay, bx, by)) == s


@settings(max_examples=300, deadline=None)
@given(st.one_of(near_cocircular(), st.lists(coord, min_size=8, max_size=8)))
def test_incircle_antisymmetry(p):
    a, b, c, d = p[0:2], p[2:4], p[4:6], p[6:8]
    s = sign(incircle(*a, *b, *c, *d))
    assert s == sign(incircle_ref(*p))
    # the determinant is alternating in all four points
    assert sign(incircle(*b, *a, *c, *d)) == -s
    assert sign(incircle(*a, *c, *b, *d)) == -s
    assert sign(incircle(*c, *b, *a, *d)) == -s
    assert sign(incircle(*d, *b, *c, *a)) == -s
    assert sign(incircle(*b, *c, *a, *d)) == s


# --- callable from njit code --------------------------------------------------


@njit
def _signs_njit(p):
    out = np.empty((p.shape[0], 2))
    for i in range(p.shape[0]):
        q = p[i]
        out[i, 0] = orient2d(q[0], q[1], q[2], q[3], q[4], q[5])
        out[i, 1] = incircle(q[0], q[1], q[2], q[3], q[4], q[5], q[6], q[7])
    return np.sign(out)


def test_callable_from_njit():
    rng = np.random.default_rng(5)
    th = rng.uniform(0, 2 * np.pi, (50, 4))
    p = np.empty((50, 8))
    p[:, 0::2] = 1e3 + 10.0 * np.cos(th)
    p[:, 1::2] = -2e3 + 10.0 * np.sin(th)
    got = _signs_njit(p)
    want = np.array([[sign(orient_ref(*q[:6])), sign(incircle_ref(*q))] for q in p.tolist()])
    assert np.array_equal(got, want)
