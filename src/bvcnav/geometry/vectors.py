"""Per-robot distances, compiled: ``np.linalg.norm(..., axis=1)`` costs ~0.2 ms at 10,000 robots."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["distances"]


@njit(cache=True)
def _distances(a, b, out):
    for i in range(a.shape[0]):
        dx = a[i, 0] - b[i, 0]
        dy = a[i, 1] - b[i, 1]
        out[i] = np.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def _distances_to_point(a, bx, by, out):
    for i in range(a.shape[0]):
        dx = a[i, 0] - bx
        dy = a[i, 1] - by
        out[i] = np.sqrt(dx * dx + dy * dy)


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean distances ``|a_i - b_i|``.

    A hot-path helper of the navigation layer (several calls per step): it
    checks shapes but not finiteness (NaN in, NaN out).

    Parameters
    ----------
    a : (N, 2) array_like, m
    b : (N, 2) array_like, or one point (2,), m

    Returns
    -------
    (N,) float array, m
    """
    a = _real(a, "a")
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"a: expected an array of shape (N, 2), got shape {a.shape}")
    out = np.empty(len(a))
    b = _real(b, "b")
    if b.ndim == 1:
        if b.shape != (2,):
            raise ValueError(f"b: expected shape ({len(a)}, 2) or one point (2,), got shape {b.shape}")
        _distances_to_point(a, float(b[0]), float(b[1]), out)
    else:
        if b.shape != a.shape:
            raise ValueError(f"b: expected shape ({len(a)}, 2) or one point (2,), got shape {b.shape}")
        _distances(a, b, out)
    return out


def _real(x, name: str) -> np.ndarray:
    """C-contiguous float64 (a copy only when needed), refusing complex or non-numeric data."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    arr = np.asarray(x)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.float64)
