"""Checks for array arguments at the public boundary.

The numba kernels index their inputs without bounds checks (that is what
makes them fast), so every public function converts and checks its arguments
here first: shapes, dtypes, finiteness, index ranges and monotone CSR offsets.
Every check is O(N) (one or two passes, no Python loop over robots), so it is
cheap next to the O(N log N) step it guards.

Conventions:

* Arrays are converted to C-contiguous, writable float64 (or int64) arrays,
  copying only when the input is not one already. The caller's array is never
  written to: a returned array may *be* the caller's array, so callers of these
  helpers must not modify what they get back in place.
* Errors are one-line :class:`ValueError` messages that start with the
  argument's name and say what was expected and what came.
"""

from __future__ import annotations

import numbers

import numpy as np
from numba import njit

__all__ = [
    "as_points",
    "as_vector",
    "as_polygon",
    "as_index_array",
    "check_csr",
    "check_offsets",
    "check_number",
    "check_positive",
    "check_nonnegative",
    "max_abs",
]


def _as_real_array(x, name: str) -> np.ndarray:
    """``np.asarray(x)`` refusing complex, boolean, object and string data."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged lists
        raise ValueError(f"{name}: expected an array of real numbers ({exc})") from None
    if a.dtype.kind == "c":
        raise ValueError(f"{name}: expected real numbers, got complex dtype {a.dtype} (take .real explicitly)")
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {a.dtype}")
    return a


def _float64(a: np.ndarray) -> np.ndarray:
    """C-contiguous writable float64 view of ``a``, copying only when needed."""
    if a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")  # always a fresh, writable copy


@njit(cache=True)
def _max_abs(flat):
    """Largest ``|x|`` of a non-empty float64 array, NaN if it holds a NaN (exact: comparisons only)."""
    lo = flat[0]
    hi = flat[0]
    for v in flat:
        if v != v:
            return np.nan
        lo = min(lo, v)
        hi = max(hi, v)
    return max(-lo, hi)


def max_abs(a: np.ndarray) -> float:
    """Largest ``|a|`` of a non-empty float array; NaN if ``a`` holds a NaN.

    One compiled pass over float64 arrays (two numpy reductions cost ~3.5 us
    at 100 robots, the pass ~0.5 us); other dtypes take the reductions.
    """
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous and a.size:
        return float(_max_abs(a.reshape(-1)))
    lo = float(a.min())
    hi = float(a.max())
    return max(-lo, hi) if lo == lo and hi == hi else float("nan")


@njit(cache=True)
def _all_finite(flat):
    for v in flat:
        if v - v != 0.0:  # NaN and +-inf
            return False
    return True


@njit(cache=True)
def _all_finite_points(a):
    for i in range(a.shape[0]):
        if a[i, 0] - a[i, 0] != 0.0 or a[i, 1] - a[i, 1] != 0.0:  # NaN and +-inf
            return False
    return True


def _check_finite(a: np.ndarray, name: str) -> None:
    # a compiled scan: ~0.3 us for 100 robots against ~2 us for two numpy reductions
    if a.size and not _all_finite(a.reshape(-1)):
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")


def as_points(x, name: str, n: int | None = None, *, min_rows: int = 0) -> np.ndarray:
    """An ``(N, 2)`` array of finite coordinates as C-contiguous writable float64.

    Parameters
    ----------
    x : array_like (N, 2)
        Any real dtype, memory order or strides; lists too.
    name : str
        Argument name used in error messages.
    n : int, optional
        Required number of rows.
    min_rows : int
        Smallest accepted number of rows.

    Returns
    -------
    (N, 2) float64 array: ``x`` itself when it already is one (do not modify
    it in place), else a copy.

    Raises
    ------
    ValueError
        Complex or non-numeric data, a wrong shape, NaN or inf.
    """
    if (
        type(x) is np.ndarray
        and x.dtype == np.float64
        and x.ndim == 2
        and x.shape[1] == 2
        and (n is None or x.shape[0] == n)
        and x.shape[0] >= min_rows
        and x.flags.c_contiguous
        and x.flags.writeable
    ):  # already what the kernels take (the common case inside a step): finiteness only, one compiled scan
        if not _all_finite_points(x):
            raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
        return x
    a = _as_real_array(x, name)
    if a.ndim != 2 or a.shape[1] != 2:
        want = "(N, 2)" if n is None else f"({n}, 2)"
        raise ValueError(f"{name}: expected an array of shape {want}, got shape {a.shape}")
    if n is not None and a.shape[0] != n:
        raise ValueError(f"{name}: expected shape ({n}, 2) (one row per robot), got {a.shape}")
    if a.shape[0] < min_rows:
        raise ValueError(f"{name}: expected at least {min_rows} row{'s' if min_rows != 1 else ''}, got {a.shape[0]}")
    a = _float64(a)
    _check_finite(a, name)
    return a


def as_vector(x, name: str, size: int = 2) -> np.ndarray:
    """A ``(size,)`` array of finite real numbers as float64 (a copy when needed)."""
    a = _as_real_array(x, name)
    if a.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {a.shape}")
    a = _float64(a)
    _check_finite(a, name)
    return a


def as_polygon(x, name: str) -> np.ndarray:
    """A convex polygon in counter-clockwise order, ``(M, 2)`` float64, M >= 3.

    Collinear vertices are allowed (to a relative tolerance of 1e-12);
    clockwise, reflex, degenerate (zero area) or non-finite polygons are refused.
    """
    v = as_points(x, name)
    if len(v) < 3:
        raise ValueError(f"{name}: a polygon needs at least 3 vertices, got {len(v)}")
    code, where = _polygon_problem(v)
    if code == 1:
        raise ValueError(f"{name}: expected a polygon with positive area, got a degenerate one")
    if code == 2:
        raise ValueError(f"{name}: expected counter-clockwise vertices, got clockwise ones (reverse the order)")
    if code == 3:
        raise ValueError(f"{name}: expected a convex polygon, got a reflex vertex at index {where}")
    return v


@njit(cache=True)
def _polygon_problem(v):
    """(code, vertex): 0 a convex CCW polygon; 1 degenerate; 2 clockwise; 3 reflex at ``vertex``.

    Signed area relative to the first vertex (no cancellation far from the
    origin); turns at vertices with a relative tolerance of 1e-12 (collinear is fine).
    """
    m = v.shape[0]
    scale = 0.0
    area2 = 0.0
    for k in range(m):
        k2 = k + 1 if k + 1 < m else 0
        scale = max(scale, abs(v[k2, 0] - v[k, 0]), abs(v[k2, 1] - v[k, 1]))
        area2 += (v[k, 0] - v[0, 0]) * (v[k2, 1] - v[0, 1]) - (v[k2, 0] - v[0, 0]) * (v[k, 1] - v[0, 1])
    scale *= scale
    if not scale > 0.0 or abs(area2) <= 1e-12 * scale:
        return 1, 0
    if area2 < 0.0:
        return 2, 0
    for k in range(m):
        k1 = k + 1 if k + 1 < m else 0
        k2 = k1 + 1 if k1 + 1 < m else 0
        ex = v[k1, 0] - v[k, 0]
        ey = v[k1, 1] - v[k, 1]
        fx = v[k2, 0] - v[k1, 0]
        fy = v[k2, 1] - v[k1, 1]
        if ex * fy - ey * fx < -1e-12 * scale:
            return 3, k1
    return 0, 0


def check_number(x, name: str, *, low: float = -np.inf, strict: bool = False, finite: bool = True) -> float:
    """A real scalar ``>= low`` (``> low`` if ``strict``) as a Python float.

    Refuses complex numbers, booleans, strings, arrays with more than one
    element, NaN, and (when ``finite``) infinities.
    """
    if type(x) is float:  # the common case: skips the slow abstract-class checks below
        if x != x or (finite and (x == np.inf or x == -np.inf)):
            raise ValueError(f"{name}: expected a finite number, got {x}")
        if x < low or (strict and x == low):
            raise ValueError(f"{name}: expected a number {'>' if strict else '>='} {low:g}, got {x}")
        return x
    if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real | np.ndarray):
        raise ValueError(f"{name}: expected a real number, got {x!r}")
    if isinstance(x, np.ndarray):
        if x.shape not in ((), (1,)) or x.dtype.kind not in "iuf":
            raise ValueError(f"{name}: expected a real number, got an array of shape {x.shape} and dtype {x.dtype}")
        x = x.reshape(())[()]
    v = float(x)
    if v != v or (finite and not np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite number, got {v}")
    if v < low or (strict and v == low):
        raise ValueError(f"{name}: expected a number {'>' if strict else '>='} {low:g}, got {v}")
    return v


def check_positive(x, name: str) -> float:
    """A finite real number > 0."""
    return check_number(x, name, low=0.0, strict=True)


def check_nonnegative(x, name: str, *, finite: bool = True) -> float:
    """A real number >= 0 (finite unless ``finite=False``, which admits +inf)."""
    return check_number(x, name, low=0.0, finite=finite)


def as_index_array(x, name: str) -> np.ndarray:
    """A 1-D integer array as C-contiguous int64 (a copy when needed); floats and booleans are refused."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a 1-D array of integers ({exc})") from None
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array of integers, got shape {a.shape}")
    if a.dtype.kind not in "iu":
        if a.size == 0 and a.dtype.kind == "f":  # np.array([]) is float64: harmless
            return np.zeros(0, dtype=np.int64)
        raise ValueError(f"{name}: expected integers, got dtype {a.dtype}")
    if a.dtype.kind == "u" and a.size and int(a.max()) > np.iinfo(np.int64).max:
        raise ValueError(f"{name}: index {int(a.max())} does not fit in int64")
    if a.dtype == np.int64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.int64, order="C")


@njit(cache=True)
def _csr_problem(ptr, idx, n_items, n_targets, no_self):
    """First defect of CSR offsets ``ptr`` (and entries ``idx``): (code, where, value); code 0 means none.

    1: ptr[0] != 0; 2: ptr decreases after row ``where``; 3: ptr[-1] != n_items;
    4: idx[where] = value is out of [0, n_targets); 5: row ``where`` lists itself.
    ``idx`` may be empty with ``n_items > 0``: then only the offsets are checked.
    """
    n = ptr.shape[0] - 1
    if ptr[0] != 0:
        return 1, 0, ptr[0]
    for i in range(n):
        if ptr[i + 1] < ptr[i]:
            return 2, i, ptr[i + 1]
    if ptr[n] != n_items:
        return 3, n, ptr[n]
    if idx.shape[0] != n_items:
        return 0, 0, 0
    lo = n_targets
    hi = -1
    for e in range(idx.shape[0]):  # a flat min / max pass (vectorised), the cheap common case
        j = idx[e]
        lo = min(lo, j)
        hi = max(hi, j)
    if idx.shape[0] and (lo < 0 or hi >= n_targets):
        for e in range(idx.shape[0]):
            if idx[e] < 0 or idx[e] >= n_targets:
                return 4, e, idx[e]
    if no_self:
        for i in range(n):
            for e in range(ptr[i], ptr[i + 1]):
                if idx[e] == i:
                    return 5, i, i
    return 0, 0, 0


def _raise_csr(code, where, value, name, what, n_items, n_targets):
    if code == 1:
        raise ValueError(f"{name}: offsets must start at 0, got {value}")
    if code == 2:
        raise ValueError(f"{name}: offsets must be non-decreasing, got a decrease after row {where}")
    if code == 3:
        raise ValueError(f"{name}: offsets must end at the number of {what} {n_items}, got {value}")
    if code == 4:
        raise ValueError(f"{name}: indices must be in [0, {n_targets}), got {value}")
    if code == 5:
        raise ValueError(f"{name}: robot {where} lists itself as a neighbour")


def _offsets(ptr, n: int, name: str) -> np.ndarray:
    p = as_index_array(ptr, f"{name}: offsets")
    if p.shape != (n + 1,):
        raise ValueError(f"{name}: expected offsets of shape ({n + 1},) (robots + 1), got {p.shape}")
    return p


def check_csr(ptr, idx, n: int, name: str, n_targets: int | None = None, *, no_self: bool = False):
    """Validate a CSR adjacency ``idx[ptr[i]:ptr[i + 1]]`` of ``n`` rows.

    Parameters
    ----------
    ptr : (n + 1,) integer array_like
        Starts at 0, non-decreasing, ends at ``len(idx)``.
    idx : (E,) integer array_like
        Entries in ``[0, n_targets)`` (default ``n``).
    n : int
        Number of rows.
    name : str
        Argument name used in error messages.
    no_self : bool
        Also refuse row ``i`` listing ``i``.

    Returns
    -------
    ptr, idx : int64 arrays (the inputs themselves when already C-contiguous int64)
    """
    p = _offsets(ptr, n, name)
    q = as_index_array(idx, f"{name}: indices")
    m = n if n_targets is None else n_targets
    code, where, value = _csr_problem(p, q, len(q), m, no_self)
    if code:
        _raise_csr(code, int(where), int(value), name, "indices", len(q), m)
    return p, q


_NO_INDICES = np.zeros(0, dtype=np.int64)


def check_offsets(offsets, n: int, n_items: int, name: str) -> np.ndarray:
    """Validate CSR offsets of ``n`` rows over ``n_items`` items (e.g. polygon vertices).

    Returns
    -------
    (n + 1,) int64 array: starts at 0, non-decreasing, ends at ``n_items``.
    """
    p = _offsets(offsets, n, name)
    code, where, value = _csr_problem(p, _NO_INDICES, n_items, 0, False)
    if code:
        _raise_csr(code, int(where), int(value), name, "vertices", n_items, 0)
    return p
