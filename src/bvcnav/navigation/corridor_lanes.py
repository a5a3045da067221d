"""Keep-right lanes inside corridor regions (targets only).

In a scene whose free space is a union of convex regions, a robot whose start
and goal lie in one corridor region has a single straight leg, so opposing
groups meet head-on on the same line and crossing corridors bring every flow
into the centre square at once. A *corridor region* is a convex region whose
minimum width ``W`` (rotating calipers: the smallest extent across one of its
edges) is between ``min_width`` (room for two lanes) and ``max_width`` (wider: a room) and whose length along
that edge is at least ``min_aspect * W``. Its axis ``a`` is the direction of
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

Only the target changes: every robot still moves inside its buffered Voronoi
cell, so safety is untouched (Zhou et al. 2017, Theorem 1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CorridorLanes", "corridor_axes", "plan_lanes"]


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
    ):
        k = len(regions)
        self.centre = np.zeros((k, 2))
        self.axis = np.zeros((k, 2))
        self.width = np.zeros(k)
        self.corridor = np.zeros(k, dtype=bool)
        for r, poly in enumerate(regions):
            c, a, w, length = corridor_axes(poly)
            self.centre[r], self.axis[r], self.width[r] = c, a, w
            self.corridor[r] = min_width <= w <= max_width and length >= min_aspect * w
        self.margin = float(margin)
        self.look = float(look)
        self.exit = float(exit)
        self.spacing = float(spacing)
        self.approach = float(junction_approach)
        self.hold = int(junction_hold)
        self.clear = float(junction_clear)
        self._junctions(regions)
        self.waiting = np.zeros(0, dtype=bool)

    @property
    def active(self) -> bool:
        """Whether any region is a corridor."""
        return bool(self.corridor.any())

    def targets(self, positions, targets, region, rows) -> np.ndarray:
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

        Returns
        -------
        (N, 2) array, m (a new array, or ``targets`` itself when nobody follows a lane)
        """
        p = np.asarray(positions, dtype=float)
        t = np.asarray(targets, dtype=float)
        reg = np.asarray(region, dtype=np.int64)
        ok = np.asarray(rows, dtype=bool) & self.corridor[reg]
        self.waiting = np.zeros(len(p), dtype=bool)
        if not ok.any():
            return t
        idx = np.flatnonzero(ok)
        r = reg[idx]
        a, c, w = self.axis[r], self.centre[r], self.width[r]
        d = t[idx] - p[idx]
        along = np.einsum("ij,ij->i", d, a)
        s = np.where(along >= 0, 1.0, -1.0)
        n = s[:, None] * np.column_stack([a[:, 1], -a[:, 0]])  # right of travel
        lat_t = np.einsum("ij,ij->i", t[idx] - c, n)
        half = w / 2 - self.margin  # centres' lateral room
        use = (np.abs(along) >= self.exit) & (np.abs(lat_t) <= half + 1e-9)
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


def plan_lanes(options, scenario, router, workspace) -> CorridorLanes | None:
    """The :class:`CorridorLanes` of a routed scene from :class:`DeadlockOptions`, or None.

    Lengths: ``lane_min_width_rs`` and ``lane_exit_rs`` in units of ``r_s``,
    ``lane_look_steps`` in steps ``max_speed * dt``.
    """
    if not options.corridor_lanes or router is None or workspace is None:
        return None
    step = scenario.max_speed * scenario.dt
    unit = scenario.safety_radius if scenario.safety_radius > 0 else step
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
    )
    return lanes if lanes.active else None
