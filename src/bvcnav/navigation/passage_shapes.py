"""The shape of a one-lane passage: its stretch, its mouths, and duplicates.

:func:`bvcnav.navigation.passages.find_passages` finds *gates*: the closest
points ``a, b`` of two obstacles (or an obstacle and a wall) whose free width
``w = ||b - a||`` is one lane. This module decides what a robot would call the
passage through such a gate, in a free space ``F = W \\ (O_1 u ... u O_K)``
(a convex workspace ``W``, convex obstacles ``O_k``; a non-convex workspace
polygon is its hull minus convex pocket pieces, :mod:`bvcnav.geometry.simple_polygon`).

Notation
--------
``g``
    the gate's midpoint; the *axis* is ``x(t) = g + t u`` (``u`` the
    crossing direction, ``n`` along the gate).
``c(t)``
    the free *chord* across the axis: the length of the segment through
    ``x(t)`` along ``n`` that stays in ``F`` (wall to wall).
``L = 2 r_s + width``
    the one-lane bound (``width`` is ``passage_width_rs r_s``, default
    ``4 r_s``): a chord below ``L`` leaves an eroded width ``c - 2 r_s`` below
    ``width``, the same test that accepts the gate.
``d(x)``
    the clearance of ``x``: its distance to the boundary of ``F``.

Rules
-----
* **Stretch.** The passage is the interval ``[t_0, t_1]`` around ``t = 0``
  on which ``x(t)`` is free and ``c(t) < L``; its centre is
  ``x((t_0 + t_1) / 2)`` and its half length ``(t_1 - t_0) / 2``. Both ends
  are found by a walk of ``L / 8`` steps, refined on finer grids. (For a straight
  door between two wall blocks this is the blocks' overlap along ``u``; for a
  V-shaped funnel it is the exit's own depth, not the V's.)
* **Mouths.** Each end must lead somewhere free: the stretch ends where
  the chord widens (not where the axis meets a wall), and beyond it the axis
  stays free with room for a centre (``d >= r_s``) for a further ``L``
  (beyond the exit point, ``exit r_s + step`` past the mouth, where the
  passage rule releases a robot). A stretch whose axis runs into a wall (a
  dead end, or the bend of a one-lane corridor, whose straight axis meets the
  outer wall) is no passage: there is no room beyond it for the other side
  to wait, and its exit point would lie behind the wall.
* **Duplicates.** A gate found twice (two convex pieces of one pocket, two
  orientations of ``u``) gives two passages whose boxes
  ``|(x - c).u| <= h, |(x - c).n| <= w / 2`` overlap: the longer one is kept,
  with the union of the stretches when the two are parallel.

The navigator applies mouths and duplicates in a non-convex workspace polygon,
where every pocket piece gives gates and most of them are caps and bends
(``dead_ends=True``). Elsewhere it only shortens each passage deeper than
``L`` (half length) to the part of its obstacles' overlap where the chord stays
one lane (a funnel): a gate that opens into a one-lane cross aisle (a
warehouse) is a working passage there, and shallow gates between grid-map
blocks are left exactly as found.

Everything here is geometry of the static workspace, computed once per
scenario; robots are untouched.
"""

from __future__ import annotations

import weakref

import numpy as np

from .routing import _point_segment_distance

__all__ = [
    "boundary_edges",
    "free_chords",
    "clearances",
    "in_passage_boxes",
    "shape_passages",
    "two_way_gaps",
    "workspace_passages",
]

#: Walk step along the axis, as a fraction of the one-lane bound L.
_STEPS_PER_BOUND = 8
#: Grid refinements of each end of a stretch (L / 8 / 64**3: below the 1e-6 L that snaps an end to the overlap).
_REFINES = 3
#: Passages closer than this to parallel (|u . u'|) merge their stretches.
_PARALLEL = float(np.cos(np.radians(15.0)))


def boundary_edges(obstacles, walls) -> tuple[np.ndarray, np.ndarray]:
    """Every boundary edge of ``F``: obstacle edges and wall edges.

    Parameters
    ----------
    obstacles : sequence of (E_k, 2) convex polygons, m
    walls : (V, 2) convex CCW polygon, m

    Returns
    -------
    a, b : (E, 2) arrays, m
        Edge end points.
    """
    polys = [np.asarray(p, dtype=float) for p in obstacles] + [np.asarray(walls, dtype=float)]
    a = np.concatenate(polys)
    b = np.concatenate([np.roll(p, -1, axis=0) for p in polys])
    return a, b


def free_chords(points, n, a, b, cap: float) -> np.ndarray:
    """Length of the free chord through each point along ``n``, capped.

    Parameters
    ----------
    points : (S, 2) array, m
        Free points.
    n : (2,) array
        Unit chord direction.
    a, b : (E, 2) arrays, m
        Boundary edges (:func:`boundary_edges`).
    cap : float, m
        Each half of the chord (towards ``+n`` and ``-n``) is at most this.

    Returns
    -------
    (S,) array, m
        Distance to the first edge along ``+n`` plus along ``-n``.
    """
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    n = np.asarray(n, dtype=float)
    e = b - a  # (E, 2)
    den = n[0] * e[:, 1] - n[1] * e[:, 0]  # cross(n, e)
    r = a[None] - x[:, None]  # (S, E, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r[..., 0] * e[None, :, 1] - r[..., 1] * e[None, :, 0]) / den[None]  # along n
        tau = (r[..., 0] * n[1] - r[..., 1] * n[0]) / den[None]  # along the edge
    hit = (np.abs(den)[None] > 1e-300) & (tau >= 0.0) & (tau <= 1.0)
    fwd = np.where(hit & (s >= 0.0), s, cap).min(axis=1, initial=cap)
    bwd = np.where(hit & (s <= 0.0), -s, cap).min(axis=1, initial=cap)
    return np.minimum(fwd, cap) + np.minimum(bwd, cap)


def _ray(x, d, a, b, cap: float) -> float:
    """Distance from ``x (2,)`` along unit ``d`` to the first edge ``a -> b (E, 2)``, at most ``cap``, m."""
    e = b - a
    den = d[0] * e[:, 1] - d[1] * e[:, 0]
    r = a - x[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (r[:, 0] * e[:, 1] - r[:, 1] * e[:, 0]) / den
        tau = (r[:, 0] * d[1] - r[:, 1] * d[0]) / den
    ok = (np.abs(den) > 1e-300) & (tau >= 0.0) & (tau <= 1.0) & (s >= 0.0)
    return float(np.min(s[ok], initial=cap))


def clearances(points, a, b) -> np.ndarray:
    """(S,) distance from each point to the nearest boundary edge, m."""
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    if not len(a):
        return np.full(len(x), np.inf)
    return _point_segment_distance(x[:, None, :], a[None], b[None]).min(axis=1)


class _Space:
    """The free space ``F``: boundary edges and obstacle half-planes, queried near the points asked about."""

    def __init__(self, obstacles, walls, bound: float):
        from ..geometry.convex import pad_halfplanes
        from ..geometry.polygon import polygon_halfplanes

        self.bound = float(bound)
        self.a, self.b = boundary_edges(obstacles, walls)
        self.elo, self.ehi = np.minimum(self.a, self.b), np.maximum(self.a, self.b)
        self.wA, self.wb = polygon_halfplanes(np.asarray(walls, dtype=float))
        self.oA: np.ndarray = np.zeros((0, 1, 2))
        self.ob: np.ndarray = np.zeros((0, 1))
        if len(obstacles):
            self.oA, self.ob = pad_halfplanes(obstacles)
        self.olo = np.array([o.min(axis=0) for o in obstacles]).reshape(-1, 2)
        self.ohi = np.array([o.max(axis=0) for o in obstacles]).reshape(-1, 2)
        self.tol = 1e-12 * (1.0 + float(np.abs(walls).max()))

    def _near(self, x: np.ndarray, reach: float):
        (x0, y0), (x1, y1) = x.min(axis=0) - reach, x.max(axis=0) + reach
        e = (self.ehi[:, 0] >= x0) & (self.ehi[:, 1] >= y0) & (self.elo[:, 0] <= x1) & (self.elo[:, 1] <= y1)
        o = (self.ohi[:, 0] >= x0) & (self.ohi[:, 1] >= y0) & (self.olo[:, 0] <= x1) & (self.olo[:, 1] <= y1)
        return e, o

    def query(self, x: np.ndarray, n: np.ndarray, clearance: bool = False):
        """(free, chord, clearance) at points ``x (S, 2)``: chords along ``n`` capped at ``L`` per side,
        clearances (if asked, else None) capped at ``L``."""
        e, o = self._near(x, self.bound)
        free = (x @ self.wA.T - self.wb[None] <= self.tol).all(axis=1)
        if o.any():
            s = np.einsum("kej,nj->nke", self.oA[o], x) - self.ob[o][None]
            free &= ~(s < -self.tol).all(axis=2).any(axis=1)
        a, b = self.a[e], self.b[e]
        chord = free_chords(x, n, a, b, self.bound)
        clear = np.minimum(clearances(x, a, b), self.bound) if clearance else None
        return free, chord, clear


class _Axis:
    """The axis ``g + t u`` of one gate in the free space."""

    def __init__(self, space: _Space, g, u, n, gate_width: float, max_t: float):
        self.space, self.g, self.u, self.n = space, g, u, n
        self.bound = space.bound
        self.gate_width = float(gate_width)
        # the first boundary the axis meets on each side: beyond it the axis is blocked, however thin the wall
        self.wall = {sign: _ray(g, sign * u, space.a, space.b, max_t) for sign in (-1.0, 1.0)}

    def points(self, t) -> np.ndarray:
        return self.g[None] + np.asarray(t, dtype=float)[:, None] * self.u[None]

    def narrow(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(narrow, free) at offsets ``t``: free and chord one lane (the gate's own width counts as one lane)."""
        t = np.asarray(t, dtype=float)
        free, c, _ = self.space.query(self.points(t), self.n)
        free &= np.where(t < 0, -t < self.wall[-1.0], t < self.wall[1.0])
        tol = 1e-9 * (1.0 + self.gate_width)
        return free & ((c < self.bound) | (c <= self.gate_width + tol)), free


def _stretch_end(axis: _Axis, sign: float, max_t: float) -> tuple[float, bool]:
    """Where the one-lane stretch ends on the ``sign`` side of the gate, and whether the axis is blocked there."""
    ds = axis.bound / _STEPS_PER_BOUND
    k = np.arange(1, 33, dtype=float)
    last = 0.0
    while last < max_t:
        t = sign * (last + ds * k)
        ok, free = axis.narrow(t)
        if ok.all():
            last += ds * k[-1]
            continue
        i = int(np.argmin(ok))
        lo, h = last + ds * i, ds
        blocked = not free[i]
        for _ in range(_REFINES):  # the end lies in (lo, lo + h): a grid of 64 in it, three times
            f = np.arange(1, 65, dtype=float) / 64.0
            ok = axis.narrow(sign * (lo + h * f))[0]
            j = int(np.argmin(ok)) if not ok.all() else 63
            lo, h = lo + h * j / 64.0, h / 64.0
        return lo, blocked
    return max_t, True


def _mouth_open(axis: _Axis, sign: float, end: float, margin: float, reach: float) -> bool:
    """Whether the axis beyond ``end`` stays free, with room for a centre (clearance ``>= margin``), for ``reach``."""
    ds = axis.bound / _STEPS_PER_BOUND
    t = end + ds * np.arange(1, int(np.ceil(reach / ds)) + 1)
    free, _, clear = axis.space.query(axis.points(sign * t), axis.n, clearance=True)
    # samples L / 8 apart, each with a free disc of radius r_s > L / 16 around it: the axis between them is free
    return bool((free & (clear >= margin)).all() and t[-1] < axis.wall[sign])


def _box_hits(p, q, tol: float) -> bool:
    """Whether the gate of ``q`` (its segment ``a -> b``) meets the box of ``p``."""
    s = np.linspace(0.0, 1.0, 9)[:, None]
    pts = q.a[None] + s * (q.b - q.a)[None]
    along = np.abs((pts - p.center) @ p.u) <= p.half_length + tol
    across = np.abs((pts - p.center) @ p.n) <= 0.5 * p.width + tol
    return bool((along & across).any())


def _merge(passages, tol: float) -> list:
    """Passages with no duplicate: the longest of each overlapping group, its stretch the union of parallel ones."""
    from .passages import Passage, _gate

    order = sorted(range(len(passages)), key=lambda i: (-passages[i].half_length, passages[i].width, i))
    kept: dict[int, Passage] = {}  # index of the group's first passage -> the group's passage
    for i in order:
        q = passages[i]
        dup = next((k for k, p in kept.items() if _box_hits(p, q, tol) or _box_hits(q, p, tol)), None)
        if dup is None:
            kept[i] = q
            continue
        p = kept[dup]
        if abs(float(p.u @ q.u)) < _PARALLEL:
            continue  # a cross gate inside a longer passage: not a passage of its own
        s = float((q.center - p.center) @ p.u)
        lo, hi = min(-p.half_length, s - q.half_length), max(p.half_length, s + q.half_length)
        if lo < -p.half_length or hi > p.half_length:
            kept[dup] = _gate(p.center + 0.5 * (lo + hi) * p.u, p.u, min(p.width, q.width), 0.5 * (hi - lo))
    return [kept[i] for i in sorted(kept)]


def shape_passages(
    passages, obstacles, walls, margin: float, width: float, reach: float | None = None, dead_ends: bool = True
) -> list:
    """The one-lane passages through the gates ``passages``: stretches, open mouths, no duplicates.

    Parameters
    ----------
    passages : list of Passage
        Gates from :func:`bvcnav.navigation.passages.find_passages`, their
        ``center`` and ``half_length`` the overlap of the two obstacles along ``u``.
    obstacles : sequence of (E_k, 2) convex CCW polygons, m
    walls : (V, 2) convex CCW polygon, m
        The workspace (or a box around everything in the open plane).
    margin : float, m
        ``r_s`` (the erosion of the free space).
    width : float, m
        One-lane eroded width (``passage_width_rs r_s``); ``L = 2 margin + width``.
    reach : float, m, optional
        How far beyond each mouth the axis must stay free: where the passage
        rule releases a robot (``exit r_s + step``). None: ``L``.
    dead_ends : bool
        Drop passages with a closed mouth and merge duplicates (the module
        docstring). False: only shorten each passage deeper than ``L``
        (``half_length > L``) to the part of its obstacles' overlap where the
        chord stays one lane (never drop, never lengthen).

    Returns
    -------
    list of Passage
        The passages whose both mouths are open (module docstring), each
        centred on its stretch; a passage whose stretch is its overlap (a
        straight door) is returned as given.
    """
    from .passages import Passage

    passages = list(passages)
    if not passages:
        return passages
    obstacles = [np.asarray(o, dtype=float) for o in obstacles]
    walls = np.asarray(walls, dtype=float)
    bound = 2.0 * margin + width
    reach = bound if reach is None else float(reach)
    space = _Space(obstacles, walls, bound)
    max_t = float(np.hypot(*(walls.max(axis=0) - walls.min(axis=0))))
    out = []
    seen = np.zeros((0, 6))  # every stretch measured: centre (2), u (2), half length, half width
    for p in passages:
        if not dead_ends and p.half_length <= bound:
            out.append(p)  # shortening only, and only deeper than L (a V), the depth one-at-a-time admission pays for
            continue
        g = 0.5 * (p.a + p.b)
        c, u, h, r = seen[:, :2], seen[:, 2:4], seen[:, 4], seen[:, 5]
        d = g[None] - c
        along, across = np.einsum("ij,ij->i", d, u), d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0]
        if dead_ends and ((np.abs(u @ p.u) >= _PARALLEL) & (np.abs(along) <= h) & (np.abs(across) <= r)).any():
            continue  # on the axis of a stretch already measured: the same passage, or the same dead end
        axis = _Axis(space, g, p.u, p.n, p.width, max_t)
        s = float((p.center - g) @ p.u)
        o0, o1 = s - p.half_length, s + p.half_length  # the overlap the gate was found with
        ends, open_ = [], True
        for sign, o in ((-1.0, -o0), (1.0, o1)):
            # shortening only: nothing beyond the overlap's end matters
            end, blocked = _stretch_end(axis, sign, max_t if dead_ends else max(o, 0.0) + bound)
            ends.append(end)
            open_ = open_ and not blocked and (not dead_ends or _mouth_open(axis, sign, end, margin, reach))
        t0, t1 = -ends[0], ends[1]
        if not dead_ends:  # shorten only: the overlap where the chord stays one lane
            t0, t1 = max(t0, o0), min(t1, o1)
            open_ = t1 >= t0
        row = np.r_[g + 0.5 * (t0 + t1) * p.u, p.u, 0.5 * (t1 - t0), 0.5 * p.width]
        seen = np.vstack([seen, row])
        if not open_:
            if not dead_ends:
                out.append(p)  # the gate's own width is one lane, whatever the chord beside it
            continue  # a dead end on one side
        snap = 1e-6 * bound
        if abs(t0 - o0) <= snap and abs(t1 - o1) <= snap:
            out.append(p)
            continue
        q = Passage(p.a, p.b, 0.5 * (t1 - t0))
        q.center = g + 0.5 * (t0 + t1) * p.u
        out.append(q)
    return _merge(out, 1e-9 * (1.0 + bound)) if dead_ends else out


def workspace_passages(passages, ws, width: float, reach: float | None = None, dead_ends: bool = True) -> list:
    """:func:`shape_passages` in a workspace bounded by one convex region (else ``passages`` as given).

    Parameters
    ----------
    passages : list of Passage
        Open gates (:func:`bvcnav.navigation.passage_gates.open_passages`).
    ws : Workspace
        Its one region (a convex workspace, the hull of a non-convex one, or
        the open plane's box) and its obstacles bound the free space; in a
        union of several regions the region edges are walls too, and the
        gates are kept as found.
    width : float, m
        One-lane eroded width.
    reach : float, m, optional
    dead_ends : bool
        See :func:`shape_passages`.

    Returns
    -------
    list of Passage
    """
    passages = list(passages)
    if ws is None or ws.n_regions != 1 or not passages:
        return passages
    # one measurement per workspace and set of gates (every controller's navigator of a scenario asks)
    gates = np.array([np.r_[p.a, p.b, p.center, p.half_length] for p in passages])
    key = (float(width), reach, bool(dead_ends), gates.tobytes())
    cache = _SHAPED.setdefault(ws, {})
    if key not in cache:
        cache[key] = shape_passages(passages, ws.obstacles, ws.regions[0], ws.margin, width, reach, dead_ends)
    return list(cache[key])


def two_way_gaps(
    passages, goals, margin: float, two_way: float, reach: float, join: float = 0.0, door: float = 0.0
) -> np.ndarray:
    """Which passages are wide enough for two-way traffic and hold no goal.

    Two buffered Voronoi cells pass each other once the eroded width
    ``w - 2 r_s`` leaves each centre ``r_s`` beside the other with room to
    spare; between ``two_way`` and the one-lane bound they pass slowly, but a
    direction token costs more (one side waits for the whole file). A gap
    in that band stays one lane only while a goal lies in it (an aisle
    robots park in: a parked robot takes one of the two lanes, so the gap is
    one lane in effect) or while it opens within ``join`` of a narrower
    one-lane passage (a warehouse's cross aisle between the mouths of its
    one-lane shelf aisles: the traffic there is one file anyway, and two-way
    flow would meet head-on at the junction). A maze whose corridors are all
    in the band has no such junction, so all of them are two-way.

    Parameters
    ----------
    passages : list of Passage
        One-lane passages (gates or shaped stretches).
    goals : (N, 2) array_like, m
        The robots' goals.
    margin : float, m
        The walls' margin (``r_s``).
    two_way : float, m
        Eroded widths ``w - 2 margin`` of at least this are two-way.
    reach : float, m
        A goal this far beyond a mouth (along the axis) is in the gap.
    join : float, m
        Gaps whose box comes this close to the box of a narrower one-lane
        passage (eroded width below ``two_way``) stay one lane.
    door : float, m
        A gap with no other passage within ``join`` (a door: not a piece of a
        network of corridors) stays one lane while its depth ``2 half_length``
        is below this.

    Returns
    -------
    (P,) bool array
        True where the passage is two-way (no token).
    """
    g = np.asarray(goals, dtype=float).reshape(-1, 2)
    out = np.zeros(len(passages), dtype=bool)
    s = np.linspace(-1.0, 1.0, 9)[:, None]
    axes = [p.center + s * p.half_length * p.u for p in passages]  # 9 points along each axis
    narrow = np.array([p.width - 2 * margin < two_way * (1 - 1e-9) for p in passages])  # 5 r_s wide is 3 r_s
    for k, p in enumerate(passages):
        if narrow[k]:
            continue
        gap = np.array([np.linalg.norm(axes[k][:, None] - a[None], axis=2).min() for a in axes])
        near = gap - 0.5 * (p.width + np.array([q.width for q in passages])) < join
        near[k] = False
        if (near & narrow).any():
            continue  # beside a narrower one-lane passage
        # other passages near this one, but not its duplicates (the same gap found twice: centres in each other's box)
        dup = in_passage_boxes([q.center for q in passages], [p]) | np.array(
            [in_passage_boxes([p.center], [q])[0] for q in passages]
        )
        if not (near & ~dup).any() and 2 * p.half_length < door:
            continue  # a lone door
        rel = g - p.center
        inside = (np.abs(rel @ p.u) <= p.half_length + reach) & (np.abs(rel @ p.n) <= 0.5 * p.width)
        out[k] = not inside.any()
    return out


def in_passage_boxes(points, passages) -> np.ndarray:
    """Which points lie in the box of some passage (``|(x - c).u| <= h``, ``|(x - c).n| <= w / 2``).

    Parameters
    ----------
    points : (M, 2) array_like, m
    passages : list of Passage

    Returns
    -------
    (M,) bool array
    """
    x = np.asarray(points, dtype=float).reshape(-1, 2)
    out = np.zeros(len(x), dtype=bool)
    for p in passages:
        rel = x - p.center
        out |= (np.abs(rel @ p.u) <= p.half_length) & (np.abs(rel @ p.n) <= 0.5 * p.width)
    return out


#: The shaped passages of each workspace (immutable, so shared by every navigator of a scenario).
_SHAPED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
