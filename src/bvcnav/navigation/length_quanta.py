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

__all__ = ["QUANTUM_BITS", "length_quantum", "in_quanta", "first_leg_tiebreak", "ceil_ties_up"]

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


def first_leg_tiebreak(lengths, quantum: float) -> np.ndarray:
    """A fraction of a quantum to add to the cost of a route's first leg: among routes of equal cost
    (in whole quanta) the one whose first waypoint is nearest wins.

    ``0.5 l / (l + unit)`` for a first leg of length ``l`` (``unit = quantum 2^QUANTUM_BITS``): below
    half a quantum, so it never outweighs a real difference of cost, and increasing in ``l``, the
    same at every scale. Routes to either post of a door that the start sees cost the same round a
    mirror-symmetric wall; every robot then aims at the near post first (the corner it meets first),
    whichever the rounding (a one-lane door crossed both ways without the passage rule: 156 steps
    with route recovery, none cutting across to the far post). ``quantum = 0``: zeros.

    >>> first_leg_tiebreak([0.0, 0.2, np.inf], 0.2 / 2**20).tolist()
    [0.0, 0.25, 0.5]
    """
    w = np.asarray(lengths, dtype=float)
    if not quantum > 0:
        return np.zeros(w.shape)
    with np.errstate(invalid="ignore", over="ignore"):
        x = w / (quantum * 2.0**QUANTUM_BITS)
        return np.where(np.isfinite(x), 0.5 * x / (1.0 + x), 0.5)
