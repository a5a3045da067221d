"""Exact k-nearest-neighbour queries over robots in a hashed uniform grid, and lists kept across steps.

Notation: ``p_i`` (N, 2) positions, m; a query of robot ``i`` returns its
``k`` nearest other robots closer than a reach ``R`` (strictly), sorted by
``(|p_j - p_i|^2, j)``: squared distance, then index on ties. Every query
here returns exactly that list, with the same floating-point arithmetic
(``dx = p_j - p_i``, ``d^2 = dx^2 + dy^2``), so callers get the same bits
whichever way it was found.

Neighbour lists (Verlet 1967, Phys. Rev. 159, 98): robots move little per
step, so each robot keeps the candidates found at its last search, ``C_i =``
its ``W >= k`` nearest within ``R_b`` at that time, and later queries scan
``C_i`` only while it provably holds the answer. With ``D`` a bound on how far
any robot has moved since robot ``i``'s search (the sum over steps of the
largest displacement of the step), ``r_k`` robot ``i``'s k-th nearest distance
then (``inf`` if it had fewer than ``k`` within ``R_b``) and ``R_C`` the radius
``C_i`` covers (its W-th distance, else ``R_b``): every robot of today's answer
is within ``min(R, r_k + 2 D)`` of ``p_i`` (the ``k`` old nearest moved at most
``2 D`` closer or farther relative to ``i``), hence was within
``min(R, r_k + 2 D) + 2 D`` of it at the search. The list is used while that is
below ``R_C`` (with a relative rounding margin); otherwise robot ``i`` searches
the grid again. The running sum behind ``D`` is rounded up at every step, so the
difference of two of its values bounds the true sum however long the run.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["NeighbourLists", "bucket", "hash_grid", "list_holds", "nearest", "refresh_list", "scan_list"]

#: Spatial hash of grid cells for the neighbour queries below: cell (cx, cy) goes
#: to bucket ``(cx + ROW cy) mod M`` (M a power of two >= 2 N), so the cells of a
#: row of the 3 x 3 block around a robot are adjacent buckets.
ROW = 1021


@njit(cache=True, inline="always")
def bucket(cx, cy, mask):
    return (cx + cy * ROW) & mask


@njit(cache=True)
def hash_grid(p, x0, y0, h, mask):
    """Robots sorted into hashed grid cells of side ``h``.

    Returns ``(cx, cy, start, sid, sx, sy, scx, scy)``: each robot's cell, and
    the robots of bucket ``b`` at ``start[b]:start[b + 1]`` of the sorted
    arrays (index ``sid``, position ``sx, sy``, cell ``scx, scy``; in index
    order within a bucket). Robots of other cells may share a bucket; queries
    compare cells.
    """
    n = p.shape[0]
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    bk = np.empty(n, dtype=np.int64)
    start = np.zeros(mask + 2, dtype=np.int64)
    for i in range(n):
        cx[i] = np.int64(np.floor((p[i, 0] - x0) / h))
        cy[i] = np.int64(np.floor((p[i, 1] - y0) / h))
        bk[i] = bucket(cx[i], cy[i], mask)
        start[bk[i] + 1] += 1
    for b in range(mask + 1):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    sid = np.empty(n, dtype=np.int64)
    sx = np.empty(n)
    sy = np.empty(n)
    scx = np.empty(n, dtype=np.int64)
    scy = np.empty(n, dtype=np.int64)
    for i in range(n):
        s = fill[bk[i]]
        fill[bk[i]] += 1
        sid[s], sx[s], sy[s], scx[s], scy[s] = i, p[i, 0], p[i, 1], cx[i], cy[i]
    return cx, cy, start, sid, sx, sy, scx, scy


@njit(cache=True)
def nearest(i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j):
    """The <= k nearest other robots of robot ``i`` closer than ``reach``, into ``nb_j``; returns their count.

    ``k = len(nb_j)``; robots at equal distance are taken in index order.
    Rings of grid cells around robot ``i``'s cell are searched until the
    ``k``-th distance is inside the block searched (or the block holds the
    whole disc of radius ``reach``, or every cell ``0..gx_max, 0..gy_max``).
    """
    cx, cy, start, sid, sx, sy, scx, scy = grid
    reach2 = reach * reach
    k = nb_j.shape[0]
    found = 0
    xi, yi = p[i, 0], p[i, 1]
    hx, hy = cx[i], cy[i]
    # distance from robot i to the sides of its own cell (rounding margin: the cell index is a floor)
    fx = xi - (x0 + hx * h)
    fy = yi - (y0 + hy * h)
    inner = min(fx, h - fx, fy, h - fy) - 1e-9 * h
    ring = 0
    while True:
        for gx in range(hx - ring, hx + ring + 1):
            edge = gx == hx - ring or gx == hx + ring
            gy = hy - ring
            while gy <= hy + ring:
                b = bucket(gx, gy, mask)
                for s in range(start[b], start[b + 1]):
                    if scx[s] != gx or scy[s] != gy:
                        continue
                    j = sid[s]
                    dx, dy = sx[s] - xi, sy[s] - yi
                    d2 = dx * dx + dy * dy
                    if j == i or not d2 < reach2:
                        continue
                    if found == k and (d2 > nb_d2[k - 1] or (d2 == nb_d2[k - 1] and j > nb_j[k - 1])):
                        continue
                    m = found if found < k else k - 1  # insert (d2, j) into the sorted list
                    while m > 0 and (nb_d2[m - 1] > d2 or (nb_d2[m - 1] == d2 and nb_j[m - 1] > j)):
                        nb_d2[m] = nb_d2[m - 1]
                        nb_j[m] = nb_j[m - 1]
                        m -= 1
                    nb_d2[m] = d2
                    nb_j[m] = j
                    if found < k:
                        found += 1
                gy += 1 if (edge or ring == 0) else 2 * ring
        covered = inner + ring * h  # every robot this close to robot i has been seen
        if covered >= reach:
            return found
        if hx - ring <= 0 and hy - ring <= 0 and hx + ring >= gx_max and hy + ring >= gy_max:
            return found  # the block holds every robot's cell
        if found == k and covered > 0 and nb_d2[k - 1] < covered * covered:
            return found
        ring += 1


#: Relative margin of the list test against rounding (distances and the drift sum are good to ~1e-15).
_LIST_ROUNDING = 1e-9


@njit(cache=True, inline="always")
def _prefix(d2, j, count, reach2, nb_d2, nb_j):
    """The first ``<= k`` entries of the sorted ``d2[:count], j[:count]`` inside the reach into ``nb_d2, nb_j``."""
    k = nb_j.shape[0]
    found = 0
    for c in range(count):
        if found == k or not d2[c] < reach2:
            break
        nb_d2[found] = d2[c]
        nb_j[found] = j[c]
        found += 1
    return found


@njit(cache=True, inline="always")
def list_holds(i, reach, built, r_k, r_cover, drift):
    """Whether robot ``i``'s list provably holds its answer for reach ``reach`` (module docstring)."""
    d = drift - built[i]  # every robot moved at most d since robot i's list was made
    need = min(reach, r_k[i] + 2.0 * d) + 2.0 * d
    return need * (1.0 + _LIST_ROUNDING) < r_cover[i]


@njit(cache=True, inline="always")
def scan_list(i, p, cand, n_cand, reach, big_d2, big_j, nb_d2, nb_j):
    """:func:`nearest` of robot ``i`` from its list (when :func:`list_holds`): the same list, same order.

    Squared distances of the whole list first (independent, so they pipeline),
    then an insertion sort by ``(d2, j)``: the list is in the order of the old
    distances, nearly sorted, so the sort's branches are predictable (measured:
    4x faster than inserting into the k best one candidate at a time). The
    answer is the sorted prefix inside the reach. ``big_d2, big_j`` (W,) scratch.
    """
    xi, yi = p[i, 0], p[i, 1]
    c = n_cand[i]
    for q in range(c):
        j = cand[i, q]
        dx, dy = p[j, 0] - xi, p[j, 1] - yi
        big_d2[q] = dx * dx + dy * dy
        big_j[q] = j
    for q in range(1, c):
        d2, j = big_d2[q], big_j[q]
        r = q
        while r > 0 and (big_d2[r - 1] > d2 or (big_d2[r - 1] == d2 and big_j[r - 1] > j)):
            big_d2[r] = big_d2[r - 1]
            big_j[r] = big_j[r - 1]
            r -= 1
        big_d2[r] = d2
        big_j[r] = j
    return _prefix(big_d2, big_j, c, reach * reach, nb_d2, nb_j)


@njit(cache=True)  # not inlined: rare, and inlining the grid search into the scan loop slows the scan
def refresh_list(
    i, p, grid, x0, y0, h, mask, reach, gx_max, gy_max, nb_d2, nb_j,
    cand, n_cand, built, r_k, r_cover, drift, reach_factor, big_d2, big_j,
):  # fmt: skip
    """:func:`nearest` of robot ``i`` by a grid search that also makes its list anew.

    The search takes the ``W = len(big_j)`` nearest within ``reach_factor * reach``
    (``cand, n_cand, built, r_k, r_cover, drift, reach_factor``: the tuple of
    :meth:`NeighbourLists.arrays`); the answer is their prefix inside ``reach``.
    """
    reach_b = reach_factor * reach  # R_b >= R: the answer is a prefix of the list
    width = big_j.shape[0]
    k = nb_j.shape[0]
    count = nearest(i, p, grid, x0, y0, h, mask, reach_b, gx_max, gy_max, big_d2, big_j)
    for c in range(count):
        cand[i, c] = big_j[c]
    n_cand[i] = count
    r_k[i] = np.sqrt(big_d2[k - 1]) if count >= k else np.inf
    r_cover[i] = np.sqrt(big_d2[width - 1]) if count == width else reach_b
    built[i] = drift
    return _prefix(big_d2, big_j, count, reach * reach, nb_d2, nb_j)


@njit(cache=True)
def _advance_drift(p, prev):
    """Largest ``|p_i - prev_i|`` over all robots (NaN rows of ``prev`` skipped); then ``prev = p``."""
    m = 0.0
    for i in range(p.shape[0]):
        dx = p[i, 0] - prev[i, 0]
        dy = p[i, 1] - prev[i, 1]
        d = np.sqrt(dx * dx + dy * dy)
        if d > m:
            m = d
        prev[i, 0] = p[i, 0]
        prev[i, 1] = p[i, 1]
    return m


class NeighbourLists:
    """Each robot's candidate neighbours, kept from one query round to the next (module docstring).

    Pass one instance to every call of a query round of the same robots (e.g.
    once per simulator step); rows are robot slots: if the robots change
    (added, removed, reordered), the displacement bound grows past every list
    or the lists are reset, so answers stay exact. Where lists do not last
    (a dense crowd: a robot's W-th neighbour is barely farther than its k-th),
    making them costs more than it saves: when more than :attr:`MAX_REFRESHED`
    of the lists were made anew over :attr:`WINDOW` listed rounds, the next
    rounds search the grid only (1, 2, 4, ... up to :attr:`MAX_BACKOFF` rounds),
    then lists are tried again.

    Parameters
    ----------
    width : int
        Candidates kept per robot, ``W`` (>= k; more: lists last longer, scans cost more).
        24 (was 20): on the circles of 1,000 and 10,000 robots the right offset's kernel
        fell 5-10 % (mean over 90 steps; median 25-35 %), its lists cover ``R_b`` instead
        of running out of candidates; on the 100-robot circle and the 10,000-robot random
        crowd (lists mostly backed off) within noise.
    reach_factor : float
        A search for a list reaches ``reach_factor`` times the query's reach, ``R_b``.
    """

    #: Most query rounds without lists after rounds in which they did not last.
    MAX_BACKOFF = 32
    #: Listed rounds judged together (one of them may be every list's renewal, or the first round).
    WINDOW = 3
    #: Largest mean fraction of lists made anew over the window at which the lists still pay
    #: (measured on the 10,000-robot circle: a renewal costs about 2.2 grid searches, a scan 0.25).
    MAX_REFRESHED = 0.35

    def __init__(self, width: int = 24, reach_factor: float = 1.5):
        if int(width) < 1:
            raise ValueError(f"width: expected a count >= 1, got {width}")
        if not float(reach_factor) >= 1.0:
            raise ValueError(f"reach_factor: expected a number >= 1, got {reach_factor}")
        self.width = int(width)
        self.reach_factor = float(reach_factor)
        self._cand = np.zeros((0, 0), dtype=np.int64)
        self._cap = self._cand  # buffers of the lists (rows :n in use), kept across resets
        self._n = -1
        self._k = -1
        self._drift = 0.0  # running sum of the largest move of each round since the lists were made, m
        self._skip = 0  # rounds left without lists
        self._backoff = 1
        self._recent: list[float] = []  # fraction of lists made anew in each listed round since a (re)start
        self.last_refreshed = (0, 0)
        self.rounds_listed = 0  # query rounds that used the lists (diagnostics)

    def arrays(self, p: np.ndarray, k: int, without: tuple) -> tuple:
        """``(cand, n_cand, built, r_k, r_cover, drift, reach_factor)`` of :func:`refresh_list`.

        For positions ``p`` (N, 2), m, and queries of ``k``; ``without`` (the
        same tuple with an empty ``cand``) in rounds that search the grid only.
        Advances the displacement bound by the largest move since the last
        call, every call; a round with a non-finite position searches the grid
        and resets the lists (a row's jump through NaN would escape the bound).
        """
        n = p.shape[0]
        if not np.isfinite(p).all():  # a jump through NaN escapes the displacement bound: start over
            self._n = -1
            self._listed = False
            return without
        width = max(self.width, k)
        changed = n != self._n or k != self._k or width != self._cand.shape[1]
        if self._skip > 0:  # a round without lists: no lists are made or kept for it
            self._skip -= 1
            self._listed = False
            if changed:
                self._n = -1  # the robots changed: the next listed round starts anew
            else:  # the displacement bound still follows every move
                self._drift = float(np.nextafter(self._drift + _advance_drift(p, self._prev), np.inf))
            return without
        if changed:
            self._reset(n, k, width)
        # rounded up: the difference of two of these sums bounds the true displacement sum between them
        self._drift = float(np.nextafter(self._drift + _advance_drift(p, self._prev), np.inf))
        self._listed = True
        self.rounds_listed += 1
        return self._cand, self._n_cand, self._built, self._r_k, self._r_cover, self._drift, self.reach_factor

    def _reset(self, n: int, k: int, width: int) -> None:
        """Fresh lists for ``n`` robots and queries of ``k``: every row's first query searches the grid.

        The buffers of a larger round of the same width are kept (rows ``:n``,
        C-contiguous views): a crowd whose robots arrive changes ``n`` at almost
        every step, and making the buffers anew cost as much as the queries.
        """
        self._n, self._k = n, k
        if width != self._cap.shape[1] or n > self._cap.shape[0]:
            self._cap = np.empty((n, width), dtype=np.int64)
            self._cap_n = np.empty(n, dtype=np.int64)
            self._cap_prev = np.empty((n, 2))
            self._cap_rows = np.empty((3, n))
        self._cand = self._cap[:n]  # only the first n_cand[i] entries of a row are read
        self._n_cand = self._cap_n[:n]
        self._n_cand.fill(0)
        self._prev = self._cap_prev[:n]
        self._prev.fill(np.nan)
        rows = self._cap_rows[:, :n]
        self._built, self._r_k, self._r_cover = rows[0], rows[1], rows[2]
        self._built.fill(-np.inf)  # no list yet: every list test fails until the row's grid search
        self._r_k.fill(0.0)
        self._r_cover.fill(0.0)
        self._drift = 0.0

    def record(self, queries: int, refreshed: int) -> None:
        """After a round: ``refreshed`` of its ``queries`` lists were made anew (sets the back-off)."""
        if not self._listed:
            return
        self.last_refreshed = (queries, refreshed)
        self._recent = self._recent[1 - self.WINDOW :] + [refreshed / max(queries, 1)]
        if len(self._recent) < self.WINDOW:
            return  # since the first round or a retry: judge the lists on a full window
        if sum(self._recent) > self.MAX_REFRESHED * self.WINDOW:  # the lists did not last: grid only for a while
            self._skip = self._backoff
            self._backoff = min(2 * self._backoff, self.MAX_BACKOFF)
            self._recent = []
        else:
            self._backoff = 1
