"""Per-robot distances, compiled: ``np.linalg.norm(..., axis=1)`` costs ~0.2 ms at 10,000 robots."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..validation import as_points, as_vector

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

    Parameters
    ----------
    a : (N, 2) array_like, m
    b : (N, 2) array_like, or one point (2,), m

    Returns
    -------
    (N,) float array, m
    """
    a = as_points(a, "a")
    out = np.empty(len(a))
    if np.ndim(b) == 1:
        pb = as_vector(b, "b")
        _distances_to_point(a, float(pb[0]), float(pb[1]), out)
    else:
        _distances(a, as_points(b, "b", len(a)), out)
    return out
