"""Admission of a whole one-way file to a passage two robots wide.

:class:`bvcnav.navigation.passages.PassageRule` admits one robot at a time at a
door (the head, once every robot admitted before it is in line with the mouth):
two robots cannot pass each other in a one-lane passage, and a file that enters
in order leaves in order. The one-lane test is on the *eroded* width, ``w - 2 r_s
< 4 r_s``: a passage up to ``6 r_s`` wide is one lane for two-way traffic (two
cells pass each other only slowly until the eroded width is twice ``2 r_s``),
but from ``w >= 4 r_s`` on two centres fit abreast (``2 r_s`` apart, ``r_s``
from each wall), so a *one-way* flow needs no order at all: serialising it
makes a funnel exit 6 r_s wide twice as slow as no rule (Menge's bottleneck).

Rule: while no robot of the other direction requests the passage and none is
admitted (the token's direction is the only traffic), every requester of the
token's direction is admitted at once where the free width reaches ``abreast r_s``
(default ``6 r_s``, to rounding: the one-lane bound itself, where the eroded
width is two lanes of ``2 r_s``; a funnel exit 6 r_s wide). As soon as a robot of
the other direction requests, admissions stop as before (the passage empties, the
token turns), so two-way traffic is served exactly as before.

Measured from ``4 r_s + step`` on instead (two centres abreast with a step of
slack), whole files doubled the evacuation of a room through a door 5 r_s wide
(20 robots 24.0 -> 48.0 s, 40 robots 43.8 -> 84.6 s: the file converges on the
door at once and jams in its mouth, where one-at-a-time admission feeds it in
line) and slowed the grid-map warehouse at ``r_s = 0.35`` (44.0 -> 52.2 s),
though Menge's maze went 546.6 -> 424.4 s; so the bound is the one-lane bound.
At that bound it is still off by default (``DeadlockOptions.passage_file_admission``):
the funnel of Menge's bottleneck, 50 robots, 70.8 -> 33.0 s (no rule: 33.8 s), but
100 robots through a door 6 r_s wide in a flat wall 79.4 -> 173.4 s.

Targets only move, so safety (Zhou et al. 2017, Lemma 1) is untouched.
"""

from __future__ import annotations

import numpy as np

__all__ = ["abreast_width", "file_grant"]


def abreast_width(unit: float, abreast: float = 6.0) -> float:
    """Free width from which a one-way file is admitted whole, m: ``abreast unit`` less rounding (``1e-9``).

    Parameters
    ----------
    unit : float, m
        ``r_s``.
    abreast : float, units of r_s
    """
    return float(abreast) * float(unit) * (1.0 - 1e-9)


def file_grant(width: float, bound: float, grant: np.ndarray, other_waits: bool, other_admitted: bool) -> np.ndarray:
    """Robots admitted as a file: all of ``grant`` when the traffic is one-way and two fit abreast, else none.

    Parameters
    ----------
    width : float, m
        The passage's free width.
    bound : float, m
        :func:`abreast_width`.
    grant : (N,) bool array
        Requesters of the token's direction the rule may admit.
    other_waits, other_admitted : bool
        Whether a robot of the other direction requests the passage, or is admitted to it.

    Returns
    -------
    (N,) bool array (new)
    """
    one_way = not other_waits and not other_admitted
    if one_way and width >= bound:
        return np.array(grant, dtype=bool, copy=True)
    return np.zeros(len(grant), dtype=bool)
