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


def distances(a, b) -> np.ndarray:
    """Row-wise Euclidean distances ``|a_i - b_i|``.

    Parameters
    ----------
    a : (N, 2) array, m
    b : (N, 2) or (2,) array, m (one point is broadcast to every row)

    Returns
    -------
    (N,) float array, m
    """
    a = np.asarray(a, dtype=float)
    b = np.broadcast_to(np.asarray(b, dtype=float), a.shape)
    out = np.empty(len(a))
    _distances(a, b, out)
    return out
