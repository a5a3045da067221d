"""Exact ties of route costs in a scaled or shifted scene.

Routes on a lattice of starts and goals tie: two node sequences along one line
cost the same length. Computed in metres, the tie is broken by the rounding of
the coordinates, which differs between a scene and the same scene scaled by
``L`` or shifted far from the origin, so the two would get different routes.
Shortest-path searches therefore run on costs counted in quanta
``q = unit 2^-QUANTUM_BITS`` of the scene's length unit (``r_s``, or the
roadmap's clearance, both scaled with the scene) and rounded to integers: equal
costs are exactly equal and their sums exact (below ``2^53``), so Dijkstra
breaks a tie by node order, the same at every scale and offset. Costs closer
than ``q`` (a few millionths of ``r_s``) are not told apart.
"""

from __future__ import annotations

import math

import numpy as np

from ..tolerances import LENGTH_RTOL

__all__ = ["QUANTUM_BITS", "length_quantum", "in_quanta", "ceil_ties_up"]

#: Bits of the length unit below the quantum (``q = unit 2^-QUANTUM_BITS``).
QUANTUM_BITS = 20


def length_quantum(unit: float) -> float:
    """The quantum ``unit 2^-QUANTUM_BITS`` (m); 0 for a zero or non-finite ``unit`` (no rounding).

    >>> length_quantum(0.2) == 0.2 / 2**20
    True
    """
    unit = float(unit)
    if not unit > 0 or not math.isfinite(unit):
        return 0.0
    return unit * 2.0**-QUANTUM_BITS


def in_quanta(lengths, quantum: float) -> np.ndarray:
    """``lengths`` (m) as whole numbers of ``quantum`` (new float array; ``inf`` stays; ``quantum = 0``: a copy).

    >>> in_quanta([0.1, 0.30000000000000004, np.inf], 0.1).tolist()
    [1.0, 3.0, inf]
    """
    w = np.array(lengths, dtype=float)
    if quantum > 0:
        with np.errstate(invalid="ignore"):
            w = np.where(np.isfinite(w), np.rint(w / quantum), w)
    return w


def ceil_ties_up(ratio) -> np.ndarray:
    """``ceil(ratio)`` of a ratio of lengths, a whole number (to ``LENGTH_RTOL``) counted as the next one (int array).

    ``2.4 / 0.2`` is ``12.000000000000002`` in floating point and ``0.12 / 0.01`` is ``11.999999999999998``;
    both are 13 here, at every scale: ``floor(ratio (1 + LENGTH_RTOL)) + 1``.

    >>> ceil_ties_up([2.4 / 0.2, 0.12 / 0.01, 12.5]).tolist()
    [13, 13, 13]
    """
    return (np.floor(np.asarray(ratio, dtype=float) * (1.0 + LENGTH_RTOL)) + 1).astype(np.int64)
