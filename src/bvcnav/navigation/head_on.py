"""Head-on stalls: flag a pair pressing against each other early; end a detour once the way is open.

Notation: robots ``i`` and ``j`` at ``p_i``, ``p_j`` with radii ``r_i``,
``r_j`` (``r_s`` in a uniform fleet), unit directions ``u_i``, ``u_j`` to their
nominal targets; ``n = (p_j - p_i) / |p_j - p_i|``. The pair is in *contact*
when ``|p_j - p_i| < r_i + r_j + gap`` and ``i`` *presses* on ``j`` when
``u_i . n > c``.

Two robots in contact share a buffered Voronoi cell edge through (almost)
each of them (Zhou et al. 2017, Lemma 1): neither can move towards the other.
When both press on the other with opposing headings (``u_i . u_j < 0``) and
both have stood still for ``k`` steps, they stand until something else moves:
the pair is flagged stuck at once (instead of after ``stall_steps``) and both
start the right-hand detour of :class:`bvcnav.navigation.navigator.Navigator`
(Zhou et al. 2017, Sec. V: everyone turns the same way, so the two slide past
each other's right side).

A detour runs for ``detour_steps`` whatever happens; in an open crowd the
blocker has often moved on after one or two steps, and the robot kept moving
at 90 degrees to its goal, losing up to ``detour_steps`` steps (and as many to
come back). A rotating detour therefore ends as soon as the robot presses on
no robot in contact: its line ahead is open.

Only targets change (which rule chooses them, and when); every robot still
moves inside its own buffered Voronoi cell, so Theorem 1 of Zhou et al. keeps
every pair ``>= 2 r_s`` apart whatever this module decides.
"""

from __future__ import annotations

import numpy as np

from .contact_kernels import head_on_flags

__all__ = ["head_on_state"]


def head_on_state(
    positions,
    nominal,
    stall_count,
    detour_left,
    idle,
    *,
    contact: float,
    min_stall: int,
    radii=None,
    toward: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Head-on stalled pairs and robots whose way ahead is open (module docstring).

    Parameters
    ----------
    positions, nominal : (N, 2) array-likes, m
        Positions and nominal targets.
    stall_count : (N,) int array-like
        Consecutive stalled steps of each robot.
    detour_left : (N,) int array-like
        Steps left of each robot's detour (robots detouring are never flagged again).
    idle : (N,) bool array-like
        Robots home or waiting on purpose (never flagged).
    contact : float, m
        Contact distance ``2 r_s + gap`` of a uniform fleet.
    min_stall : int
        ``k``: stalled steps of both robots before the pair is flagged.
    radii : (N,) array-like, m, optional
        Robot radii of a mixed fleet: the contact distance of a pair is ``contact - 2 r_s + r_i + r_j``
        with ``r_s = min(radii)``.
    toward : float
        ``c``: the cosine above which a robot presses on the other.

    Returns
    -------
    early : (N,) bool array
        Robots of a head-on stalled pair.
    free : (N,) bool array
        Robots pressing on no robot in contact.
    """
    p = np.asarray(positions, dtype=float)
    m = len(p)
    early = np.zeros(m, dtype=bool)
    free = np.ones(m, dtype=bool)
    if m < 2:
        return early, free
    r = None if radii is None else np.asarray(radii, dtype=float)
    extra = 0.0 if r is None else 2 * float(r.max() - r.min())
    stalled = (np.asarray(stall_count) >= min_stall) & ~np.asarray(idle, dtype=bool)
    stalled &= np.asarray(detour_left) == 0
    pc = np.ascontiguousarray(p)
    nom = np.ascontiguousarray(nominal, dtype=np.float64)
    return head_on_flags(pc, nom, np.ascontiguousarray(stalled), contact + extra, contact, r, toward)
