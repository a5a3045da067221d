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

Where the approach narrows to the mouth (:func:`narrow_approach`: a funnel, its walls no more than
the depth off the exit strip at the first queue row's depth on both sides) the file is admitted whole
even with the option off: the walls bring the crowd in along the axis, two abreast, and the two files
pass the exit at once (50 robots through a funnel exit 6 r_s wide 70.8 -> 33.0 s); at a door in a flat
wall the crowd comes from the sides and a whole file arches in the mouth (100 robots 79.4 -> 173.4 s),
so there the robots are admitted one at a time.

Targets only move, so safety (Zhou et al. 2017, Lemma 1) is untouched.
"""

from __future__ import annotations

import numpy as np

__all__ = ["abreast_width", "file_grant", "files_abreast", "narrow_approach"]


def abreast_width(unit: float, abreast: float = 6.0) -> float:
    """Free width from which a one-way file is admitted whole, m: ``abreast unit`` less rounding (``1e-9``).

    Parameters
    ----------
    unit : float, m
        ``r_s``.
    abreast : float, units of r_s
    """
    return float(abreast) * float(unit) * (1.0 - 1e-9)


def files_abreast(width: float, unit: float) -> int:
    """Files that pass a passage ``width`` wide abreast with slack: one per ``2 r_s`` of free width ``w - 2 r_s``
    (centres ``2 r_s`` apart, ``r_s`` off each wall), at least one; two at ``6 r_s``, one at ``3-5 r_s``.

    On deck (doors between wall obstacles) this many admitted robots may walk to the staging point at
    once (``PassageRule._head``). Measured on rooms of 100 and 150 robots leaving through a door 6 r_s
    wide in a flat wall: 79.4 / 86.8 / 122.0 s -> 66.4 / 65.4 / 91.6 s (three at a time: 70.2 / 67.8 /
    112.6 s; the whole file: 173.4 s for the first).

    Parameters
    ----------
    width : float, m
    unit : float, m
        ``r_s``.
    """
    return max(1, int(np.floor((float(width) - 2 * float(unit)) / (2 * float(unit)) * (1 + 1e-9))))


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


def narrow_approach(center, u, n, width: float, half_length: float, d: int, unit: float, step: float, free) -> bool:
    """Whether the approach of direction ``d`` narrows to the mouth (a funnel), not a wall face.

    At the depth of the first queue row, ``b = 4 r_s + step`` behind the mouth (``.passage_queue.LANE_RS``),
    the free space (``free``: where a centre may park, ``2 r_s`` off walls) ends within ``b`` of the exit
    strip's edge (``w / 2`` off the axis) on both sides: its walls slope in at least as steeply as 45
    degrees, so the crowd reaches the mouth along the axis. A door in a flat wall (free space the room's
    width across) or a room's corner is not narrow.

    Parameters
    ----------
    center, u, n : (2,) array-likes
        The gate's centre (m), crossing and gate directions (unit vectors).
    width, half_length : float, m
        Free width and half depth of the passage.
    d : {+1, -1}
        Approach direction.
    unit, step : float, m
        ``r_s`` and ``max_speed * dt``.
    free : callable or None
        ``free(points (K, 2)) -> (K,) bool``; None (no walls): not narrow.
    """
    if free is None:
        return False
    from .passage_queue import LANE_RS

    c, u_, n_ = (np.asarray(v, dtype=float) for v in (center, u, n))
    b = LANE_RS * float(unit) + float(step)
    row = c - d * (float(half_length) + b) * u_
    lat = float(width) / 2 + np.linspace(0.0, b, max(2, int(np.ceil(b / (0.5 * unit))) + 1))  # (K,) m
    pts = row + np.concatenate([lat, -lat])[:, None] * n_  # both sides
    ok = np.asarray(free(pts), dtype=bool).reshape(2, -1)
    return bool((~ok).any(axis=1).all())
