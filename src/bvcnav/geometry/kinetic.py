"""Kinetic Delaunay neighbours: repair last step's triangulation instead of rebuilding it.

Robots move a fraction of their spacing per step, so the Delaunay
triangulation changes little between steps (about 16 of 29,000 edges per step
on the 10,000-robot circle, 1,700 on a dense random crowd). :class:`KineticDelaunay`
keeps the triangulation (triangles and their neighbours) of the robots plus
four far *sentinel* points, and each step

1. moves the vertices to the new positions and classifies every triangle in
   one pass (multi-threaded for large N): inverted, and which of its edges are
   not locally Delaunay;
2. untangles inverted triangles (a vertex crossed an edge) by flipping an edge
   when both new triangles are positively oriented;
3. restores the Delaunay property with Lawson edge flips from the flagged
   edges until every edge is locally Delaunay;
4. returns the robot-robot edges as a CSR adjacency.

Every sign is exact (:mod:`bvcnav.geometry.predicates`: Shewchuk's filters
with an exact expansion fallback), so near-co-circular robots (a perfect
circle) and tests against the far sentinels are decided, not guessed, and a
repaired triangulation is a Delaunay triangulation of the new positions.

If a triangle stays inverted after splitting the motion into halves (several
edge crossings at once), robots left the region the sentinels cover, or a flip
budget ran out, the step falls back to a full rebuild with Shewchuk's Triangle;
after a failure repairs are skipped for 1, 3, 7, ... 32 steps (the caller then
uses the ordinary static triangulation), so a scene that keeps failing costs
about what a fresh triangulation every step costs. So the result is always a
Delaunay graph, exactly as :func:`bvcnav.geometry.voronoi_neighbours`.

Why the sentinels do not change the cells: they sit at ``4.2 rho`` from the
centre ``c`` of a disc ``X = D(c, rho)`` that holds every robot and the
clipping region grown by ``r_s``. Every point of ``X`` is then closer to some
robot than to any sentinel, so inside ``X`` the Voronoi diagram of robots plus
sentinels equals that of the robots alone. ``X`` is convex, so a robot's cell
restricted to ``X`` is bounded by robot-robot Delaunay edges only, and the
buffered cells, which lie in ``X``, are unchanged.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..threads import n_chunks
from ..validation import as_points, as_vector, check_nonnegative
from .predicates import incircle, orient2d

__all__ = ["KineticDelaunay"]

#: Vertices are relabelled in Z-order when that makes the mean label gap of Delaunay
#: neighbours this many times smaller than the caller's labels do.
SORT_GAIN = 4.0
#: :func:`_reflag_near` walks the fans of the moved vertices while there are fewer
#: than one per this many triangles, else it passes over every triangle.
_WALK_FRACTION = 64


@njit(cache=True, inline="always")
def _orient(pts, a, b, c):
    """Exact sign of orient2d(a, b, c): > 0 when a, b, c turn left."""
    return orient2d(pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1])


@njit(cache=True, inline="always")
def _incircle(pts, a, b, c, d):
    """Exact sign of incircle: > 0 when d lies strictly inside the circle through CCW a, b, c."""
    return incircle(pts[a, 0], pts[a, 1], pts[b, 0], pts[b, 1], pts[c, 0], pts[c, 1], pts[d, 0], pts[d, 1])


@njit(cache=True, inline="always")
def _save(journal, top, tri, nbr, t):
    """Append triangle t's vertices and links to the undo journal."""
    journal[top, 0] = t
    for q in range(3):
        journal[top, 1 + q] = tri[t, q]
        journal[top, 4 + q] = nbr[t, q]
    return top + 1


@njit(cache=True)
def _rollback(tri, nbr, journal, start, top):
    """Undo the changes journaled in rows ``start..top-1``, newest first: back to the state at row ``start``."""
    for r in range(top - 1, start - 1, -1):
        t = journal[r, 0]
        for q in range(3):
            tri[t, q] = journal[r, 1 + q]
            nbr[t, q] = journal[r, 4 + q]


@njit(cache=True)
def _flip(tri, nbr, t, k, t2, k2, journal, top):
    """Flip the edge opposite vertex k of t (shared with t2, opposite its vertex k2).

    With t = (a, b, c) and d the far vertex of t2, edge bc becomes ad:
    t = (a, b, d), t2 = (a, d, c); neighbour links are kept consistent. The
    four triangles it writes are journaled first; returns the new journal top.
    """
    a = tri[t, k]
    b = tri[t, (k + 1) % 3]
    c = tri[t, (k + 2) % 3]
    d = tri[t2, k2]
    n_ab = nbr[t, (k + 2) % 3]
    n_ca = nbr[t, (k + 1) % 3]
    n_bd = nbr[t2, (k2 + 1) % 3]
    n_dc = nbr[t2, (k2 + 2) % 3]
    top = _save(journal, top, tri, nbr, t)
    top = _save(journal, top, tri, nbr, t2)
    if n_bd >= 0:
        top = _save(journal, top, tri, nbr, n_bd)
    if n_ca >= 0:
        top = _save(journal, top, tri, nbr, n_ca)
    tri[t, 0] = a
    tri[t, 1] = b
    tri[t, 2] = d
    nbr[t, 0] = n_bd
    nbr[t, 1] = t2
    nbr[t, 2] = n_ab
    tri[t2, 0] = a
    tri[t2, 1] = d
    tri[t2, 2] = c
    nbr[t2, 0] = n_dc
    nbr[t2, 1] = n_ca
    nbr[t2, 2] = t
    if n_bd >= 0:
        for q in range(3):
            if nbr[n_bd, q] == t2:
                nbr[n_bd, q] = t
    if n_ca >= 0:
        for q in range(3):
            if nbr[n_ca, q] == t:
                nbr[n_ca, q] = t2
    return top


@njit(cache=True, inline="always")
def _opposite(nbr, t, k):
    """(t2, k2): the triangle across edge k of t and the index of t in it (-1 if none)."""
    t2 = nbr[t, k]
    if t2 < 0:
        return -1, -1
    for k2 in range(3):
        if nbr[t2, k2] == t:
            return t2, k2
    return -1, -1


@njit(cache=True)
def _flag_triangles(pts, tri, nbr, flags, lo, hi):
    """Classify triangles ``lo..hi-1`` into ``flags``.

    Bit 0: the triangle is not positively oriented (its edges are not tested);
    bit 1 + k: its edge k, shared with a higher-numbered triangle, is not
    locally Delaunay.
    """
    for t in range(lo, hi):
        if _orient(pts, tri[t, 0], tri[t, 1], tri[t, 2]) <= 0.0:
            flags[t] = 1
            continue
        f = 0
        for k in range(3):
            if nbr[t, k] > t:
                t2, k2 = _opposite(nbr, t, k)
                if _incircle(pts, tri[t, k], tri[t, (k + 1) % 3], tri[t, (k + 2) % 3], tri[t2, k2]) > 0.0:
                    f |= 2 << k
        flags[t] = f


@njit(cache=True)
def _flags_kernel(pts, tri, nbr):
    """:func:`_flag_triangles` of every triangle, one thread."""
    flags = np.zeros(tri.shape[0], dtype=np.uint8)
    _flag_triangles(pts, tri, nbr, flags, 0, tri.shape[0])
    return flags


@njit(cache=True, parallel=True)
def _flags_kernel_threaded(pts, tri, nbr, chunks):
    """:func:`_flags_kernel` over ``chunks`` blocks of triangles, one per thread."""
    nt = tri.shape[0]
    flags = np.zeros(nt, dtype=np.uint8)
    for c in prange(chunks):
        _flag_triangles(pts, tri, nbr, flags, c * nt // chunks, (c + 1) * nt // chunks)
    return flags


@njit(cache=True)
def _inverted(pts, tri):
    """(T,) bool: triangles that are not positively oriented."""
    out = np.zeros(tri.shape[0], dtype=np.bool_)
    for t in range(tri.shape[0]):
        out[t] = _orient(pts, tri[t, 0], tri[t, 1], tri[t, 2]) <= 0.0
    return out


@njit(cache=True)
def _hold_inverted(old, new, sentinels, tri, inverted):
    """Hold vertices at ``old`` until no triangle is inverted; returns ``(pts, held, ok)``.

    Round ``r`` holds every robot vertex of the triangles inverted under the
    holds so far, starting from ``inverted`` (the triangles inverted at
    ``new``), until a round finds none (``ok``) or holds nothing new (not
    ``ok``: a rebuild is needed). Only triangles around a vertex held in the
    last round can change orientation (a triangle inverted in a round has
    a vertex held in the next, and one with all vertices held is last step's
    positive triangle), so each round re-tests just those: the rounds of a
    whole-array pass, at the cost of the triangles they touch.
    ``pts`` (robots then sentinels) has held robots at ``old``, the others at ``new``.
    """
    n = new.shape[0]
    npts = n + sentinels.shape[0]
    nt = tri.shape[0]
    pts = np.empty((npts, 2))
    pts[:n] = new
    pts[n:] = sentinels
    held = np.zeros(npts, dtype=np.bool_)
    # triangles around each vertex (CSR)
    ptr = np.zeros(npts + 1, dtype=np.int64)
    for t in range(nt):
        for k in range(3):
            ptr[tri[t, k] + 1] += 1
    for v in range(npts):
        ptr[v + 1] += ptr[v]
    fill = ptr[:-1].copy()
    around = np.empty(3 * nt, dtype=np.int64)
    for t in range(nt):
        for k in range(3):
            v = tri[t, k]
            around[fill[v]] = t
            fill[v] += 1
    cur = np.flatnonzero(inverted)
    newly = np.empty(npts, dtype=np.int64)
    seen = np.full(nt, -1, dtype=np.int64)  # round in which a triangle was last re-tested
    rnd = 0
    while cur.shape[0] > 0:
        m = 0
        for q in range(cur.shape[0]):
            for k in range(3):
                v = tri[cur[q], k]
                if v < n and not held[v]:  # sentinels do not move
                    held[v] = True
                    newly[m] = v
                    m += 1
        if m == 0:  # cannot happen if old matches tri: give up, rebuild
            return pts, held, False
        for q in range(m):
            v = newly[q]
            pts[v, 0], pts[v, 1] = old[v, 0], old[v, 1]
        nxt = np.empty(ptr[npts], dtype=np.int64)
        c = 0
        for q in range(m):
            v = newly[q]
            for e in range(ptr[v], ptr[v + 1]):
                t = around[e]
                if seen[t] != rnd:
                    seen[t] = rnd
                    if _orient(pts, tri[t, 0], tri[t, 1], tri[t, 2]) <= 0.0:
                        nxt[c] = t
                        c += 1
        cur = nxt[:c]
        rnd += 1
    return pts, held, True


@njit(cache=True)
def _vertex_triangles(tri, npts):
    """(npts,) one triangle incident to each vertex (-1: none), for the fan walks of :func:`_reflag_near`."""
    vt = np.full(npts, -1, dtype=np.int64)
    for t in range(tri.shape[0]):
        for k in range(3):
            vt[tri[t, k]] = t
    return vt


@njit(cache=True)
def _retarget(tri, vt, journal, lo, hi):
    """Keep ``vt`` valid after the flips (or their undoing) journaled in rows ``lo..hi-1``.

    Only journaled triangles changed, and they tile the same region before and
    after, so every vertex whose incident triangle changed is a corner of one of
    them now: pointing each current corner at its triangle fixes every stale entry.
    """
    for r in range(lo, hi):
        t = journal[r, 0]
        for k in range(3):
            vt[tri[t, k]] = t


@njit(cache=True)
def _reflag_near(pts, tri, nbr, vt, moved, flags, mark):
    """Re-classify (:func:`_flag_triangles`) the triangles that touch a vertex of ``moved`` and
    their neighbours (whose edge tests see the moved vertex); others keep ``flags``.

    ``moved`` lists robot vertices (interior: the sentinels surround them, so each
    fan of triangles is closed); ``vt`` holds one triangle of each vertex; ``mark``
    is (T,) scratch, all False, and is left so. Few moved vertices: walks their
    fans; many (a walk's random reads then cost more than a pass): one pass over
    every triangle. Returns the re-classified triangles, ascending (the order a
    pass over all triangles visits them in).
    """
    nt = tri.shape[0]
    if moved.shape[0] * _WALK_FRACTION >= nt:
        is_moved = np.zeros(pts.shape[0], dtype=np.bool_)
        for q in range(moved.shape[0]):
            is_moved[moved[q]] = True
        for t in range(nt):
            mark[t] = is_moved[tri[t, 0]] or is_moved[tri[t, 1]] or is_moved[tri[t, 2]]
        near = np.empty(nt, dtype=np.int64)
        m = 0
        for t in range(nt):
            hit = mark[t]
            for k in range(3):
                if nbr[t, k] >= 0 and mark[nbr[t, k]]:
                    hit = True
            if hit:
                near[m] = t
                m += 1
        for t in range(nt):
            mark[t] = False
        near = near[:m]
        for q in range(m):
            _flag_triangles(pts, tri, nbr, flags, near[q], near[q] + 1)
        return near
    touch = np.empty(16 * moved.shape[0] + 16, dtype=np.int64)
    c = 0
    for q in range(moved.shape[0]):
        v = moved[q]
        t0 = vt[v]
        t = t0
        while True:  # around v: cross the edge (v, next corner after v)
            k = 0
            while tri[t, k] != v:
                k += 1
            if not mark[t]:
                mark[t] = True
                if c == touch.shape[0]:
                    touch = np.concatenate((touch, np.empty(c, dtype=np.int64)))
                touch[c] = t
                c += 1
            t = nbr[t, (k + 2) % 3]
            if t == t0:
                break
            if t < 0:  # an open fan (a hull vertex; robots are interior): the other way round from t0
                t = t0
                while True:
                    k = 0
                    while tri[t, k] != v:
                        k += 1
                    t = nbr[t, (k + 1) % 3]
                    if t < 0:
                        break
                    if not mark[t]:
                        mark[t] = True
                        if c == touch.shape[0]:
                            touch = np.concatenate((touch, np.empty(c, dtype=np.int64)))
                        touch[c] = t
                        c += 1
                break
    near = np.empty(4 * c, dtype=np.int64)
    m = 0
    for q in range(c):
        near[m] = touch[q]
        m += 1
    for q in range(c):
        for k in range(3):
            t2 = nbr[touch[q], k]
            if t2 >= 0 and not mark[t2]:
                mark[t2] = True
                near[m] = t2
                m += 1
    if 16 * m > tri.shape[0]:  # many (a robot of high degree held): collect in order by a pass
        c = 0
        for t in range(tri.shape[0]):
            if mark[t]:
                near[c] = t
                c += 1
        near = near[:m]
    else:
        near = np.sort(near[:m])
    for q in range(m):
        mark[near[q]] = False
        _flag_triangles(pts, tri, nbr, flags, near[q], near[q] + 1)
    return near


@njit(cache=True)
def _push_triangle(stack, top, t):
    for k in range(3):
        stack[top, 0] = t
        stack[top, 1] = k
        top += 1
    return top


@njit(cache=True)
def _repair(pts, tri, nbr, flags, max_flips):
    """Untangle, then Lawson flips, in place, starting from :func:`_flag_triangles`.

    Returns 0 on success, > 0 if a rebuild or a smaller move is needed (1 a
    triangle stays inverted, 3 flip budget, 5 inconsistent links); on failure
    every flip is undone (journal), so ``tri, nbr`` are as before the call. All signs are
    exact (:mod:`bvcnav.geometry.predicates`), so success means every triangle
    is positively oriented and every edge locally Delaunay: the triangulation is
    Delaunay.
    """
    listed = np.flatnonzero(flags)
    journal = np.empty((4 * max_flips + 8, 7), dtype=np.int64)
    code, _ = _repair_listed(pts, tri, nbr, listed, flags[listed], max_flips, journal, 0)
    return code


@njit(cache=True)
def _repair_listed(pts, tri, nbr, listed, lflags, max_flips, journal, jtop):
    """:func:`_repair` from the flags ``lflags`` of triangles ``listed`` (ascending; every other
    triangle unflagged), journaling its flips from row ``jtop`` of ``journal`` (room for
    ``4 max_flips + 8`` more rows). Returns ``(code, new journal top)``; on failure the flips
    are undone and the top is ``jtop`` again. The same flips in the same order as :func:`_repair`
    with the flags of every triangle, at the cost of the listed ones.
    """
    start = jtop
    bad = listed[(lflags & 1) != 0]
    stack = np.empty((3 * listed.shape[0] + 6 * max_flips + 6, 2), dtype=np.int64)
    top = 0
    flips = 0
    # 1. untangle: flip an edge of an inverted triangle when both new triangles are positive
    remaining = bad.shape[0]
    while remaining > 0:
        progress = False
        remaining = 0
        for q in range(bad.shape[0]):
            t = bad[q]
            if t < 0:
                continue
            if _orient(pts, tri[t, 0], tri[t, 1], tri[t, 2]) > 0.0:
                bad[q] = -1  # fixed by a neighbour's flip
                continue
            fixed = False
            for k in range(3):
                t2, k2 = _opposite(nbr, t, k)
                if t2 < 0:
                    continue
                a = tri[t, k]
                b = tri[t, (k + 1) % 3]
                c = tri[t, (k + 2) % 3]
                d = tri[t2, k2]
                # a flip would leave b or c in only two triangles (degree 3 now):
                # twin triangles, inconsistent links; try another edge
                if nbr[t, (k + 2) % 3] == nbr[t2, (k2 + 1) % 3] or nbr[t, (k + 1) % 3] == nbr[t2, (k2 + 2) % 3]:
                    continue
                if _orient(pts, a, b, d) > 0.0 and _orient(pts, a, d, c) > 0.0:
                    jtop = _flip(tri, nbr, t, k, t2, k2, journal, jtop)
                    flips += 1
                    if flips > max_flips:
                        _rollback(tri, nbr, journal, start, jtop)
                        return 3, start
                    top = _push_triangle(stack, top, t)
                    top = _push_triangle(stack, top, t2)
                    progress = True
                    fixed = True
                    break
            if fixed:
                # t is now positive; t2 too, but t2 may have been in the bad list:
                # the orientation re-check at the top of the loop handles that
                bad[q] = -1
            else:
                remaining += 1
        if not progress and remaining > 0:
            _rollback(tri, nbr, journal, start, jtop)
            return 1, start  # a triangle stays inverted
    # 2. Lawson flips from every edge that is not locally Delaunay
    for q in range(listed.shape[0]):
        t = listed[q]
        f = lflags[q]
        if f & 14:
            for k in range(3):
                if f & (2 << k):
                    stack[top, 0] = t
                    stack[top, 1] = k
                    top += 1
    while top > 0:
        top -= 1
        t = stack[top, 0]
        k = stack[top, 1]
        t2, k2 = _opposite(nbr, t, k)
        if t2 < 0:
            if nbr[t, k] >= 0:  # inconsistent links (cannot happen): rebuild
                _rollback(tri, nbr, journal, start, jtop)
                return 5, start
            continue
        if _incircle(pts, tri[t, k], tri[t, (k + 1) % 3], tri[t, (k + 2) % 3], tri[t2, k2]) <= 0.0:
            continue
        flips += 1
        if flips > max_flips:
            _rollback(tri, nbr, journal, start, jtop)
            return 3, start
        # t and t2 are positive and d is inside the circle of t: the quad is
        # strictly convex, so both new triangles are positive
        jtop = _flip(tri, nbr, t, k, t2, k2, journal, jtop)
        # The four outer edges of the quad may now be non-Delaunay.
        stack[top, 0] = t
        stack[top, 1] = 0
        stack[top + 1, 0] = t
        stack[top + 1, 1] = 2
        stack[top + 2, 0] = t2
        stack[top + 2, 1] = 0
        stack[top + 3, 0] = t2
        stack[top + 3, 1] = 1
        top += 4
    return 0, jtop


@njit(cache=True)
def _bounding_box(points):
    """(lo, hi) corners of the points' bounding box (numpy's axis-0 min/max is slow)."""
    lo = points[0].copy()
    hi = points[0].copy()
    for i in range(1, points.shape[0]):
        for a in range(2):
            v = points[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


@njit(cache=True)
def _covered_kernel(points, region_lo, region_hi, margin, centre, rho):
    """(lo, hi, covered): the box of the points and the region grown by ``margin``.

    ``covered``: all four corners of the box lie within ``rho`` of ``centre``.

    Same arithmetic as ``np.minimum`` / ``np.maximum`` (NaN-free inputs) and ``np.linalg.norm`` of 2-vectors.
    """
    plo, phi = _bounding_box(points)
    lo = np.empty(2)
    hi = np.empty(2)
    for a in range(2):
        lo[a] = min(plo[a], region_lo[a]) - margin
        hi[a] = max(phi[a], region_hi[a]) + margin
    ok = True
    for cx, cy in ((lo[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]), (hi[0], lo[1])):
        dx = cx - centre[0]
        dy = cy - centre[1]
        if not np.sqrt(dx * dx + dy * dy) <= rho:
            ok = False
    return lo, hi, ok


@njit(cache=True)
def _robot_csr(n, tri, order, identity):
    """Symmetric CSR of robot-robot edges (vertices >= n are sentinels), in the caller's labels.

    Vertex ``v < n`` of ``tri`` is the caller's robot ``order[v]`` (``v`` if ``identity``). The sentinels
    surround every robot, so each robot-robot edge is interior and appears once
    in each direction (a -> b in one triangle, b -> a in the other): every
    directed half-edge adds its head to its tail's list, in triangle order.
    """
    deg = np.zeros(n, dtype=np.int64)
    nt = tri.shape[0]
    for t in range(nt):
        for k in range(3):
            a = tri[t, k]
            if a < n and tri[t, (k + 1) % 3] < n:
                deg[a if identity else order[a]] += 1
    ptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        ptr[i + 1] = ptr[i] + deg[i]
    idx = np.empty(ptr[n], dtype=np.int64)
    fill = ptr[:-1].copy()
    for t in range(nt):
        for k in range(3):
            a = tri[t, k]
            b = tri[t, (k + 1) % 3]
            if a < n and b < n:
                if not identity:
                    a = order[a]
                    b = order[b]
                idx[fill[a]] = b
                fill[a] += 1
    return ptr, idx


@njit(cache=True)
def _morton_codes(points):
    """(N,) Z-order (Morton) codes of the points on a 2^16 x 2^16 grid over their bounding box."""
    n = points.shape[0]
    x0, y0, x1, y1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        x0, x1 = min(x0, points[i, 0]), max(x1, points[i, 0])
        y0, y1 = min(y0, points[i, 1]), max(y1, points[i, 1])
    sx = 65535.0 / (x1 - x0) if x1 > x0 else 0.0
    sy = 65535.0 / (y1 - y0) if y1 > y0 else 0.0
    codes = np.empty(n, dtype=np.uint64)
    for i in range(n):
        code = np.uint64(0)
        qx = np.uint64(min(max((points[i, 0] - x0) * sx, 0.0), 65535.0))
        qy = np.uint64(min(max((points[i, 1] - y0) * sy, 0.0), 65535.0))
        for b in range(16):
            bit = np.uint64(1) << np.uint64(b)
            code |= ((qx & bit) << np.uint64(b)) | ((qy & bit) << np.uint64(b + 1))
        codes[i] = code
    return codes


@njit(cache=True)
def _label_gap(tri, rank, n):
    """Mean ``|rank[a] - rank[b]|`` over the robot-robot edges of ``tri``: how far apart in memory neighbours are."""
    total = 0.0
    count = 0
    for t in range(tri.shape[0]):
        for k in range(3):
            a = tri[t, k]
            b = tri[t, (k + 1) % 3]
            if a < n and b < n:
                total += abs(rank[a] - rank[b])
                count += 1
    return total / max(count, 1)


@njit(cache=True)
def _relabel(tri, rank):
    """``rank[tri]`` (every vertex label mapped), as a new array."""
    out = np.empty_like(tri)
    for t in range(tri.shape[0]):
        for k in range(3):
            out[t, k] = rank[tri[t, k]]
    return out


class KineticDelaunay:
    """Delaunay neighbours of moving robots, repaired step to step.

    Parameters
    ----------
    max_flip_fraction : float
        Rebuild instead of flipping when more than this fraction of N edges
        would flip in one step.
    max_halvings : int
        Levels of motion splitting tried before a rebuild.

    Attributes
    ----------
    rebuilds, repairs, static_steps : int
        Steps that rebuilt the triangulation / were repaired by flips / were
        left to the caller's static path while repairs were backed off.
    """

    #: Repaired steps between two re-sorts of the internal vertex order (robots drift apart).
    RESORT_EVERY = 256

    def __init__(self, max_flip_fraction: float = 0.5, max_halvings: int = 4):
        self.max_flip_fraction = max_flip_fraction
        self.max_halvings = max_halvings
        self._itri = None
        self._skip = 0
        self._backoff = 0
        self.rebuilds = 0
        self.repairs = 0
        self.static_steps = 0

    def _covered(self, points, region_lo, region_hi, margin):
        lo, hi, ok = _covered_kernel(points, region_lo, region_hi, margin, self._centre, self._rho)
        return bool(ok), lo, hi

    def _rebuild(self, points, lo, hi):
        import triangle  # the fast extra; KineticDelaunay is only used when it is installed

        self._centre = 0.5 * (lo + hi)
        # 2x slack so that a few steps of motion do not force a rebuild
        self._rho = float(np.linalg.norm(hi - lo)) + 1.0
        far = 3.0 * self._rho  # sentinels at 4.2 rho > 3 rho from the centre (see module docstring)
        sentinels = self._centre + far * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        pts = np.vstack([points, sentinels])
        out = triangle.triangulate({"vertices": pts}, "Qn")
        tri = np.ascontiguousarray(out["triangles"], dtype=np.int64)
        used = np.zeros(len(pts), dtype=bool)
        used[tri.ravel()] = True
        if not used.all():  # a duplicate robot Triangle ignored: not for this class
            self._itri = None
            return None
        self._nbr = np.ascontiguousarray(out["neighbors"], dtype=np.int64)
        self._sentinels = sentinels
        self._order = np.arange(len(points) + 4)
        self._itri = tri
        self._sort(points)
        self.rebuilds += 1
        return _robot_csr(len(points), self._itri, self._order, self._identity)

    def _sort(self, points):
        """Relabel the vertices internally in Z-order of ``points`` (the caller's order) when
        that puts Delaunay neighbours much nearer in memory than the caller's labels do.

        Spatially near robots then get near labels, so the passes over the
        triangles read nearby memory (about 2x faster classification at 100,000
        robots in random order; robots given in ring or grid order keep theirs).
        Labels do not change any sign, flip or output: every predicate sees the
        same coordinates in the same argument order, and the neighbour lists are
        returned in the caller's labels, in the same triangle order.
        ``self._order[v]`` is the caller's label of internal vertex ``v``
        (sentinels keep theirs); ``self._points`` the positions in internal order.
        """
        n = len(points)
        ext = self._order[self._itri]  # the triangles in the caller's labels
        order = np.concatenate((np.argsort(_morton_codes(points), kind="stable"), np.arange(n, n + 4)))
        rank = np.empty(n + 4, dtype=np.int64)
        rank[order] = np.arange(n + 4)
        if _label_gap(ext, rank, n) * SORT_GAIN < _label_gap(ext, np.arange(n + 4), n):
            self._itri = _relabel(ext, rank)
            self._order = order
            self._identity = False
            self._points = points[order[:n]]  # a copy: the caller may move its array in place
        else:
            self._itri = ext
            self._order = np.arange(n + 4)
            self._identity = True
            self._points = points.copy()
        self._since_sort = 0

    @property
    def _tri(self):
        """The triangles in the caller's vertex labels (a copy; None before the first build)."""
        return None if self._itri is None else self._order[self._itri]

    def neighbours(self, points, region_lo, region_hi, margin):
        """CSR Delaunay neighbours of ``points`` (robot-robot edges only).

        Parameters
        ----------
        points : (N, 2) array_like, m
            N >= 1; any real dtype and memory layout; never modified.
        region_lo, region_hi : (2,) array_like, m
            Corners of the box the cells will be clipped to.
        margin : float, m
            Safety radius, >= 0 (the box is grown by it for the coverage test).

        Returns
        -------
        (ptr, idx), or None: the caller then uses the static path
        (:func:`bvcnav.geometry.voronoi_neighbours`), while repairs are backed
        off after failures or for inputs a rebuild cannot handle (duplicates).
        """
        p = as_points(points, "points", min_rows=1)
        region_lo = as_vector(region_lo, "region_lo")
        region_hi = as_vector(region_hi, "region_hi")
        margin = check_nonnegative(margin, "margin")
        if self._itri is None or len(p) + 4 != self._npts:
            self._npts = len(p) + 4
            plo, phi = _bounding_box(p)
            lo = np.minimum(plo, region_lo) - margin
            hi = np.maximum(phi, region_hi) + margin
            return self._rebuild(p, lo, hi)
        covered, lo, hi = self._covered(p, region_lo, region_hi, margin)
        if not covered:
            return self._rebuild(p, lo, hi)
        if self._skip > 0:  # repairs failed recently: let the caller triangulate afresh
            self._skip -= 1
            if self._skip == 0:
                return self._rebuild(p, lo, hi)  # a base for repairs from the next step on
            self.static_steps += 1
            return None
        budget = max(16, int(self.max_flip_fraction * len(p)))
        q = p.copy() if self._identity else p[self._order[: len(p)]]  # internal order (a copy)
        if not self._advance(self._points, q, self._itri, self._nbr, budget, self.max_halvings):
            # back off: skip 1, 2, 4, ... 32 steps of repair attempts after failures
            self._backoff = min(2 * self._backoff + 1, 32)
            self._skip = self._backoff
            return self._rebuild(p, lo, hi)
        self._backoff = 0
        self._points = q
        self.repairs += 1
        self._since_sort += 1
        if self._since_sort >= self.RESORT_EVERY:
            self._sort(p)
        return _robot_csr(len(p), self._itri, self._order, self._identity)

    def _advance(self, old, new, tri, nbr, budget, halvings):
        """Repair ``tri, nbr`` in place for positions ``new``; False if that failed
        (they are then unchanged: :func:`_repair` undoes its flips).

        A vertex that crosses several edges in one step cannot be untangled by
        single flips. Then the vertices of the inverted triangles are *held*
        at their old positions while everything else is repaired, and brought
        to their new positions in halved moves (at most ``halvings`` levels),
        re-testing only the triangles around them (walking their fans), so that
        crossings come one at a time and no further pass over all triangles is
        needed. Every flip after the hold is journaled, so a failure is undone
        without copies of the triangulation.
        """
        n = len(new)
        pts = np.vstack([new, self._sentinels])
        chunks = n_chunks(n)
        flags = _flags_kernel(pts, tri, nbr) if chunks == 1 else _flags_kernel_threaded(pts, tri, nbr, chunks)
        code = _repair(pts, tri, nbr, flags, budget)
        if code == 0:
            return True
        if halvings == 0 or code != 1:  # only tangles get better with smaller moves
            return False
        # Hold every vertex of an inverted triangle, until holding creates no new
        # inverted triangle (holding all of them gives last step's valid state).
        pts, held, ok = _hold_inverted(old, new, self._sentinels, tri, (flags & 1).astype(np.bool_))
        if not ok:
            return False
        start = pts[:n].copy()
        held_list = np.flatnonzero(held)
        vt = _vertex_triangles(tri, len(pts))
        mark = np.zeros(len(tri), dtype=np.bool_)
        _reflag_near(pts, tri, nbr, vt, held_list, flags, mark)
        self._journal_room(0, budget)
        code, top = _repair_listed(pts, tri, nbr, np.flatnonzero(flags), flags[flags != 0], budget, self._journal, 0)
        if code != 0:
            return False
        _retarget(tri, vt, self._journal, 0, top)
        ok, top = self._bring_in(start, new, held, held_list, tri, nbr, vt, mark, budget, halvings, top)
        if not ok:  # the held moves failed after this repair succeeded: undo it too
            _rollback(tri, nbr, self._journal, 0, top)
            return False
        return True

    def _journal_room(self, top, budget):
        """Make room in the undo journal for one more :func:`_repair_listed` from row ``top``."""
        need = top + 4 * budget + 8
        journal = getattr(self, "_journal", None)
        if journal is None or len(journal) < need:
            grown = np.empty((max(need, 2 * (0 if journal is None else len(journal))), 7), dtype=np.int64)
            if journal is not None:
                grown[:top] = journal[:top]
            self._journal = grown

    def _bring_in(self, cur, target, held, held_list, tri, nbr, vt, mark, budget, halvings, top):
        """Move the ``held`` vertices from ``cur`` to ``target`` (the others are
        there already), repairing ``tri, nbr`` in place; ``(ok, journal top)``.

        Flips are journaled from row ``top``; on failure they are undone (the
        top is ``top`` again). ``vt`` (a triangle of each vertex) is kept valid.
        """
        pts = np.vstack([target, self._sentinels])
        flags = np.zeros(len(tri), dtype=np.uint8)
        listed = _reflag_near(pts, tri, nbr, vt, held_list, flags, mark)
        self._journal_room(top, budget)
        code, after = _repair_listed(pts, tri, nbr, listed, flags[listed], budget, self._journal, top)
        if code == 0:
            _retarget(tri, vt, self._journal, top, after)
            return True, after
        # (a failed repair undid its flips and never touched vt)
        if halvings == 0 or code != 1:
            return False, top
        mid = np.where(held[: len(target), None], 0.5 * (cur + target), target)
        # the second half starts from the first half's result: undo both if it fails
        ok, mid_top = self._bring_in(cur, mid, held, held_list, tri, nbr, vt, mark, budget, halvings - 1, top)
        if ok:
            ok, end = self._bring_in(mid, target, held, held_list, tri, nbr, vt, mark, budget, halvings - 1, mid_top)
            if ok:
                return True, end
        _rollback(tri, nbr, self._journal, top, mid_top)
        _retarget(tri, vt, self._journal, top, mid_top)
        return False, top
