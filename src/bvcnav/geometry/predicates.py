"""Exact-sign orientation and incircle predicates for 2D Delaunay work.

After Shewchuk, *Adaptive Precision Floating-Point Arithmetic and Fast Robust
Geometric Predicates* (Discrete Comput. Geom. 18, 1997).

What is exact
-------------
The **sign** of :func:`orient2d` and :func:`incircle` is the sign of the
determinant evaluated in exact real arithmetic on the given doubles, so
collinear / cocircular inputs give exactly ``0.0``. The magnitude is only an
approximation of the determinant.

Why it is exact
---------------
1. *Filter.* The determinant is first evaluated in ordinary floating point
   together with Shewchuk's a-priori error bound, ``(3 + 16 eps) eps`` (orient2d)
   or ``(10 + 96 eps) eps`` (incircle) times the permanent (the same sum with
   absolute values), ``eps = 2**-53``. If ``|det|`` exceeds the bound, its sign
   is certainly right and it is returned.
2. *Exact stage* (:func:`orient2d_exact`, :func:`incircle_exact`). Otherwise the
   determinant is recomputed as an *expansion*: a sum of non-overlapping
   doubles, stored in increasing magnitude, that equals the value exactly.
   Every coordinate difference ``a - b`` becomes a 2-term expansion with
   ``two_diff`` (the difference itself is not exact in floating point), and the
   expansions are multiplied and added with the error-free transformations
   ``two_sum`` and ``two_product`` (Dekker's split with ``2**27 + 1``: no fma is
   assumed) inside ``scale_expansion_zeroelim`` and
   ``fast_expansion_sum_zeroelim``. Zero components are dropped, so the
   largest component is the last one and carries the sign of the sum.

The arithmetic is exact as long as nothing overflows or underflows. That holds
when every nonzero coordinate has magnitude at least ``2**-485`` (about
``1e-146``) for orient2d and ``2**-216`` (about ``1e-65``) for incircle (then all
products are multiples of ``2**-1074``), and magnitude at most about ``1e150``
(orient2d) or ``1e75`` (incircle, whose terms are of degree 4).

All four functions are numba-compiled on first use (not at import: the exact
stage takes seconds to compile, and only the kinetic neighbours need it), are
meant for float64 arguments, and can be called from Python and from other
``@njit`` code.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["incircle", "incircle_exact", "orient2d", "orient2d_exact"]

_EPS = 2.0**-53
_SPLITTER = 2.0**27 + 1.0
_CCW_BOUND_A = (3.0 + 16.0 * _EPS) * _EPS
_ICC_BOUND_A = (10.0 + 96.0 * _EPS) * _EPS


# --- error-free transformations ------------------------------------------------


@njit(cache=True)
def _two_sum(a, b):
    """``(x, y)`` with ``x = fl(a + b)`` and ``x + y = a + b`` exactly (Knuth)."""
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@njit(cache=True)
def _two_diff(a, b):
    """``(x, y)`` with ``x = fl(a - b)`` and ``x + y = a - b`` exactly."""
    x = a - b
    bv = a - x
    av = x + bv
    return x, (a - av) + (bv - b)


@njit(cache=True)
def _split(a):
    """Dekker's split: ``a = hi + lo`` with each half fitting in 26 bits."""
    c = _SPLITTER * a
    big = c - a
    hi = c - big
    return hi, a - hi


@njit(cache=True)
def _two_product(a, b):
    """``(x, y)`` with ``x = fl(a * b)`` and ``x + y = a * b`` exactly (no fma)."""
    x = a * b
    ahi, alo = _split(a)
    bhi, blo = _split(b)
    err = x - ahi * bhi
    err = err - alo * bhi
    err = err - ahi * blo
    return x, alo * blo - err


# --- expansion arithmetic -------------------------------------------------------
#
# An expansion is a run of non-overlapping doubles in increasing magnitude whose
# sum is the represented value. The exact stages keep every expansion in one
# workspace array ``w`` and address it by offset and length (as Shewchuk's C
# code does with pointers): passing array views between numba functions costs
# reference counting that would dominate these short loops. Each ``*_into``
# function writes its result at offset ``h`` and returns its length; the
# docstrings give the slots a function may use.


@njit(cache=True)
def _sum_into(w, e, ne, f, nf, h):
    """``e + f`` into ``h`` (fast_expansion_sum_zeroelim); at most ``ne + nf`` slots.

    Merges the components of ``e`` and ``f`` by magnitude and accumulates them
    with ``two_sum``, keeping the nonzero round-off terms. The output must not
    overlap the inputs. An exact zero is the single component ``0.0``.
    """
    i = j = n = 0
    q = 0.0
    while i < ne or j < nf:
        # take e[i] when |e[i]| < |f[j]| (Shewchuk's sign-free comparison)
        if j >= nf or (i < ne and (w[f + j] > w[e + i]) == (w[f + j] > -w[e + i])):
            g = w[e + i]
            i += 1
        else:
            g = w[f + j]
            j += 1
        q, hh = _two_sum(q, g)
        if hh != 0.0:
            w[h + n] = hh
            n += 1
    if q != 0.0 or n == 0:
        w[h + n] = q
        n += 1
    return n


@njit(cache=True)
def _scale_into(w, e, ne, b, h):
    """``e * b`` for a double ``b`` into ``h`` (scale_expansion_zeroelim); at most ``2 ne`` slots."""
    n = 0
    q, hh = _two_product(w[e], b)
    if hh != 0.0:
        w[h + n] = hh
        n += 1
    for k in range(1, ne):
        p1, p0 = _two_product(w[e + k], b)
        s, hh = _two_sum(q, p0)
        if hh != 0.0:
            w[h + n] = hh
            n += 1
        q = p1 + s  # fast_two_sum(p1, s): |p1| >= |s|
        hh = s - (q - p1)
        if hh != 0.0:
            w[h + n] = hh
            n += 1
    if q != 0.0 or n == 0:
        w[h + n] = q
        n += 1
    return n


@njit(cache=True)
def _product_into(w, e, ne, f, nf, h, s):
    """``e * f`` into ``h``: ``e`` scaled by each component of the shorter ``f``, summed.

    At most ``cap = 2 ne nf`` slots at ``h``; scratch ``cap + 2 max(ne, nf)``
    slots at ``s``, which must overlap neither ``h`` nor the inputs.
    """
    if nf > ne:
        e, ne, f, nf = f, nf, e, ne
    cap = 2 * ne * nf
    acc, other, t = h, s, s + cap
    n = _scale_into(w, e, ne, w[f], acc)
    for k in range(1, nf):
        m = _scale_into(w, e, ne, w[f + k], t)
        n = _sum_into(w, acc, n, t, m, other)
        acc, other = other, acc
    if acc != h:
        for k in range(n):
            w[h + k] = w[acc + k]
    return n


@njit(cache=True)
def _diff_into(w, a, b, h):
    """``a - b`` exactly (``two_diff``) as the 2-term expansion ``w[h], w[h + 1]``."""
    x, y = _two_diff(a, b)
    w[h] = y
    w[h + 1] = x


@njit(cache=True)
def _dot2_into(w, x1, y1, x2, y2, sign, h):
    """``x1 y1 + sign x2 y2`` (``sign = +-1``) of 2-term expansions into ``h``: 16 slots, 44 used.

    ``_dot2_into(w, ux, ux, uy, uy, 1, h)`` is ``|u|^2`` and
    ``_dot2_into(w, ux, vy, vx, uy, -1, h)`` is ``cross(u, v)``.
    """
    p, s = h + 16, h + 32
    n1 = n2 = 0
    for k in range(2):  # a loop, not two calls, keeps numba's inlined code small
        if k == 0:
            n1 = _product_into(w, x1, 2, y1, 2, p, s)
        else:
            n2 = _product_into(w, x2, 2, y2, 2, p + 8, s)
    if sign < 0:
        for k in range(p + 8, p + 8 + n2):
            w[k] = -w[k]  # negation is exact
    return _sum_into(w, p, n1, p + 8, n2, h)


@njit(cache=True)
def _estimate(w, e, ne):
    """A double with the exact sign of expansion ``e``, close to its value.

    The float sum of the components (Shewchuk's estimate) is a few ulps from the
    value; should it come out zero, the largest component, which carries the
    sign, is returned instead.
    """
    s = 0.0
    for k in range(e, e + ne):
        s += w[k]
    top = w[e + ne - 1]
    if (s > 0.0 and top > 0.0) or (s < 0.0 and top < 0.0):
        return s
    return top


@njit(cache=True)
def _lift_times_cross_into(w, p, q, r, h):
    """``|p|^2 cross(q, r)`` into ``h``: 512 slots, 1088 used.

    ``p``, ``q``, ``r`` are offsets of difference vectors: the 2-term ``x`` at
    ``p``, the 2-term ``y`` at ``p + 2``.
    """
    lift, cross, s = h + 512, h + 528, h + 544
    n_lift = _dot2_into(w, p, p, p + 2, p + 2, 1, lift)  # its scratch is free again before cross
    n_cross = _dot2_into(w, q, r + 2, r, q + 2, -1, cross)
    return _product_into(w, lift, n_lift, cross, n_cross, h, s)


# Workspace sizes (worst case, no component vanishing): orient2d has 4
# differences (8 slots) and a cross product (16 slots, 44 used); incircle has 6
# differences (12), three terms of at most 512 slots each (the third uses at
# most 1088 while computed) and the two final sums (1024 and 1536 slots).
_ORIENT_WS = 8 + 44
_INCIRCLE_WS = 12 + 3 * 512 + 1024 + 1536


# --- orient2d -----------------------------------------------------------------


@njit(cache=True)
def orient2d_exact(ax, ay, bx, by, cx, cy):
    """Exact stage of :func:`orient2d`, no filter.

    Returns
    -------
    float
        Sign of ``(ax-cx)*(by-cy) - (ay-cy)*(bx-cx)`` in exact arithmetic;
        the magnitude is within a few ulps of the determinant.
    """
    w = np.empty(_ORIENT_WS)
    _diff_into(w, ax, cx, 0)
    _diff_into(w, ay, cy, 2)
    _diff_into(w, bx, cx, 4)
    _diff_into(w, by, cy, 6)
    n = _dot2_into(w, 0, 6, 4, 2, -1, 8)  # acx bcy - bcx acy
    return _estimate(w, 8, n)


@njit(cache=True)
def orient2d(ax, ay, bx, by, cx, cy):
    """Orientation of the triangle ``a, b, c`` with an exact sign.

    Parameters
    ----------
    ax, ay, bx, by, cx, cy : float
        Coordinates of the points ``a``, ``b``, ``c``.

    Returns
    -------
    float
        ``> 0`` when ``a, b, c`` turn counter-clockwise, ``< 0`` clockwise,
        ``0.0`` exactly when collinear: the sign of
        ``(ax-cx)*(by-cy) - (ay-cy)*(bx-cx)`` in exact arithmetic. The value
        approximates twice the signed area.
    """
    left = (ax - cx) * (by - cy)
    right = (ay - cy) * (bx - cx)
    det = left - right
    # opposite signs (or an exactly zero term) cannot cancel: the sign is right
    if left > 0.0:
        if right <= 0.0:
            return det
        detsum = left + right
    elif left < 0.0:
        if right >= 0.0:
            return det
        detsum = -left - right
    else:
        return det
    if abs(det) >= _CCW_BOUND_A * detsum:
        return det
    return orient2d_exact(ax, ay, bx, by, cx, cy)


# --- incircle -----------------------------------------------------------------


@njit(cache=True)
def incircle_exact(ax, ay, bx, by, cx, cy, dx, dy):
    """Exact stage of :func:`incircle`, no filter.

    Evaluates ``sum_cyclic |a - d|^2 * cross(b - d, c - d)`` with every
    difference as an exact two-term expansion.

    Returns
    -------
    float
        Exact sign of the incircle determinant; the magnitude is within a few
        ulps of it.
    """
    w = np.empty(_INCIRCLE_WS)
    # slots 0-11: adx, ady, bdx, bdy, cdx, cdy, each a 2-term expansion
    _diff_into(w, ax, dx, 0)
    _diff_into(w, ay, dy, 2)
    _diff_into(w, bx, dx, 4)
    _diff_into(w, by, dy, 6)
    _diff_into(w, cx, dx, 8)
    _diff_into(w, cy, dy, 10)
    # the terms |a-d|^2 cross(b-d, c-d) and its two cyclic shifts, one after
    # another from slot 12 (one call site: numba would inline three copies)
    start = np.empty(4, np.int64)
    start[0] = 12
    for k in range(3):
        p, q, r = 4 * k, 4 * ((k + 1) % 3), 4 * ((k + 2) % 3)
        start[k + 1] = start[k] + _lift_times_cross_into(w, p, q, r, start[k])
    ta, tb, tc, tab = start[0], start[1], start[2], start[3]
    nab = _sum_into(w, ta, tb - ta, tb, tc - tb, tab)
    det = tab + nab
    n = _sum_into(w, tab, nab, tc, tab - tc, det)
    return _estimate(w, det, n)


@njit(cache=True)
def incircle(ax, ay, bx, by, cx, cy, dx, dy):
    """Position of ``d`` relative to the circle through ``a, b, c``, with an exact sign.

    Parameters
    ----------
    ax, ay, bx, by, cx, cy : float
        Points ``a``, ``b``, ``c`` on the circle, in counter-clockwise order
        (clockwise order flips the sign).
    dx, dy : float
        The query point ``d``.

    Returns
    -------
    float
        ``> 0`` when ``d`` is strictly inside the circle, ``< 0`` outside,
        ``0.0`` exactly when the four points are cocircular (or ``a, b, c``
        collinear and ``d`` on their line): the sign of the determinant
        ``| adx ady adx^2+ady^2 ; bdx bdy ... ; cdx cdy ... |`` with
        ``adx = ax - dx`` etc., in exact arithmetic.
    """
    adx = ax - dx
    bdx = bx - dx
    cdx = cx - dx
    ady = ay - dy
    bdy = by - dy
    cdy = cy - dy
    bdxcdy = bdx * cdy
    cdxbdy = cdx * bdy
    cdxady = cdx * ady
    adxcdy = adx * cdy
    adxbdy = adx * bdy
    bdxady = bdx * ady
    alift = adx * adx + ady * ady
    blift = bdx * bdx + bdy * bdy
    clift = cdx * cdx + cdy * cdy
    det = alift * (bdxcdy - cdxbdy) + blift * (cdxady - adxcdy) + clift * (adxbdy - bdxady)
    permanent = (
        (abs(bdxcdy) + abs(cdxbdy)) * alift + (abs(cdxady) + abs(adxcdy)) * blift + (abs(adxbdy) + abs(bdxady)) * clift
    )
    if abs(det) > _ICC_BOUND_A * permanent:
        return det
    return incircle_exact(ax, ay, bx, by, cx, cy, dx, dy)
