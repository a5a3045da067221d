"""Queue files at a one-lane passage mouth that never block their own head.

Notation (one passage, one approach direction ``d = +-1``): ``c`` the gate's
centre, ``u`` the crossing direction, ``n = rot90(u)``, ``w`` the free width,
``h`` the half depth, ``r_s`` the safety radius, ``step = max_speed dt``. The
mouth a robot of direction ``d`` enters is ``c - d h u``; "back" is ``-d u``
from it and "right" (for the approaching robot) is ``-d n``.

Waiting robots park in files along the approach: slot ``i`` of file ``k`` is
``b + i (2 r_s + gap)`` behind the mouth and ``w / 2 + side + k (2 r_s +
gap)`` to the right of the axis (files ``k = 0, 1, 2``, then the same on the
left), the head (slot 0 of file 0) nearest the staging point; when it leaves,
every waiter moves up one slot along its file. Two conditions keep the file
out of its own head's way (otherwise a circular wait: the head boxed in by
robots parked at, or walking to, slots between it and the staging point):

* **a lane along the wall face.** Robots of a crowded room reach the mouth
  sideways, along the wall face of the door, ``r_s`` off it (the erosion
  margin), some walking to the mouth, some away to far slots. The first row
  is at least ``b = 4 r_s + step`` back: a robot in the lane passes every
  parked robot ``2 r_s + step`` apart, with ``r_s`` to spare for one coming
  the other way (the buffered Voronoi cell of a robot ``2 r_s`` from a
  parked one is a sliver with its own position as a vertex, Zhou et al.
  2017, Eq. 3: it cannot pass). Measured on five probe rooms of 20-40
  robots with one-lane exits: ``3 r_s + step`` still froze one of them
  (11/40), ``4`` finished all five;
* **line of sight from the approach.** A slot is kept only if it is free
  and the straight segment to it from the axis at the first row's depth lies
  in the free space (sampled every ``r_s / 2``): the slot is on the approach
  side, reached without crossing a wall (a file running straight back from a
  door in a closed room would otherwise continue through the room's back
  wall, into free space a queued robot can never reach). A file ends at its
  first slot out of sight.

A side with no such slot has no file (the caller falls back to the mouth).
Everything here is layout: targets only, so safety (Lemma 1) is untouched.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["queue_file", "in_sight", "has_room", "head_follows"]

#: Slots per file and files per side (at most ``2 ROWS COLS`` slots per direction).
ROWS, COLS = 16, 3
#: The first row is at least ``LANE_RS r_s + step`` behind the mouth (module docstring).
LANE_RS = 4.0
#: A mouth's approach has room for a file when its layout holds at least this many slots in sight.
ROOM_SLOTS = ROWS
#: The head of a file follows the robots admitted before it ``LEAD_RS r_s + step`` behind (:func:`head_follows`).
LEAD_RS = 2.0


def head_follows(head, ahead, unit: float, step: float, lead: float = LEAD_RS) -> bool:
    """Whether a file's head may leave for the staging point while robots admitted before it still walk there.

    One robot at a time used to leave the file: the next once the last had *reached* the staging point,
    so the mouth saw one robot per walk from the head slot to the staging point (``~5 r_s`` at
    ``b = 4 r_s + step``), about ``0.9`` robots/s at ``r_s = step = 0.2 m`` against the file's own
    ``v / (2 r_s + step) = 1.7``. Instead the head leaves once it is ``lead r_s + step`` (default: the
    file's pitch, ``2 r_s + step``) further from the staging point than every robot still on its way
    there: all walk at the same speed, so it arrives a pitch behind the last, in line, and the order of
    the file is kept (measured: ``lead = 1`` or ``3`` each slower in one of four probe rooms).

    Parameters
    ----------
    head : float, m
        The head's distance to the staging point.
    ahead : (K,) array-like, m
        Distances of the admitted robots not yet staged to their staging point.
    unit, step : float, m
        ``r_s`` and ``max_speed * dt``.
    lead : float, units of r_s

    Returns
    -------
    bool
    """
    far = np.asarray(ahead, dtype=float).reshape(-1)
    return bool(float(head) >= far.max(initial=-np.inf) + float(lead) * float(unit) + float(step))


def has_room(slots) -> bool:
    """Whether the queue layout ``slots (K, 2)`` of one mouth (:func:`queue_file`) makes a file: at least
    ``ROOM_SLOTS`` (one whole file, ``ROWS (2 r_s + gap)`` long) free slots in sight of the approach.

    A mouth whose approach is a room has that; one whose approach is a corridor about as wide as the
    passage has none (slots ``w / 2 + side`` off the axis lie in its walls), and a mouth beside a short
    stub of open space has a few, too few for a crowd (the extra waiters would share the last slot).
    Such mouths keep the plain file (``PassageRule._plain_queue``): measured on Menge's maze (1 m
    corridors, ``5.3 r_s``, 349 one-lane passages), where the sight layout everywhere arrived 15 of 30
    robots and 347 of its passages have no slot in sight on either side.
    """
    return len(np.asarray(slots).reshape(-1, 2)) >= ROOM_SLOTS


def in_sight(origin, points, free: Callable | None, spacing: float) -> np.ndarray:
    """(K,) bool: the segments from ``origin (2,)`` to ``points (K, 2)`` lie in ``free`` space.

    Sampled every ``spacing`` m or finer (the end points included, the origin not: it may sit in the
    mouth, closer to the door's corners than a parking centre).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if free is None or not len(pts):
        return np.ones(len(pts), dtype=bool)
    o = np.asarray(origin, dtype=float)
    length = float(np.hypot(*(pts - o).T).max(initial=0.0))
    k = max(2, int(np.ceil(length / max(spacing, 1e-12))) + 1)
    t = np.linspace(0.0, 1.0, k)[1:][None, :, None]
    samples = o + t * (pts[:, None, :] - o)  # (K, k - 1, 2)
    ok = np.asarray(free(samples.reshape(-1, 2)), dtype=bool).reshape(len(pts), k - 1)
    return np.asarray(ok.all(axis=1))


def queue_file(
    center,
    u,
    n,
    width: float,
    half_length: float,
    d: int,
    unit: float,
    step: float,
    back: float,
    gap: float,
    side: float,
    stage,
    free: Callable | None = None,
) -> np.ndarray:
    """(K, 2) queue slots of direction ``d``, head first (module docstring), m.

    Parameters
    ----------
    center, u, n : (2,) array-likes
        The gate's centre (m), crossing direction and gate direction (unit vectors).
    width, half_length : float, m
        Free width and half depth of the passage.
    d : {+1, -1}
        Approach direction (robots of direction ``d`` cross along ``d u``).
    unit, step : float, m
        ``r_s`` and ``max_speed * dt``.
    back : float, m
        Requested distance of the first row behind the mouth (raised to ``LANE_RS r_s + step``).
    gap : float, m
        Gap beyond ``2 r_s`` between neighbouring slots.
    side : float, m
        Distance of each row's first slot from the exit strip's edge (``w / 2`` from the axis).
    stage : (2,) array-like, m
        The staging point of direction ``d``: the origin of the sight lines where the axis at the first
        row's depth is not free.
    free : callable, optional
        ``free(points (K, 2)) -> (K,) bool``: where a centre may park.

    Returns
    -------
    (K, 2) array, m; ``K = 0`` when no slot qualifies.
    """
    c = np.asarray(center, dtype=float)
    u_ = np.asarray(u, dtype=float)
    n_ = np.asarray(n, dtype=float)
    pitch = 2 * unit + gap
    back = max(float(back), LANE_RS * unit + step)  # the lane along the wall face (module docstring)
    mouth = c - d * (half_length + back) * u_
    right = -d * n_
    lat = width / 2 + side + pitch * np.arange(COLS)  # (C,) across the axis, m
    rows = np.arange(ROWS)
    # sight from the axis at the first row's depth (the door's corners, closer than a parking centre may
    # be to a wall, are out of the way there), else from the staging point
    origin = mouth if free is None or free(mouth[None])[0] else np.asarray(stage, dtype=float)
    sgn = np.repeat([1.0, -1.0], COLS)  # (F,) right of the approaching robot first, then left
    lat_f = np.tile(lat, 2)  # (F,)
    # (F, ROWS, 2) every file, head first
    pts = mouth - d * pitch * rows[None, :, None] * u_ + (sgn * lat_f)[:, None, None] * right
    if free is None:
        return pts.reshape(-1, 2)
    # a file ends at the first slot it cannot reach (a wall or a pillar between): the free prefix of each
    # file, then the part of it in sight (the sight test, the costly one, only on free prefixes)
    ok = np.asarray(free(pts.reshape(-1, 2)), dtype=bool).reshape(pts.shape[:2])
    n_free = np.where(ok.all(axis=1), ROWS, np.argmin(ok, axis=1))  # (F,)
    out = []
    for f in np.flatnonzero(n_free):  # (the sight samples per file: spacing from its own length)
        seen = in_sight(origin, pts[f, : n_free[f]], free, 0.5 * unit)
        out.append(pts[f, : int(np.argmin(seen)) if not seen.all() else len(seen)])
    return np.concatenate(out) if out else np.zeros((0, 2))
