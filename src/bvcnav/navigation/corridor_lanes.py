"""Keep-right lanes inside corridor regions (targets only).

In a scene whose free space is a union of convex regions, a robot whose start
and goal lie in one corridor region has a single straight leg, so opposing
groups meet head-on on the same line and crossing corridors bring every flow
into the centre square at once. A *corridor region* is a convex region whose
minimum width ``W`` (rotating calipers: the smallest extent across one of its
edges) is between ``min_width`` (room for two lanes) and ``max_width`` (wider: a room) and whose length along
that edge is at least ``min_aspect * W``, and that no obstacle overlaps (its free
cross-section is ``W`` all along: :mod:`bvcnav.navigation.corridor_classes`; a door
wall across a box makes two rooms). Its axis ``a`` is the direction of
that edge, its centre line the line through the region's centroid along
``a``.

A robot in a corridor region (its route's base region this step) whose target
lies in the region's strip and at least ``exit`` ahead along the axis aims at
a *lane carrot* instead: ``f = min(look, |d . a| - exit)`` ahead along the axis
(``d`` the vector to its target, ``s = sign(d . a)``) and ``W / 4`` right of
the centre line (right normal ``n = s (a_y, -a_x)``), clamped into the eroded
region: the middle of the corridor's right half (right-hand traffic). Within
``exit`` of its target it aims at the target itself. Opposing flows then use
the two halves of a corridor, and flows crossing in a square meet in its four
quadrants one pair at a time instead of all in its centre.

Corridors between obstacles (a workspace polygon with obstacles, or a
non-convex polygon, whose pockets are obstacles) have no region of their own:
the hull is one wide region. :func:`obstacle_corridors` finds them as the gaps
between two obstacles (:func:`bvcnav.navigation.passages.find_passages`, the
one-lane door finder, at the lane widths) whose free width ``W`` is within
``[min_width, max_width]`` and whose depth (the overlap of the two obstacles
along the gap) is at least ``min_aspect * W``; each becomes a rectangle
``W`` across and that deep, and a robot whose centre lies in it follows the
same lane rule as in a corridor region (its membership by position, not by
route region).

Only the target changes: every robot still moves inside its buffered Voronoi
cell, so safety is untouched (Zhou et al. 2017, Theorem 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CorridorLanes", "corridor_axes", "obstacle_corridors", "plan_lanes"]


def corridor_axes(polygon) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Centroid, unit axis, minimum width and length of a convex polygon.

    Parameters
    ----------
    polygon : (M, 2) array_like, CCW, m

    Returns
    -------
    centre : (2,) array, m
        Mean of the vertices' extreme projections (the middle of the bounding strip).
    axis : (2,) array
        Unit direction of the edge across which the polygon is thinnest.
    width : float, m
        Extent across ``axis``.
    length : float, m
        Extent along ``axis``.
    """
    v = np.asarray(polygon, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    ln = np.hypot(e[:, 0], e[:, 1])
    keep = ln > 1e-12
    u = e[keep] / ln[keep, None]
    nrm = np.column_stack([u[:, 1], -u[:, 0]])
    across = v @ nrm.T  # (M, E)
    widths = across.max(axis=0) - across.min(axis=0)
    k = int(np.argmin(widths))
    a, n = u[k], nrm[k]
    along = v @ a
    t = v @ n
    centre = a * (along.max() + along.min()) / 2 + n * (t.max() + t.min()) / 2
    return centre, a, float(widths[k]), float(along.max() - along.min())


def obstacle_corridors(obstacles, margin: float, min_width: float, max_width: float, min_aspect: float) -> list:
    """Two-lane corridors between pairs of obstacles, as rectangles.

    Parameters
    ----------
    obstacles : sequence of (E, 2) convex polygons, m
    margin : float, m
        Erosion of the free space (``r_s``, or 0 for centres-only scenes).
    min_width, max_width : float, m
        Free width (wall to wall) a gap needs to be a corridor.
    min_aspect : float
        Depth / width a gap needs.

    Returns
    -------
    list of (4, 2) arrays, CCW, m
        One rectangle per corridor: the gap's width across, its depth along.
    """
    from .passages import find_passages

    if len(obstacles) < 2 or max_width <= 2 * margin:
        return []
    obs = [np.asarray(o, dtype=float) for o in obstacles]
    lo = np.array([o.min(axis=0) for o in obs])
    hi = np.array([o.max(axis=0) for o in obs])
    out = []
    for p in find_passages(obs, margin, max_width - 2 * margin + 1e-9):
        depth = 2 * p.half_length
        if not (min_width <= p.width <= max_width and depth >= min_aspect * p.width):
            continue
        reach = p.half_length + p.width  # obstacles whose boxes come near the rectangle
        near = np.flatnonzero(((lo <= p.center + reach) & (hi >= p.center - reach)).all(axis=1))
        if not _walled([obs[k] for k in near], p.center, p.u, p.n, p.half_length, p.width):
            continue
        du, dn = p.half_length * p.u, 0.5 * p.width * p.n
        rect = np.array([p.center - du - dn, p.center + du - dn, p.center + du + dn, p.center - du + dn])
        e1, e2 = rect[1] - rect[0], rect[2] - rect[1]
        out.append(rect if e1[0] * e2[1] - e1[1] * e2[0] > 0 else rect[::-1].copy())
    return out


def _walled(obstacles, c, u, n, half_length: float, width: float, samples: int = 9) -> bool:
    """Whether the rectangle ``c + s u + t n`` (``|s| <= half_length``, ``|t| <= width / 2``) is a corridor.

    Its two long sides must be wall (just outside each, at ``samples`` points
    along it, some obstacle) and its inside free (no obstacle overlaps it:
    :func:`bvcnav.navigation.corridor_classes.obstacle_free`, so a wall with a
    door across it, or a thin wall along it, is no corridor). Gaps between
    obstacles that only meet at corners (two blocks across a crossing's
    diagonal) are no corridors.
    """
    from .corridor_classes import obstacle_free

    s = np.linspace(-0.95, 0.95, samples) * half_length
    eps = 1e-3 * width
    side = np.array([0.5 * width + eps, -(0.5 * width + eps)])
    inner = np.array([0.5 * width - 4 * eps, 0.0, -(0.5 * width - 4 * eps)])
    wall = c + s[:, None, None] * u + side[None, :, None] * n  # (S, 2, 2)
    free = c + s[:, None, None] * u + inner[None, :, None] * n  # (S, 3, 2)
    in_wall = np.zeros(wall.shape[:2], dtype=bool)
    in_free = np.zeros(free.shape[:2], dtype=bool)
    for o in obstacles:
        in_wall |= _in_convex(o, wall)
        in_free |= _in_convex(o, free)
    if not in_wall.all() or in_free.any():
        return False
    du, dn = half_length * u, 0.5 * width * n
    rect = np.array([c - du - dn, c + du - dn, c + du + dn, c - du + dn])
    return obstacle_free(rect, obstacles, 1e-6 * width)  # the walls only touch its long sides


def _in_convex(poly: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``q (..., 2)`` strictly inside the convex polygon ``poly (E, 2)`` (either orientation)."""
    e = np.roll(poly, -1, axis=0) - poly
    w = q[..., None, :] - poly  # (..., E, 2)
    cr = e[:, 0] * w[..., 1] - e[:, 1] * w[..., 0]
    return (cr > 0).all(axis=-1) | (cr < 0).all(axis=-1)


class CorridorLanes:
    """Lane carrots for robots travelling along corridor regions (see the module docstring).

    Parameters
    ----------
    regions : sequence of (M_k, 2) arrays, CCW, m
        The workspace regions (as given, not eroded).
    margin : float, m
        The erosion of the regions (``r_s``): carrots stay this far inside.
    min_width : float, m
        Corridors narrower than this get no lanes.
    max_width : float, m
        Regions wider than this are rooms, not corridors.
    min_aspect : float
        Length / width a region needs to count as a corridor.
    look : float, m
        How far ahead along the axis the carrot is.
    exit : float, m
        Distance (along the axis) before the target where a robot leaves its lane.
    spacing : float, m, optional
        Car following: a robot's carrot stays this far behind the next robot
        ahead in its lane (and never behind itself); 0: off.
    junction_approach : float, m, optional
        Lane followers this close to a junction (the overlap of two crossing
        corridors) claim it; 0: no junction token.
    junction_clear : float, m, optional
        A robot stops claiming a junction this far before it is ``margin`` past
        the far edge (crossing robots waiting at the line need a few steps to
        reach its lanes).
    extra : sequence of (4, 2) arrays, m, optional
        Corridors between obstacles (:func:`obstacle_corridors`): always
        corridors, entered by position (a robot whose centre is inside one
        follows its lane whatever its route region).
    obstacles : sequence of (E, 2) arrays, m, optional
        The workspace's obstacles: a region that one of them overlaps is no
        corridor (:func:`bvcnav.navigation.corridor_classes.region_corridors`).
    junction_hold : int, optional
        Steps a corridor keeps a junction while another one waits before its
        robots not yet inside stop too (0: until it has no claimant left).

    Attributes
    ----------
    holder : (J,) int array
        Corridor region holding each junction's token (-1: free).
    waiting : (N,) bool array
        Robots stopped before a junction by the last :meth:`targets` call (waiting on purpose).
    """

    def __init__(
        self,
        regions,
        margin: float,
        min_width: float,
        max_width: float,
        min_aspect: float,
        look: float,
        exit: float,
        spacing: float = 0.0,
        junction_approach: float = 0.0,
        junction_hold: int = 0,
        junction_clear: float = 0.0,
        extra=(),
        obstacles=(),
    ):
        from .corridor_classes import region_corridors

        self.n_base = len(regions)
        extra = [np.asarray(r, dtype=float) for r in extra]
        regions = [np.asarray(r, dtype=float) for r in regions] + extra
        k = len(regions)
        self.centre = np.zeros((k, 2))
        self.axis = np.zeros((k, 2))
        self.width = np.zeros(k)
        self.corridor = np.zeros(k, dtype=bool)
        for r, poly in enumerate(regions):
            self.centre[r], self.axis[r], self.width[r], _ = corridor_axes(poly)
        # base regions: corridors along their whole length (no obstacle inside); extras: always
        base = regions[: self.n_base]
        self.corridor[: self.n_base] = region_corridors(base, obstacles, min_width, max_width, min_aspect)
        self.corridor[self.n_base :] = True
        # corridors between obstacles: the rectangle's half extents along / across its axis
        ex = slice(self.n_base, k)
        self._ex_half = np.array([corridor_axes(r)[3] / 2 for r in extra]).reshape(-1)
        self._ex = ex
        self.margin = float(margin)
        self.look = float(look)
        self.exit = float(exit)
        self.spacing = float(spacing)
        self.approach = float(junction_approach)
        self.hold = int(junction_hold)
        self.clear = float(junction_clear)
        self._junctions(regions)
        self.waiting = np.zeros(0, dtype=bool)
        self.router = None  # set by plan_lanes: gives the next waypoints (see targets' nxt)

    @property
    def active(self) -> bool:
        """Whether any region is a corridor."""
        return bool(self.corridor.any())

    def targets(self, positions, targets, region, rows, nxt=None) -> np.ndarray:
        """Targets with lane carrots for robots ``rows`` travelling along a corridor.

        Parameters
        ----------
        positions : (N, 2) array_like, m
        targets : (N, 2) array_like, m
            This step's targets (not modified).
        region : (N,) int array_like
            Base region of each robot.
        rows : (N,) bool array_like
            Robots that may follow a lane (those heading for their route target).
        nxt : (N, 2) array_like, m, optional
            Each robot's waypoint after ``targets`` (its route's next corner; the goal on the last leg):
            robots in front of a corridor between obstacles whose route goes through it take their
            lane there.

        Returns
        -------
        (N, 2) array, m (a new array, or ``targets`` itself when nobody follows a lane)
        """
        p = np.asarray(positions, dtype=float)
        t = np.asarray(targets, dtype=float)
        reg, front = self._member(p, np.asarray(region, dtype=np.int64))
        ok = np.asarray(rows, dtype=bool) & self.corridor[reg]
        self.waiting = np.zeros(len(p), dtype=bool)
        if not ok.any():
            return t
        idx = np.flatnonzero(ok)
        r = reg[idx]
        a, c, w = self.axis[r], self.centre[r], self.width[r]
        aim = t[idx]
        if nxt is None and self.router is not None and front[idx].any():
            wp, leg = self.router._wp, self.router.leg  # (N, m, 2) routes, (N,) current legs
            nxt = wp[np.arange(len(leg)), np.minimum(leg + 1, wp.shape[1] - 1)]
        if front[idx].any() and nxt is not None:
            # in front of a mouth: the waypoint is the mouth's corner; the lane follows the next one if it
            # lies beyond the corridor's middle (the route goes through)
            t2 = np.asarray(nxt, dtype=float)[idx]
            through = front[idx] & (np.einsum("ij,ij->i", t2 - c, a) * np.einsum("ij,ij->i", p[idx] - c, a) < 0)
            aim = np.where(through[:, None], t2, aim)
        d = aim - p[idx]
        along = np.einsum("ij,ij->i", d, a)
        s = np.where(along >= 0, 1.0, -1.0)
        n = s[:, None] * np.column_stack([a[:, 1], -a[:, 0]])  # right of travel
        lat_t = np.einsum("ij,ij->i", aim - c, n)
        half = w / 2 - self.margin  # centres' lateral room
        # corridors between obstacles: any target ahead (a goal in the next room is off the strip), and
        # only with oncoming traffic (one direction keeps the whole width)
        ex = r >= self.n_base
        use = (np.abs(along) >= self.exit) & ((np.abs(lat_t) <= half + 1e-9) | ex)
        if ex.any():
            k = len(self.width)
            both = (np.bincount(r[use & (s > 0)], minlength=k) > 0) & (np.bincount(r[use & (s < 0)], minlength=k) > 0)
            use &= ~ex | both[r]
        if not use.any():
            return t
        idx, a, c, w, n, s, along = idx[use], a[use], c[use], w[use], n[use], s[use], along[use]
        half = half[use]
        f = np.minimum(self.look, np.abs(along) - self.exit)
        y = np.minimum(w / 4, half)
        q = s * np.einsum("ij,ij->i", p[idx] - c, a)  # position along the direction of travel
        if self.approach > 0 and len(self.holder):
            f, stopped = self._junction_caps(reg[idx], s, q, q + np.abs(along), f)
            self.waiting[idx[stopped]] = True
        if self.spacing > 0 and len(idx) > 1:
            f = self._follow(idx, reg[idx], s, q, np.einsum("ij,ij->i", p[idx] - c, n) - y, f)
        x = s * (q + f)
        out = t.copy()
        out[idx] = c + a * x[:, None] + n * y[:, None]
        return out

    def _member(self, p: np.ndarray, reg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Robots in a corridor between obstacles, or within ``exit`` before one of its ends, moved to it.

        Returns the regions ``reg`` (N,) with those robots' corridor, and the
        (N,) mask of the robots in front of a mouth (not yet inside).
        """
        front = np.zeros(len(p), dtype=bool)
        if not len(self._ex_half):
            return reg, front
        c, a, w = self.centre[self._ex], self.axis[self._ex], self.width[self._ex]
        d = p[:, None, :] - c[None]  # (N, C, 2)
        along = np.abs(np.einsum("ncj,cj->nc", d, a))
        across = np.abs(d[..., 0] * a[None, :, 1] - d[..., 1] * a[None, :, 0])
        near = (along <= self._ex_half[None] + self.exit) & (across <= w[None] / 2)
        hit = near.any(axis=1)
        if not hit.any():
            return reg, front
        out = reg.copy()
        k = np.argmax(near[hit], axis=1)
        out[hit] = self.n_base + k
        front[hit] = along[hit, k] > self._ex_half[k]
        return out, front

    def _junctions(self, regions) -> None:
        """Overlaps of crossing corridor pairs and their extent along each corridor's axis."""
        from ..geometry.convex import intersect_convex
        from ..geometry.polygon import polygon_area

        rows: list[tuple[int, int]] = []
        lo: list[float] = []
        hi: list[float] = []
        idx = np.flatnonzero(self.corridor)
        for ii, r1 in enumerate(idx):
            for r2 in idx[ii + 1 :]:
                if abs(float(self.axis[r1] @ self.axis[r2])) > np.cos(np.pi / 4):
                    continue  # parallel corridors: an overlap, not a crossing
                j = intersect_convex(np.asarray(regions[r1], dtype=float), np.asarray(regions[r2], dtype=float))
                if len(j) < 3 or polygon_area(j) <= 0:
                    continue
                for r in (r1, r2):
                    t = (j - self.centre[r]) @ self.axis[r]
                    rows.append((len(rows) // 2, int(r)))
                    lo.append(float(t.min()))
                    hi.append(float(t.max()))
        self._j_of = np.array([x[0] for x in rows], dtype=np.int64)  # (K,) junction of each (junction, corridor)
        self._j_reg = np.array([x[1] for x in rows], dtype=np.int64)
        self._j_lo = np.array(lo, dtype=float)
        self._j_hi = np.array(hi, dtype=float)
        n_j = len(rows) // 2
        self.holder = np.full(n_j, -1, dtype=np.int64)
        self._held = np.zeros(n_j, dtype=np.int64)  # steps the holder has kept the token with others waiting

    def _junction_caps(self, reg, s, q, q_target, f) -> tuple[np.ndarray, np.ndarray]:
        """Carrot distances ``f`` capped before junctions another corridor holds, and who stopped (updates the tokens).

        A lane follower claims a junction of its corridor lying ahead of it
        (its near edge within ``junction_approach``, its target beyond that
        edge); it is *inside* once past the stop line ``margin + spacing / 2``
        before the near edge, and then goes on whoever holds the token. A free
        token goes to the corridor with the claimant nearest its stop line; the
        holder keeps it while it has claimants (with ``junction_hold``: for at
        most that many steps once another corridor waits, then only its robots
        inside go on); the others stop at the line (targets only: one axis
        crosses at a time, the two directions of one corridor in their own lanes).
        """
        stopped_any = np.zeros(len(q), dtype=bool)
        if self.approach <= 0 or not len(self.holder):
            return f, stopped_any
        m = reg[:, None] == self._j_reg[None, :]  # (K, P): robot k's corridor has pair p
        # the junction interval in the robot's direction of travel
        near = np.where(s[:, None] > 0, self._j_lo[None, :], -self._j_hi[None, :])
        far = np.where(s[:, None] > 0, self._j_hi[None, :], -self._j_lo[None, :])
        stop = near - self.margin - self.spacing / 2
        ahead = (
            m
            & (q[:, None] < far + self.margin - self.clear)
            & (q_target[:, None] > near)
            & (stop - q[:, None] < self.approach)
        )
        inside = ahead & (q[:, None] > stop)
        waiting = ahead & ~inside
        out = f.copy()
        for j in range(len(self.holder)):
            pj = np.flatnonzero(self._j_of == j)
            claim = ahead[:, pj].any(axis=1)
            if not claim.any():
                self.holder[j], self._held[j] = -1, 0
                continue
            h = self.holder[j]
            mine = claim & (reg == h)
            if h < 0 or not mine.any():
                gap = np.where(waiting[:, pj], stop[:, pj] - q[:, None], np.inf).min(axis=1)
                gap = np.where(inside[:, pj].any(axis=1), -np.inf, gap)
                k = int(np.lexsort((reg, gap))[0])
                h = self.holder[j] = reg[k]
                self._held[j] = 0
                mine = claim & (reg == h)
            others = claim & ~mine
            self._held[j] = self._held[j] + 1 if others.any() else 0
            closed = self.hold > 0 and self._held[j] > self.hold
            if closed and not (mine & inside[:, pj].any(axis=1)).any():
                nxt = np.flatnonzero(others)  # hand over: the holder has nobody inside
                self.holder[j], self._held[j] = reg[nxt[0]], 0
                mine, others = claim & (reg == self.holder[j]), claim & (reg != self.holder[j])
                closed = False
            stopped = waiting[:, pj].any(axis=1) & (others | (mine & closed))
            if stopped.any():
                line = np.where(waiting[:, pj], stop[:, pj], np.inf).min(axis=1)
                out[stopped] = np.clip(line[stopped] - q[stopped], 0.0, out[stopped])
                stopped_any |= stopped
        return out, stopped_any

    def _follow(self, idx, reg, s, q, off, f) -> np.ndarray:
        """Carrot distances ``f`` (K,) capped ``spacing`` behind the next robot ahead in the same lane.

        Robots of one lane (region, direction) are ordered by ``q`` (along
        the travel direction) less half their distance ``|off|`` from the
        lane line, so that of two robots side by side the one in the lane
        leads and the other falls in behind it (a zip merge).
        """
        lane = reg * 2 + (s > 0)
        key = q - 0.5 * np.abs(off)
        order = np.lexsort((-key, lane))  # by lane, then front to back
        ahead = np.full(len(idx), np.nan)
        same = lane[order][1:] == lane[order][:-1]
        ahead[order[1:][same]] = q[order[:-1][same]]
        cap = ahead - self.spacing - q
        return np.where(np.isnan(cap), f, np.clip(cap, 0.0, f))


def plan_lanes(options, scenario, router, workspace, gaps=()) -> CorridorLanes | None:
    """The :class:`CorridorLanes` of a routed scene from :class:`DeadlockOptions`, or None.

    Lengths: ``lane_min_width_rs`` and ``lane_exit_rs`` in units of ``r_s``,
    ``lane_look_steps`` in steps ``max_speed * dt``. ``gaps``: further corridors between
    obstacles, (4, 2) rectangles (the two-way gaps, :mod:`bvcnav.navigation.two_way_lanes`).
    """
    if not options.corridor_lanes or router is None or workspace is None:
        return None
    step = scenario.max_speed * scenario.dt
    unit = scenario.safety_radius if scenario.safety_radius > 0 else step
    # one-lane gaps are the passage rule's (navigation.passages)
    args = (
        max(options.lane_min_width_rs * unit, 2 * workspace.margin + options.passage_width_rs * unit),
        options.lane_max_width_rs * unit,
        options.lane_min_aspect,
    )
    memo = workspace.__dict__.setdefault("_corridor_memo", {})  # per workspace (frozen dataclass), read-only
    if args not in memo:
        memo[args] = obstacle_corridors(workspace.obstacles, workspace.margin, *args)
    extra = memo[args] + list(gaps)
    lanes = CorridorLanes(
        workspace.regions,
        margin=workspace.margin,
        min_width=options.lane_min_width_rs * unit,
        max_width=options.lane_max_width_rs * unit,
        min_aspect=options.lane_min_aspect,
        look=options.lane_look_steps * step,
        exit=options.lane_exit_rs * unit,
        spacing=(2 * options.lane_gap_steps * step + 2 * scenario.safety_radius) if options.lane_follow else 0.0,
        junction_approach=options.lane_junction_rs * unit,
        junction_hold=options.lane_junction_hold,
        junction_clear=options.lane_junction_clear_rs * unit,
        extra=extra,
        obstacles=workspace.obstacles,
    )
    lanes.router = router
    return lanes if lanes.active else None
