"""Smoothness of trajectories: finite-difference acceleration and jerk.

For positions ``p_t`` sampled every ``dt`` seconds::

    a_t = (p_{t+2} - 2 p_{t+1} + p_t) / dt^2                      (m/s^2)
    j_t = (p_{t+3} - 3 p_{t+2} + 3 p_{t+1} - p_t) / dt^3          (m/s^3)

``mean_sq_accel`` and ``mean_sq_jerk`` are the means of ``||a_t||^2`` and
``||j_t||^2`` over all robots and all available ``t``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["smoothness"]


def smoothness(positions, dt: float) -> dict:
    """Mean squared acceleration and jerk of a run.

    Parameters
    ----------
    positions : (T+1, N, 2) array, m
        Positions at every step.
    dt : float, s
        Step length.

    Returns
    -------
    dict with ``mean_sq_accel`` (m^2/s^4) and ``mean_sq_jerk`` (m^2/s^6);
    0.0 when there are too few steps.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(6) * 0.5
    >>> p = np.stack([t**2, 0 * t], axis=1)[:, None, :]   # a = 2, j = 0
    >>> s = smoothness(p, 0.5)
    >>> round(s["mean_sq_accel"], 9), round(s["mean_sq_jerk"], 9)
    (4.0, 0.0)
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[2] != 2:
        raise ValueError(f"positions: expected a (T+1, N, 2) array, got shape {p.shape}")
    if not dt > 0:
        raise ValueError(f"dt: expected a number > 0, got {dt!r}")
    out = {}
    for key, order in (("mean_sq_accel", 2), ("mean_sq_jerk", 3)):
        if len(p) <= order:
            out[key] = 0.0
            continue
        d = np.diff(p, n=order, axis=0) / dt**order
        sq = np.einsum("tnd,tnd->tn", d, d)
        present = np.isfinite(sq)  # NaN: a robot absent in one of the steps (joined or left)
        if present.all():
            out[key] = float(sq.mean())
        else:
            out[key] = float(sq[present].mean()) if present.any() else 0.0
    return out
