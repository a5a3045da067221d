"""The numerical tolerances of bvcnav: one name per meaning, defined once.

``NUMERICAL_MARGIN``
    Added to ``r_s`` when building buffered Voronoi cells (m). Rounding can
    then never let robots that stay in their cells drift below ``2 r_s``;
    far from the origin :func:`bvcnav.compute_cells` raises it to a few ulps
    of the coordinates (see :mod:`bvcnav.cells`).
``INSIDE_TOL``
    A point at most this far (m) outside a polygon, cell, region or half-plane
    counts as inside: validation of starts and goals, workspace checks, the
    optimisers' cell check before projecting.
``LENGTH_RTOL``
    Navigation compares lengths that tie in exact arithmetic (a robot that
    stopped exactly on a passage's staging line, a whole number of steps): two lengths
    closer than this fraction of the compared length count as equal, so the
    rounding of a scene shifted far from the origin (``|x| 2^-52``, about
    ``2e-11`` m at 1e5 m) decides no tie, at any scale.
``COLLISION_TOL``
    A pair closer than ``2 r_s - COLLISION_TOL`` (m) counts as a collision in
    the metrics; so does a robot more than this outside the workspace.
"""

from __future__ import annotations

__all__ = ["NUMERICAL_MARGIN", "INSIDE_TOL", "COLLISION_TOL", "LENGTH_RTOL"]

NUMERICAL_MARGIN = 1e-9
INSIDE_TOL = 1e-9
COLLISION_TOL = 1e-9
LENGTH_RTOL = 1e-6
