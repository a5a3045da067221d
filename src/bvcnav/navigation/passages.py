"""One-lane passages: detection and a direction token per passage.

Two buffered Voronoi cells cannot pass each other where the free width
``w`` (wall to wall) is below ``4 r_s``: the centres would need ``2 r_s``
across after each wall's ``r_s`` margin; they pass only slowly until the
eroded width ``w - 2 r_s`` is twice that. The test below is on the eroded
width: one lane while ``w - 2 r_s < width`` (``passage_width_rs r_s``,
default ``4 r_s``, i.e. free widths below ``6 r_s``). In a door one robot wide, robots from both
sides meet head-on in the middle and stay there (every cell is safe, none
makes progress). This module serialises such passages, like a single-lane
bridge with traffic lights on both ends. What the navigator calls a passage
(a straight one-lane stretch with two open mouths, no duplicates) is
decided from these gates by :mod:`bvcnav.navigation.passage_shapes`.

Detection
---------
A *passage* is the gap between two obstacles, or between an obstacle and
an edge of a convex workspace (a wall), whose free width ``w`` (the
distance between the two polygons) exceeds ``2 margin`` (a centre fits) but
leaves an eroded width ``w - 2 margin < width`` (default ``4 r_s``: two
lanes of robots ``2 r_s`` apart need that much). Its *gate* is the segment
between the two closest points; ``u`` is the crossing direction (the gate's
normal), ``c`` the gate's midpoint and ``half_length`` half the overlap of
the two obstacles' extents along ``u`` (the door's depth).

In a union of convex regions (region graph: regions joined where their
eroded copies overlap, :func:`bvcnav.navigation.routing.region_graph`) a
passage is

* a *narrow region* with exactly two neighbours (a corridor or door given
  as a region): ``u`` points from one portal to the other, ``w`` is the
  region's extent across ``u``; the passage is the stretch of its axis
  covered by no other region (the corridor proper, not its overlaps with
  the rooms);
* a *narrow overlap* of two regions that are not narrow themselves (rooms
  meeting at a corner): ``u`` points from one eroded region's centroid to
  the other's, ``w`` is the overlap's extent across ``u`` (the distance
  between the union's two reflex corners for two rectangles), the gate runs
  through the portal.

Both use the width test above.

Traffic rule (targets only)
---------------------------
A robot *uses* passage ``p`` while its remaining route (from where it is
through its waypoints) crosses ``p``'s gate; its direction is the side it is
on, ``d = -sign((x - c).u)``. Within ``approach`` of the mouth along ``u``
and ``2 approach`` across it (beyond the free width) it requests the passage:

* the token of ``p`` is a direction; robots of the token's direction are
  *admitted* and follow their route; an admitted robot is released once it
  is ``exit`` beyond the far mouth (or off its route and ``exit`` from the
  passage's box in the plane, or parked at the end of its route wherever
  that is: a goal inside the passage would otherwise hold the token for ever);
* others *wait*: their target becomes a parking slot ``park`` back from the
  mouth and to their right (outside the exit path, which is the strip of
  the passage's width in front of the mouth); waiting robots are "holding"
  (not flagged stuck, so no detour pushes them into the door, while the
  passage admits, releases or moves a robot within ``patience`` steps);
* when the passage holds no admitted robot and some robot waits, the token
  goes to the waiting side; when both sides wait it goes to the side that
  was not served last (alternation). While the other side waits, no new
  robot of the current direction is admitted, so the passage empties.

Queue mode (``queue=True``): waiters park in a single file along the
approach (slot ``i`` is ``park + i (2 r_s + gap)`` back, ``w/2 + side`` to
the right of the axis), in the order they came, and the first come is
admitted once every robot admitted before it has reached the *staging
point* on the axis ``stage`` before the mouth, where it aims before
following its route. With ``queue_sight``, a mouth whose approach has room
for a file (a room, not a corridor: :func:`.passage_queue.has_room`) gets
files that never block their own head (:mod:`.passage_queue`: the first
slots ``max(park, 4 r_s + step)`` back, every slot in sight of the
approach) and admits the waiter nearest the staging point (the file's head
once the file has formed); the
token side keeps its turn for robots that queued no later than the other
side's first waiter (at most ``batch`` per turn, 0: no cap).

Without queue files (doors between wall obstacles) the same first-come turns and one-robot-at-a-
time admission apply: the head is admitted once every robot admitted before it is in line with the
mouth (it follows its route, the staging point only decides when it is in line); waiters that queued
within a switch time, ``(2 half_length + exit + park) / step`` steps, of the other side's first waiter
count as no later (a batch per side instead of alternation on a one-step difference); and the first
row of parking slots is at least ``3 r_s + step`` back, a lane along the wall for the next passer.
On deck (``deck=True``, the navigator's default for such doors) the waiter nearest the mouth waits
beside the exit strip at the mouth and the next one ``2 r_s + step`` behind it; the robot nearest the
staging point is admitted, and hands its admission to a waiter that is ahead of it and in its way.
In queue mode an admitted robot hands its admission over the same way: in corridors one robot wide
(a maze of 1 m corridors at ``r_s = 0.19`` m) the file's slots lie in the approach itself, and a
robot that requested first from further back (the one ahead was still admitted to the previous
passage) cannot pass the waiter parked ahead of it: their cells touch across the whole free width.

Everything here moves targets only, so safety (Zhou et al. 2017, Lemma 1)
is untouched.
"""

from __future__ import annotations

import numpy as np

from ..geometry.convex import intersect_convex
from ..tolerances import LENGTH_RTOL
from .aisle_order import (
    blocked_drivers,
    deeper_first_holds,
    entry_directions,
    near_mouth_evictions,
    route_entry_points,
)
from .aisle_route_order import crossing_keys, first_requests
from .goal_slots import goal_inside, in_lane, lane_evictions, still_behind
from .lane_occupants import against_occupants, next_waypoints
from .length_quanta import ceil_ties_up, in_quanta, length_quantum
from .passage_admission import abreast_width, file_grant, files_abreast, narrow_approach
from .passage_queue import head_follows
from .routing import _centroid, _point_segment_distance, region_graph

__all__ = ["Passage", "find_passages", "find_region_passages", "find_all_passages", "PassageRule"]


class Passage:
    """A one-lane gap between two obstacles.

    Attributes
    ----------
    a, b : (2,) arrays, m
        Closest points of the two obstacles (the gate).
    center : (2,) array, m
    u : (2,) array
        Unit crossing direction (normal to the gate).
    n : (2,) array
        Unit direction along the gate, ``u`` rotated by +90 degrees.
    width : float, m
        Free width ``||b - a||`` (wall to wall).
    half_length : float, m
        Half the depth of the passage along ``u``.
    """

    def __init__(self, a, b, half_length: float):
        self.a = np.asarray(a, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self.center = 0.5 * (self.a + self.b)
        g = self.b - self.a
        self.width = float(np.hypot(*g))
        self.n = g / self.width
        self.u = np.array([self.n[1], -self.n[0]])
        self.half_length = float(half_length)

    def __repr__(self) -> str:
        c = np.round(self.center, 3).tolist()
        return f"Passage(center={c}, width={self.width:.3g}, half_length={self.half_length:.3g})"


def _polygon_gap(p: np.ndarray, q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Distance between two disjoint convex polygons and a pair of closest points (vertex-to-edge)."""
    best = (np.inf, p[0], q[0])
    for s, t, flip in ((p, q, False), (q, p, True)):
        a, b = t, np.roll(t, -1, axis=0)  # edges of t
        d = _point_segment_distance(s[:, None, :], a[None], b[None])  # (|s|, |t|)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[i, j] < best[0]:
            e = b[j] - a[j]
            ll = float(e @ e)
            tt = 0.0 if ll == 0 else float(np.clip((s[i] - a[j]) @ e / ll, 0.0, 1.0))
            foot = a[j] + tt * e
            best = (float(d[i, j]), foot, s[i]) if flip else (float(d[i, j]), s[i], foot)
    return best


def find_passages(obstacles, margin: float, width: float, walls=None) -> list[Passage]:
    """One-lane passages between pairs of obstacles, and between an obstacle and a wall.

    Parameters
    ----------
    obstacles : sequence of (E, 2) convex polygons, m
    margin : float, m
        Erosion of the free space (``r_s``).
    width : float, m
        Gaps whose eroded width ``w - 2 margin`` is below this are one lane.
    walls : (V, 2) array, m, optional
        A convex workspace polygon: each of its edges is a wall (a segment
        treated like an obstacle; only gaps between an obstacle and a wall
        count, two walls always meet at a corner).

    Returns
    -------
    list of Passage
    """
    obs = [np.asarray(o, dtype=float) for o in obstacles]
    n_obs = len(obs)
    if walls is not None:
        poly = np.asarray(walls, dtype=float)
        obs += [np.array([poly[k], poly[(k + 1) % len(poly)]]) for k in range(len(poly))]
    out: list[Passage] = []
    if not n_obs:
        return out
    # The gap between two polygons is at least the gap between their bounding boxes: pairs whose boxes
    # are one lane plus both margins apart (and a micrometre, for rounding) need no exact distance.
    lo = np.array([o.min(axis=0) for o in obs])
    hi = np.array([o.max(axis=0) for o in obs])
    box_gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo[None] - hi[:, None], lo[:, None] - hi[None])), axis=2)
    near = box_gap < 2 * margin + width + 1e-6
    for i in range(n_obs):
        for j in range(i + 1, len(obs)):
            if not near[i, j]:
                continue
            w, a, b = _polygon_gap(obs[i], obs[j])
            if not (w > 2 * margin and w - 2 * margin < width):
                continue
            p = Passage(a, b, 0.0)
            # depth: overlap of the two obstacles' extents along u
            si, sj = (obs[i] - p.center) @ p.u, (obs[j] - p.center) @ p.u
            lo, hi = max(si.min(), sj.min()), min(si.max(), sj.max())
            p.half_length = max(0.0, 0.5 * (hi - lo))
            p.center = p.center + 0.5 * (hi + lo) * p.u if hi > lo else p.center
            out.append(p)
    return out


def _extent(poly: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Smallest and largest ``x . d`` over the vertices ``poly (V, 2)``."""
    s = np.asarray(poly, dtype=float) @ d
    return float(s.min()), float(s.max())


def _min_width(poly: np.ndarray) -> float:
    """Smallest width of a convex polygon (over its edge normals), m."""
    e = np.roll(poly, -1, axis=0) - poly
    ln = np.hypot(e[:, 0], e[:, 1])
    keep = ln > 0
    nrm = np.column_stack([-e[keep, 1], e[keep, 0]]) / ln[keep, None]
    s = poly @ nrm.T  # (V, E)
    return float((s.max(axis=0) - s.min(axis=0)).min()) if len(nrm) else 0.0


def _inside_any(points: np.ndarray, polys) -> np.ndarray:
    """(P,) bool: point inside some convex CCW polygon of ``polys`` (boundary included)."""
    out = np.zeros(len(points), dtype=bool)
    for poly in polys:
        e = np.roll(poly, -1, axis=0) - poly
        w = points[:, None, :] - poly[None]
        cr = e[None, :, 0] * w[..., 1] - e[None, :, 1] * w[..., 0]
        out |= (cr >= -1e-12 * (1 + np.hypot(e[:, 0], e[:, 1]))[None]).all(axis=1)
    return out


def _gate(center: np.ndarray, u: np.ndarray, width: float, half_length: float) -> Passage:
    """The passage through ``center`` crossed along unit ``u``, ``width`` across it."""
    n = np.array([-u[1], u[0]])  # Passage derives u as n turned by -90 degrees
    return Passage(center - 0.5 * width * n, center + 0.5 * width * n, half_length)


def find_region_passages(ws, width: float, samples: int = 256) -> list[Passage]:
    """One-lane passages of a union of convex regions: narrow regions and narrow overlaps.

    Parameters
    ----------
    ws : Workspace
        Regions, their eroded copies and the margin (``r_s``).
    width : float, m
        A region or overlap whose free width ``w`` leaves ``w - 2 margin``
        below this (and above 0: a centre fits) is one lane.
    samples : int
        Points along a narrow region's axis that locate the stretch covered
        by no other region.

    Returns
    -------
    list of Passage
    """
    m = float(ws.margin)
    regs = [np.asarray(r, dtype=float) for r in ws.regions]
    edges, portals = region_graph(ws)
    nbrs: list[list[int]] = [[] for _ in regs]
    for e, (a, b) in enumerate(edges):
        nbrs[a].append(e)
        nbrs[b].append(e)

    def one_lane(w: float) -> bool:
        return w > 2 * m and w - 2 * m < width

    narrow = [one_lane(_min_width(r)) for r in regs]
    out = []
    for k, r in enumerate(regs):
        if not narrow[k] or len(nbrs[k]) != 2:
            continue  # wide, a dead end or a junction
        p0, p1 = portals[nbrs[k][0]], portals[nbrs[k][1]]
        d = p1 - p0
        if np.hypot(*d) <= 0:
            continue
        u = d / np.hypot(*d)
        n = np.array([-u[1], u[0]])
        lo, hi = _extent(r, n)
        if not one_lane(hi - lo):
            continue
        c0 = 0.5 * (p0 + p1)
        c0 = c0 + (0.5 * (lo + hi) - c0 @ n) * n  # the middle across
        t0, t1 = _extent(r - c0, u)
        t = np.linspace(t0, t1, samples)
        free = ~_inside_any(c0 + t[:, None] * u, [q for j, q in enumerate(regs) if j != k])
        if not free.any():
            continue
        a, b = t[free].min(), t[free].max()
        out.append(_gate(c0 + 0.5 * (a + b) * u, u, hi - lo, 0.5 * (b - a)))
    for e, (a, b) in enumerate(edges):
        if narrow[a] or narrow[b]:
            continue  # a narrow region's own passage covers its mouths
        d = _centroid(ws.free_regions[b]) - _centroid(ws.free_regions[a])
        if np.hypot(*d) <= 0:
            continue
        u = d / np.hypot(*d)
        n = np.array([-u[1], u[0]])
        ov = intersect_convex(regs[a], regs[b])
        if not len(ov):
            continue
        lo, hi = _extent(ov, n)
        if not one_lane(hi - lo):
            continue
        s0, s1 = _extent(intersect_convex(ws.free_regions[a], ws.free_regions[b]) - portals[e], u)
        out.append(_gate(portals[e], u, hi - lo, max(-s0, s1, 0.0)))
    return out


def find_all_passages(ws, width: float, walls=None) -> list[Passage]:
    """Every one-lane passage of a workspace: between obstacles, obstacle and wall, and in the region graph.

    Parameters
    ----------
    ws : Workspace
    width : float, m
        See :func:`find_passages`.
    walls : (V, 2) array, m, optional
        A convex workspace polygon (scenes given by ``workspace`` and obstacles).

    Returns
    -------
    list of Passage
    """
    out = []
    if len(ws.obstacles) >= (2 if walls is None else 1):
        out += find_passages(ws.obstacles, ws.margin, width, walls=walls)
    if walls is None and ws.n_regions > 1:
        out += find_region_passages(ws, width)
    return out


def _crosses(p0: np.ndarray, p1: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether segments ``p0 -> p1`` (..., 2) properly cross the segment ``a -> b``."""

    def orient(x, y, z):
        return (y[..., 0] - x[..., 0]) * (z[..., 1] - x[..., 1]) - (y[..., 1] - x[..., 1]) * (z[..., 0] - x[..., 0])

    o1, o2 = orient(a, b, p0), orient(a, b, p1)
    o3, o4 = orient(p0, p1, a), orient(p0, p1, b)
    # half-open in the gate's line (a vertex on it belongs to the side it leaves towards): a route
    # through a portal on the gate (region-overlap passages) crosses it exactly once
    return ((o1 < 0) != (o2 < 0)) & (o3 * o4 <= 0)


class PassageRule:
    """Direction tokens for the one-lane passages of a scenario.

    Parameters
    ----------
    passages : list of Passage
    n_robots : int
    unit : float, m
        ``r_s``; ``approach``, ``park``, ``exit`` are in this unit.
    step : float, m
        ``max_speed * dt``.
    approach, park, exit : float, units of r_s
        Request distance before the mouth, how far back (and aside) waiting
        robots park, and how far beyond the far mouth an admitted robot is released.
    free : callable, optional
        ``free(points (K, 2)) -> (K,) bool``: where a centre may park.
    queue : bool
        Single-file queues, staging points and first-come turns (module docstring).
    stage, side : float, units of r_s
        Staging point before the mouth; queue file beyond the exit strip's edge.
    gap : float, units of ``step``
        Gap beyond ``2 r_s`` between queue slots.
    batch : int
        Most robots per turn while the other side waits (0: no cap).
    deck : bool
        No-file mode: the waiter of each side nearest the deck waits on it, beside the exit strip at the
        mouth (:meth:`_make_deck`), the next one in the hole right behind it (:meth:`_slots_behind_deck`);
        the waiter nearest the staging point is admitted, and an admitted robot with a waiter ahead of it
        in its way hands its admission over (:meth:`_hand_over`).
    patience : int, optional
        Updates a waiting or staging robot counts as holding without activity of its passage (an
        admission, a release, an admitted robot moving) or, staging, of its own (:attr:`holding`).
        None: no limit.
    goal_slots : bool
        Goals inside a lane (:mod:`.goal_slots`): a robot whose route ends in a passage's lane uses it until
        parked there; a non-admitted robot in the lane that does not use it occupies it; a robot parked in
        the lane with a mover behind it leaves on the mover's far side and comes back after it.
    slot_width : float, units of r_s
        Goal slots apply to passages whose free width is below ``slot_width r_s + step`` (two robots abreast
        need ``4 r_s``: below it, or at it, neither can pass the other).
    slot_reach : float, units of r_s
        A slot lane reaches this far beyond each mouth (goals, residents and occupants in it).
    lane_order : bool
        Several goals in one slot lane (:mod:`.aisle_order`, with ``goal_slots``): a robot bound for a
        shallower goal waits for a deeper-goal robot entering from its mouth; a resident in the way of a
        deeper-goal robot waiting at a mouth leaves through that mouth, and no robot of that direction is
        admitted while it is still in the lane.
    route_order : bool
        A robot within the request boxes of several passages requests only the one whose gate its route
        crosses first (:mod:`.aisle_route_order`).
    file_admission : bool
        One-way traffic through a passage ``6 r_s`` wide (the one-lane bound, to rounding) is admitted as a
        whole file, not one robot at a time (:mod:`.passage_admission`; off by default: measured faster
        through a funnel, slower through a door in a flat wall).
    """

    def __init__(
        self,
        passages,
        n_robots: int,
        unit: float,
        step: float,
        approach=8.0,
        park=3.0,
        exit=2.0,
        free=None,
        queue: bool = False,
        stage=1.5,
        gap=1.0,
        side=2.0,
        batch: int = 0,
        deck: bool = False,
        patience: int | None = None,
        goal_slots: bool = False,
        slot_width: float = 4.0,
        slot_reach: float = 1.0,
        lane_order: bool = False,
        route_order: bool = False,
        queue_sight: bool = False,
        file_admission: bool = False,
    ):
        self.passages = list(passages)
        # a one-way file through a passage two robots wide is admitted at once (.passage_admission)
        self.file_admission = bool(file_admission)
        self._abreast = abreast_width(unit)
        # per passage and direction (+1, -1): the approach narrows to the mouth, a whole file goes at once there
        self._narrow = np.array(
            [[p.width >= self._abreast and narrow_approach(p.center, p.u, p.n, p.width, p.half_length, d, unit, step,
              free) for d in (1, -1)] for p in self.passages], dtype=bool).reshape(-1, 2)  # fmt: skip
        self.goal_slots = bool(goal_slots)
        # several goals in one lane (navigation.aisle_order): who evicted each robot last (-1 none), the
        # route entry points, parked and moved robots of the current update
        self.lane_order = bool(lane_order)
        self.route_order = bool(route_order)
        self.queue_sight = bool(queue_sight)  # queue files in sight of the approach (.passage_queue)
        self._evicted_by = np.full(n_robots, -1, dtype=np.int64)
        self._entry_pts = np.zeros((n_robots, 2))
        self._parked = np.zeros(n_robots, dtype=bool)
        self._moved = np.zeros(n_robots, dtype=bool)
        self._held_for = np.full(n_robots, -1, dtype=np.int64)  # the lane each robot waits for a deeper one in
        self._order_evicted = np.zeros(n_robots, dtype=bool)  # evicted by the lane order (not the resident rule)
        self._ahead = np.zeros((n_robots, 2))  # each robot's next waypoint (.lane_occupants)
        # goal slots apply to lanes no two robots can share abreast: free width below slot_width r_s + step
        self._slot_lane = np.array([p.width < slot_width * unit + step for p in self.passages], dtype=bool)
        # how far a lane reaches beyond each mouth
        self._lane_reach = float(slot_reach) * float(unit)
        # goal slots (navigation.goal_slots): the passage each robot left its goal in for a mover, -1 none
        self.evicted = np.full(n_robots, -1, dtype=np.int64)
        P = len(self.passages)
        self.unit = float(unit)
        self.step = float(step)
        self._approach = approach * unit + 2 * step
        self._exit = exit * unit + step
        self.queue = bool(queue)
        self.token = np.zeros(P, dtype=np.int64)  # +1 / -1 direction, 0 free
        self.last_served = np.zeros(P, dtype=np.int64)
        self.admitted = np.full(n_robots, -1, dtype=np.int64)  # passage index, -1 none
        self.direction = np.zeros(n_robots, dtype=np.int64)
        self.waiting = np.full(n_robots, -1, dtype=np.int64)
        self.slot = np.full((n_robots, 2), np.nan)
        # queue mode: the step each robot joined its queue (FIFO order) and whether an admitted robot
        # has reached the staging point on the axis (until then it aims there, not at its route)
        self.joined = np.full(n_robots, np.iinfo(np.int64).max, dtype=np.int64)
        self.staged = np.zeros(n_robots, dtype=bool)
        self.turn = np.zeros(P, dtype=np.int64)  # robots admitted in the current turn
        self._batch_size = int(batch)
        self._clock = 0
        self._free = free  # free-space test of points (None: everywhere free)
        self._positions: np.ndarray | None = None  # where the last update left the robots
        self._stage = np.array([self._make_stages(p, stage * unit, free) for p in self.passages]).reshape(P, 2, 2)
        # per passage and direction (+1, -1): the mouth's approach has room for a file in sight of it
        # (.passage_queue.has_room; those get the sight layout and nearest-waiter admission)
        self._sight = np.zeros((P, 2), dtype=bool)
        if self.queue:
            self._slots = [
                self._make_queue(q, p, park * unit, gap * step, side * unit, free, self._stage[q])
                for q, p in enumerate(self.passages)
            ]
        else:
            self._slots = [self._make_slots(p, park * unit, free) for p in self.passages]
        # no-file mode: the head waiter of each side waits on deck, right at the mouth beside the exit strip
        self._deck = [self._make_deck(p, free) for p in self.passages] if deck and not self.queue else None
        if self._deck is not None:
            self._slots = [
                self._slots_behind_deck(p, sl, dk, free) for p, sl, dk in zip(self.passages, self._slots, self._deck)
            ]
        self._deck_clear = np.ones((P, 2), dtype=bool)  # per direction +1, -1
        self._geom: tuple[np.ndarray, ...] | None = None  # stacked centres, u, n, half lengths, widths
        self._ends: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 2)), np.zeros((0, 2)))  # gate ends a, b
        # first-come turns count robots that queued within a switch of the other side's first waiter as
        # no later: a switch costs the time the last passer needs to clear the far mouth and the other
        # side's head to reach the near one, (2 half_length + exit + park) / step steps (queue files: 0)
        clear = np.array([2 * p.half_length for p in self.passages]) + self._exit + max(park * unit, 3 * unit + step)
        self._window = np.zeros(P, dtype=np.int64) if self.queue else ceil_ties_up(clear / self.step)
        self.admissions = 0
        # waiting and staging count as holding (parked on purpose, not stalled) only while the wait goes
        # somewhere: the passage admitted, released or moved an admitted robot, or the staging robot itself
        # moved, within ``patience`` steps (None: always). Past that the stuck detector sees the robot.
        self.patience = None if patience is None else int(patience)
        self._passage_active = np.zeros(P, dtype=np.int64)  # last update step with activity, per passage
        self._robot_active = np.zeros(n_robots, dtype=np.int64)  # last update step an admitted robot moved

    def _make_slots(self, p: Passage, back: float, free) -> dict:
        """Parking slots per direction, best first: to the right of the mouth, at least ``back`` back.

        The first row keeps a lane along the wall around the mouth: a robot leaving a slot further out
        for the mouth passes between the wall (``r_s`` margin) and a parked robot (``2 r_s``) with a
        step to spare, so the row is at least ``3 r_s + step`` from the mouth.
        """
        u = self.unit
        back = max(back, 3 * u + self.step)
        out = {}
        for d in (1, -1):
            mouth = p.center - d * (p.half_length + back) * p.u
            right = -d * p.n
            cand = []
            for side in (1, -1):  # right of the approaching robot first, then left
                for row in range(4):
                    for col in range(4):
                        lat = p.width / 2 + 2 * u + 2.5 * u * col
                        point = mouth - d * 2.5 * u * row * p.u + side * lat * right
                        cand.append((side < 0, row + col, row, tuple(point)))
            pts = np.array([c[3] for c in sorted(cand)])
            if free is not None:
                pts = pts[free(pts)]
            out[d] = pts if len(pts) else mouth[None]
        return out

    def _make_deck(self, p: Passage, free) -> dict:
        """The on-deck point per direction (None where not free): ``l = w / 2 + r_s + step / 2`` to the right
        of the axis, beside the exit strip (robots leaving along the axis, within ``w / 2 - r_s / 2``, pass
        it ``2 r_s`` apart), and ``b`` back from the mouth, the least that keeps the straight way from the
        deck to the mouth's centre ``r_s`` off the door's corner, ``b = r_s l / sqrt((w / 2)^2 - r_s^2)``
        (at least ``r_s + step / 2``, at most the first parking row, ``3 r_s + step``).
        """
        u, h = self.unit, 0.5 * self.step
        out = {}
        for d in (1, -1):
            lat = p.width / 2 + u + h
            half = p.width / 2
            b = u * lat / np.sqrt(half**2 - u**2) if half > u else np.inf
            b = float(np.clip(b, u + h, 3 * u + self.step))
            pt = p.center - d * (p.half_length + b) * p.u - d * lat * p.n
            # ``free`` keeps 2 r_s from walls; the deck is r_s + step / 2 from the door's own wall faces,
            # so test the point r_s further back and out (room there: no other wall within r_s)
            probe = pt - d * u * (p.u + p.n)
            out[d] = pt if free is None or free(probe[None])[0] else None
        return out

    def _slots_behind_deck(self, p: Passage, slots: dict, deck: dict, free) -> dict:
        """Parking slots per direction for on-deck mode: the next waiter *in the hole*, ``2 r_s + step``
        straight behind the deck (along the approach, at the deck's lateral offset), then the grid slots
        ``2 r_s + step`` clear of both (a robot parked in a slot that overlaps the deck can never reach it
        and ends up in the exit strip or in the way to the mouth).
        """
        gap = 2 * self.unit + self.step
        out = {}
        for d in (1, -1):
            pts = slots[d]
            if deck[d] is None:
                out[d] = pts
                continue
            spots = [deck[d]]
            hole = deck[d] - d * gap * p.u
            if free is None or free(hole[None])[0]:
                spots.append(hole)
            keep = np.ones(len(pts), dtype=bool)
            for q in spots:
                keep &= np.hypot(*(pts - q).T) >= gap
            out[d] = np.concatenate([np.array(spots[1:]).reshape(-1, 2), pts[keep]])
            if not len(out[d]):
                out[d] = pts
        return out

    def _make_stages(self, p: Passage, back: float, free) -> np.ndarray:
        """(2, 2) staging points for directions +1, -1: on the axis ``back`` before the mouth (the mouth
        if that is not free), m."""
        out = []
        for d in (1, -1):
            mouth = p.center - d * p.half_length * p.u
            pt = mouth - d * back * p.u
            out.append(pt if free is None or free(pt[None])[0] else mouth)
        return np.array(out)

    def _make_queue(self, q: int, p: Passage, back: float, gap: float, side: float, free, stages=None) -> dict:
        """Queue slots per direction, head first. With ``queue_sight``, a mouth whose approach has room for a
        file (:func:`.passage_queue.has_room`: a room, not a corridor) gets the files of
        :func:`.passage_queue.queue_file` (``w / 2 + side`` and further to the right of the axis, then the
        left, the first slots ``max(back, 4 r_s + step)`` behind the mouth, each file ending at its first slot
        out of sight of the approach) and ``self._sight[q]`` is set for it; every other mouth gets the plain
        file (:meth:`_plain_queue`). ``stages (2, 2)``: the staging points of directions +1, -1.
        """
        from .passage_queue import has_room, queue_file

        out = self._plain_queue(p, back, gap, side, free)
        if not self.queue_sight:
            return out
        for k, d in enumerate((1, -1)):
            stage = p.center - d * p.half_length * p.u if stages is None else stages[k]
            pts = queue_file(p.center, p.u, p.n, p.width, p.half_length, d, self.unit, self.step, back, gap, side,
                             stage, free)  # fmt: skip
            if has_room(pts):
                out[d] = pts
                self._sight[q, k] = True
        return out

    def _plain_queue(self, p: Passage, back: float, gap: float, side: float, free) -> dict:
        """Queue slots per direction, head first, without the sight test: a single file along the approach.

        Slot ``i`` is ``back + i (2 r_s + gap)`` behind the mouth and ``w / 2 + side`` to the right of
        the axis (for the approaching robot), clear of the exit strip; a file that leaves the free
        space continues in a second file ``2 r_s + gap`` further out, then on the left.
        """
        pitch = 2 * self.unit + gap
        out = {}
        for d in (1, -1):
            mouth = p.center - d * (p.half_length + back) * p.u
            right = -d * p.n
            pts = []
            for sgn in (1, -1):
                for col in range(3):
                    lat = p.width / 2 + side + pitch * col
                    rows = mouth[None] - d * pitch * np.arange(16)[:, None] * p.u + sgn * lat * right
                    pts.append(rows[free(rows)] if free is not None else rows)
            cat = np.concatenate(pts)
            out[d] = cat if len(cat) else mouth[None]
        return out

    def update(self, positions: np.ndarray, wp: np.ndarray, leg: np.ndarray) -> None:
        """Requests, releases and token passes after a step.

        Parameters
        ----------
        positions : (N, 2) array, m
        wp : (N, m, 2) array, m
            Each robot's padded waypoint table (last repeated).
        leg : (N,) int array
            Index of each robot's current waypoint.
        """
        x = np.asarray(positions, dtype=float)
        if self._positions is not None and self._positions.shape == x.shape:
            moved = np.hypot(*(x - self._positions).T) > 0.1 * self.step
        else:
            moved = np.ones(len(x), dtype=bool)
        mover = (self.admitted >= 0) & moved
        self._robot_active[mover] = self._clock
        self._passage_active[np.unique(self.admitted[mover])] = self._clock
        self._positions = x
        m = wp.shape[1]
        k = np.arange(m)[None, :]
        # remaining route: x -> wp[leg], wp[j] -> wp[j + 1] for j >= leg
        here = (k == leg[:, None])[..., None]
        start = np.where(here, x[:, None, :], np.roll(np.asarray(wp, dtype=float), 1, axis=1))
        live = k >= leg[:, None]
        # a robot at the end of its route (parked at its goal) passes nothing: admitted and off its route, it
        # is released where it stands, even inside the passage (else a goal in a dead-end aisle holds the
        # token for ever and the other side waits for ever; the navigator's give-way moves a parked robot)
        parked = np.hypot(*(x - np.asarray(wp, dtype=float)[:, -1]).T) <= self.step
        goal = np.asarray(wp, dtype=float)[:, -1]
        if self.goal_slots and self.lane_order:
            self._entry_pts = route_entry_points(x, wp, leg)
            self._ahead = next_waypoints(wp, leg)
            self._parked, self._moved = parked, moved
        visit, uses_of = self._active(x, start, np.asarray(wp), live)
        if self.goal_slots:
            visit, uses_of = self._goal_uses(x, goal, visit, uses_of)
        first_req = self._first_requests(x, start, np.asarray(wp, dtype=float), live, visit, uses_of)
        for q, uses in zip(visit.tolist(), uses_of):
            p = self.passages[q]
            s = (x - p.center) @ p.u
            if self.goal_slots:
                uses = uses | (self.evicted == q)  # out of the lane for a mover: it waits to come back
            # the approach and exit tests look across the axis too, not along u alone (else a robot 20 m off to
            # the side of a passage its route reaches later requests it now, and one leaving sideways is never
            # released): ``dist`` to the passage's box (depth 2 half_length along u, width w across)
            lateral = np.maximum(np.abs((x - p.center) @ p.n) - 0.5 * p.width, 0.0)
            dist = np.hypot(np.maximum(np.abs(s) - p.half_length, 0.0), lateral)
            if self._deck is not None:
                # a waiter parked beside the mouth can see its straight route to the goal pass just outside the
                # gate (through the door's corner): it still uses the passage while that route crosses the
                # gate's line within the parking area, ``approach`` either side (else it drops its place,
                # walks for the door, finds it taken and queues again, step after step)
                rows = np.flatnonzero(self.waiting == q)  # only waiters use the wider gate
                if len(rows):
                    ga, gb = p.a - self._approach * p.n, p.b + self._approach * p.n
                    uses[rows] |= (_crosses(start[rows], wp[rows], ga, gb) & live[rows]).any(axis=1)
            # release admitted robots beyond the far mouth (or no longer using it and outside)
            mine = self.admitted == q
            out = dist > self._exit
            done = mine & ((self.direction * s > p.half_length + self._exit) | (~uses & (out | parked)))
            self.admitted[done] = -1
            if done.any():
                self._passage_active[q] = self._clock
            mine &= ~done
            self._mark_staged(q, p, x, s, mine)
            swapped = self._hand_over(q, x, mine, np.asarray(uses))
            mine = self.admitted == q
            # requests
            # along the axis as far as ``approach``; across it twice that (robots spread over a room join the
            # queue of its door in time), not from the next corridor over and beyond
            box = (np.abs(s) <= (p.half_length + self._approach) * (1 + LENGTH_RTOL)) & (lateral <= 2 * self._approach)
            near = uses & box
            d = np.where(s < 0, 1, -1)
            held_back = lane_users = None
            exiting = against = None
            if self.goal_slots and self._slot_lane[q]:
                lane_users, held_back, exiting, against = self._goal_slots(q, p, x, s, d, near, goal)
                if against is not None and against.any():
                    mine = self.admitted == q  # admissions taken back (.lane_occupants): they request again
                uses = uses | (self.evicted == q)
                near = uses & box
            near &= self.admitted < 0
            # one request at a time: a robot waiting for another passage (the one its route met first this
            # step, or one it queues at) is not admitted here meanwhile (else it drives through that
            # passage, waiting for it, on this one's token and meets a robot admitted there the other way)
            near &= (self.waiting < 0) | (self.waiting == q)
            if first_req is not None:  # requests in route order: the passage its route meets first (.aisle_route_order)
                near &= (first_req < 0) | (first_req == q) | (self.evicted == q)
            self.direction[near] = d[near]
            req = near | ((self.waiting == q) & uses & (self.admitted < 0))
            self.waiting[(self.waiting == q) & ~uses] = -1
            req_all = req
            if held_back is not None:  # evicted robots with a mover still behind them wait, requesting nothing
                req = req & ~held_back
            waiting_dirs = set(np.unique(d[req]).tolist())
            occupied = mine.any() or bool(lane_users)
            t = self.token[q]
            # queue mode, first come first served across the sides: the token's side keeps the turn for
            # the robots that queued no later than the other side's first waiter (at most ``batch`` a turn)
            early = np.zeros_like(req)
            if t:
                other = req & (d == -t) & (self.waiting == q)
                first = self.joined[other].min() + self._window[q] if other.any() else np.iinfo(np.int64).max
                early = req & (d == t) & (self.waiting == q) & (self.joined <= first)
                if self._batch_size and self.turn[q] >= self._batch_size:
                    early[:] = False
            if not occupied and waiting_dirs and not early.any():
                if len(waiting_dirs) == 2:
                    self.token[q] = -self.last_served[q] if self.last_served[q] else 1
                else:
                    self.token[q] = waiting_dirs.pop()
            elif not occupied and not early.any():
                self.token[q] = 0
            if self.token[q] != t:
                self.turn[q] = 0
            t = self.token[q]
            other_waits = bool((req & (d == -t)).any())
            grant = req & (d == t) & (not occupied or not other_waits or early)
            if exiting is not None:
                # robots evicted from the lane leave it before they are admitted back, and while one of them is
                # still in it on its way out of a mouth, no robot enters through that mouth
                grant &= ~exiting
                if (exiting & (self.direction == t)).any():
                    grant[:] = False
            if against is not None and t and against[(1 - t) // 2]:
                grant[:] = False  # an occupant inside heads against direction t (.lane_occupants)
            if grant.any():
                # one-way traffic through a passage two robots wide: the whole file (.passage_admission)
                file = file_grant(
                    p.width, self._abreast, grant, other_waits, bool((mine & (self.direction == -t)).any())
                )
                whole = self.file_admission or self._narrow[q, (1 - t) // 2]  # a funnel: always
                grant = self._head(q, p, x, s, grant, mine) | (file if whole else False)
            if grant.any():
                self.admitted[grant] = q
                self.staged[grant] = False
                self.turn[q] += int(grant.sum())
                self.last_served[q] = t
                self.admissions += int(grant.sum())
                self._passage_active[q] = self._clock
                self._robot_active[grant] = self._clock
            wait = req_all & ~grant
            self.waiting[grant] = -1
            self.evicted[grant] = -1
            self._order_evicted[grant] = False
            new = wait & (self.waiting != q)
            self.waiting[wait] = q
            self.joined[new] = self._clock
            if self.queue:
                for side in (1, -1):
                    w = np.flatnonzero(wait & (d == side))
                    if len(w):  # FIFO; robots that joined in one step: nearest the mouth first
                        order = w[np.lexsort((in_quanta(np.abs(s[w]), length_quantum(self.step)), self.joined[w]))]
                        slots = self._slots[q][side]
                        self.slot[order] = slots[np.minimum(np.arange(len(order)), len(slots) - 1)]
            # parking slots: the waiters of each side, nearest the mouth first
            # a deck is clear once no admitted robot still on its way into line is within 2 r_s + step of it
            # (the previous head has left it: the next one moving up does not block its way to the mouth)
            clear = self._decks_clear(q, x)
            moved = swapped or new.any() or (wait.any() and grant.any()) or (clear != self._deck_clear[q]).any()
            if not self.queue and moved:
                self._deck_clear[q] = clear
                for side in (1, -1):
                    w = np.flatnonzero(wait & (d == side))
                    if len(w):
                        slots = self._slots[q][side]
                        deck = None if self._deck is None else self._deck[q][side]
                        if deck is not None and clear[(1 - side) // 2]:  # the waiter nearest the deck moves up
                            head = w[np.argmin(np.hypot(*(x[w] - deck).T))]
                            self.slot[head] = deck
                            w = w[w != head]
                        order = w[np.argsort(in_quanta(np.abs(s[w]), length_quantum(self.step)), kind="stable")]
                        self.slot[order] = slots[np.minimum(np.arange(len(order)), len(slots) - 1)]
        self.waiting[self.admitted >= 0] = -1
        self.evicted[self.waiting < 0] = -1
        self._held_for[self.waiting < 0] = -1
        self._order_evicted[self.evicted < 0] = False
        self.slot[self.waiting < 0] = np.nan
        self.joined[self.waiting < 0] = np.iinfo(np.int64).max
        self._clock += 1

    def _active(self, x: np.ndarray, start: np.ndarray, wp: np.ndarray, live: np.ndarray):
        """The passages :meth:`update` must visit, in order, and their ``uses``; the others are set idle here.

        A passage with no admitted or waiting robot and no robot within its request box (``approach``
        along the axis beyond the mouth, ``2 approach`` across beyond the free width, plus a step) whose
        remaining route crosses its gate can only go idle: no request, release or admission, so its token
        returns to 0 (its turn count with it) and both decks are clear. That is what the loop body does for
        it; here it costs one array test over all passages instead of a Python pass over each (a maze has
        hundreds). The route tests use the same arithmetic as the per-passage test (identical decisions).

        Parameters
        ----------
        x : (N, 2) array, m
        start, wp : (N, m, 2) arrays, m
            Start and end of each robot's route segments.
        live : (N, m) bool array
            Segments still ahead of the robot.

        Returns
        -------
        visit : (V,) int array
            Passage indices, increasing.
        uses : (V, N) bool array
            Whether each robot's remaining route crosses the gate of ``visit[j]``, for the robots in its box,
            admitted to it or waiting at it (False for the others: the rule does not read them).
        """
        P, N = len(self.passages), len(x)
        if not P:
            return np.zeros(0, dtype=np.int64), np.zeros((0, N), dtype=bool)
        if self._geom is None:
            self._geom = (
                np.array([p.center for p in self.passages]),
                np.array([p.u for p in self.passages]),
                np.array([p.n for p in self.passages]),
                np.array([p.half_length for p in self.passages]),
                np.array([p.width for p in self.passages]),
            )
            self._ends = (np.array([p.a for p in self.passages]), np.array([p.b for p in self.passages]))
        c, u, n, hl, w = self._geom
        rel = x[None, :, :] - c[:, None, :]  # (P, N, 2)
        s = np.abs(np.einsum("pnk,pk->pn", rel, u))
        lateral = np.abs(np.einsum("pnk,pk->pn", rel, n)) - 0.5 * w[:, None]
        slack = self.step  # a conservative box: an extra passage visited runs the exact rule
        box = (s <= hl[:, None] + self._approach + slack) & (lateral <= 2 * self._approach + slack)
        # the rule reads ``uses`` of robot i at passage q only where i is in q's box or admitted to or
        # waiting at q: the route tests run over those pairs alone
        held = np.zeros((P, N), dtype=bool)
        for state in (self.admitted, self.waiting):
            i = np.flatnonzero(state >= 0)
            held[state[i], i] = True
        pq, pi = np.nonzero(box | held)
        hit = _crosses(start[pi], wp[pi], self._ends[0][pq][:, None, :], self._ends[1][pq][:, None, :])
        pair_uses = (hit & live[pi]).any(axis=1)
        busy = np.zeros(P, dtype=bool)
        busy[pq[(pair_uses & box[pq, pi]) | held[pq, pi]]] = True
        self.turn[~busy & (self.token != 0)] = 0
        self.token[~busy] = 0
        self._deck_clear[~busy] = True
        visit = np.flatnonzero(busy)
        uses = np.zeros((P, N), dtype=bool)
        uses[pq, pi] = pair_uses
        return visit, uses[visit]

    def _first_requests(self, x, start, wp, live, visit, uses):
        """(N,) int, the slot lane each robot in several request boxes requests first (-1: any), or None.

        :func:`.aisle_route_order.first_requests` over the robots within the request boxes of two or more
        visited passages they use; a goal inside a lane the route crosses no gate of counts as its end. Only a
        slot lane (a passage two robots cannot share abreast) met first binds: the cross-aisle gaps of a
        warehouse map are several overlapping passages with separate tokens, and requesting only the first of
        them jams the cross aisle (measured on ``warehouse-n30-rs0.35-s0``: 10 robots held).
        """
        if not self.route_order or len(visit) < 2 or self._geom is None:
            return None
        cand = np.flatnonzero(uses.sum(axis=0) > 1)  # robots using two visited passages or more
        if not len(cand):
            return None
        c, u, n, hl, w = (g[visit] for g in self._geom)
        rel = x[cand][None, :, :] - c[:, None, :]  # (V, C, 2)
        s = np.abs(np.einsum("vnk,vk->vn", rel, u))
        lateral = np.abs(np.einsum("vnk,vk->vn", rel, n)) - 0.5 * w[:, None]
        near = (s <= hl[:, None] + self._approach) & (lateral <= 2 * self._approach) & uses[:, cand]
        keep = near.sum(axis=0) > 1
        rows, near = cand[keep], near[:, keep]
        if not len(rows):
            return None
        keys = crossing_keys(start[rows], wp[rows], live[rows], self._ends[0][visit], self._ends[1][visit])
        keys = np.where(np.isinf(keys) & near, float(wp.shape[1]), keys)
        out = np.full(len(x), -1, dtype=np.int64)
        got = first_requests(keys, near, visit)
        # only a one-lane aisle met first binds (overlapping gaps of a wider cross aisle keep visiting order),
        # and only a robot outside its mouths (one starting in the aisle past its gate keeps the old order: it occupies
        # the aisle until it is out, as a robot without its token)
        g = np.maximum(got, 0)
        c, u, n, hl, w = (a[g] for a in self._geom)
        rel = x[rows] - c
        inside = in_lane(np.einsum("kj,kj->k", rel, u), np.einsum("kj,kj->k", rel, n), hl, w, 0.0)
        out[rows] = np.where((got >= 0) & self._slot_lane[g] & ~inside, got, -1)
        return out

    def _goal_uses(self, x: np.ndarray, goal: np.ndarray, visit: np.ndarray, uses: np.ndarray):
        """``visit`` and ``uses`` of :meth:`_active` with goals in slot lanes (:func:`.goal_slots.goal_inside`).

        A robot outside a slot lane, within its request box, whose route ends in the lane uses the passage
        too, once its route crosses no gate of a visited passage first (it holds one admission at a time, and
        the passages on its way come first); a passage it uses so is visited.

        Returns
        -------
        visit : (V',) int array
            Passage indices, increasing.
        uses : (V', N) bool array
        """
        lanes = np.flatnonzero(self._slot_lane)
        if not len(lanes) or self._geom is None:
            return visit, uses
        c, u, n, hl, w = (a[lanes] for a in self._geom)
        rel = x[None, :, :] - c[:, None, :]  # (L, N, 2)
        s = np.abs(np.einsum("lnk,lk->ln", rel, u))
        lateral = np.abs(np.einsum("lnk,lk->ln", rel, n)) - 0.5 * w[:, None]
        slack = self.step
        box = (s <= hl[:, None] + self._approach + slack) & (lateral <= 2 * self._approach + slack)
        # (from outside the lane: one in it is there, or was pushed off its goal and is evicted or stays)
        inside = (s <= hl[:, None] + self._lane_reach) & (lateral <= 0)
        crossing = np.zeros(len(x), dtype=bool)  # (N,) robots crossing the gate of a visited passage
        crossing[np.nonzero(uses)[1]] = True
        lq, li = np.nonzero(box & ~inside & ~crossing[None, :])
        if not len(lq):
            return visit, uses
        ends = np.asarray(goal_inside(goal[li], c[lq], u[lq], n[lq], hl[lq], w[lq], self._lane_reach), dtype=bool)
        lq, li = lanes[lq[ends]], li[ends]
        if not len(lq):
            return visit, uses
        P = len(self.passages)
        full = np.zeros((P, len(x)), dtype=bool)
        full[visit] = uses
        full[lq, li] = True
        busy = np.zeros(P, dtype=bool)
        busy[visit] = True
        busy[lq] = True
        out = np.flatnonzero(busy)
        return out, full[out]

    def _goal_slots(self, q: int, p: Passage, x: np.ndarray, s: np.ndarray, d: np.ndarray, near, goal):
        """Goals inside the lane of ``q`` (:mod:`.goal_slots`): residents leave it for a mover.

        Residents (robots in the lane their goal is in, not waiting) with a mover behind them (:func:`.goal_slots.
        lane_evictions`) drop any token and become waiters of ``q`` in the direction away from the mover (their
        parking slot is on its far side); one driving in with ``q``'s token leaves only for a mover already in
        the lane. ``d`` is set to the stored direction of every robot evicted from ``q`` (it may stand on the
        gate).

        Returns
        -------
        occupied : bool
            A robot in the lane holding no token of ``q``, not waiting for it and not living there.
        held_back : (N,) bool array
            Evicted robots with a robot of the other direction still behind them (not admitted back yet);
            with ``lane_order``, also goal holders waiting for a deeper one (:func:`.aisle_order.
            deeper_first_holds`).
        exiting : (N,) bool array or None
            With ``lane_order``: robots the lane order evicted from ``q`` still in its lane (no other robot of their
            direction is admitted meanwhile).
        against : (2,) bool array or None
            With ``lane_order``, per direction of travel +1, -1: an occupant inside the passage heads the other way
            (:func:`.lane_occupants.against_occupants`); robots of that direction admitted to ``q`` and still outside
            the lane lose their admission here and none is admitted meanwhile.
        """
        lane = in_lane(s, (x - p.center) @ p.n, p.half_length, p.width, self._lane_reach)
        rel = goal - p.center
        home = in_lane(rel @ p.u, rel @ p.n, p.half_length, p.width, self._lane_reach)
        # residents: in the lane their goal is in (parked, pushed off the goal a little, or still driving in
        # with a token of this or an overlapping passage); movers: robots near that must cross the gate
        resident = lane & home & (self.waiting < 0)
        movers = near & (self.waiting != q) & ~resident
        # one driving in with q's token leaves only for a mover already in the lane (one meeting it there
        # with an overlapping passage's token); the others wait for q
        driving = resident & (self.admitted == q)
        # lane order (.aisle_order) for goals parked wholly inside the passage (r_s within its mouths): only
        # there can a parked robot block another goal of the same lane (a diagonal gap's box reaches the
        # two cells it joins, a door's holds one goal)
        deep = home & (np.abs(rel @ p.u) <= p.half_length - self.unit) if self.lane_order else home
        if self.lane_order:  # goal holders outside the lane evict no one out of the far mouth
            movers &= ~deep
        leave = lane_evictions(s, resident & ~driving, movers, self.unit)
        leave += lane_evictions(s, driving, movers & lane, self.unit)
        if self.lane_order:
            # residents in a deeper-goal arrival's way leave through its mouth; a goal holder driving in with a
            # parked robot in its way backs out through the mouth it came in
            near_leave, by = self._near_mouth(q, p, s, d, near, lane, deep, deep & resident & ~driving, rel @ p.u)
            near_leave += blocked_drivers(s, rel @ p.u, deep & driving, resident & ~driving, 2 * self.unit)
            take = (leave == 0) & (near_leave != 0)
            leave[take] = near_leave[take]
            self._evicted_by[take] = by[take]
            self._order_evicted[take] = True
        rows = np.flatnonzero(leave)
        if len(rows):  # they drop any token and request (and wait) below
            self.evicted[rows], self.direction[rows], self.admitted[rows] = q, leave[rows], -1
            self._passage_active[q] = self._clock
        ev = self.evicted == q
        d[ev] = self.direction[ev]
        # a robot in the lane holding no token of q (none, or one of an overlapping passage), not waiting
        # for q and not living there: q is occupied, no admission meanwhile
        occupant = lane & ~ev & ~resident & (self.admitted != q) & (self.waiting != q)
        held_back = still_behind(s, self.direction, ev, near & ~ev)
        exiting = against = None
        if self.lane_order:
            held_back |= self._deeper_first(q, p, s, d, near, lane, deep, rel @ p.u)
            exiting = ev & lane & self._order_evicted
            # an occupant more than a robot diameter inside the passage (it cannot step out of a mouth) heading
            # against admitted robots still outside the lane: they wait again (occupants driving through on the
            # token of an overlapping passage they are in keep the old rule)
            against = against_occupants(
                s, np.sign((self._ahead - x) @ p.u), occupant & ~self._in_own_passage(x), p.half_length - 2 * self.unit
            )
            if against.any():
                back = (self.admitted == q) & ~lane & against[(1 - self.direction) // 2]
                if back.any():
                    self.admitted[back] = -1
                    self._passage_active[q] = self._clock
        return bool(occupant.any()), held_back, exiting, against

    def _in_own_passage(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool, robots within the lane (``r_s`` beyond the mouths) of the passage they are admitted to."""
        out = np.zeros(len(x), dtype=bool)
        rows = np.flatnonzero(self.admitted >= 0)
        if not len(rows) or self._geom is None:
            return out
        c, u, n, hl, w = (g[self.admitted[rows]] for g in self._geom)
        rel = x[rows] - c
        s, lat = np.einsum("kj,kj->k", rel, u), np.einsum("kj,kj->k", rel, n)
        out[rows] = in_lane(s, lat, hl, w, self._lane_reach)
        return out

    def _near_mouth(self, q, p, s, d, near, lane, home, residents, s_goal):
        """``leave, by`` of :func:`.aisle_order.near_mouth_evictions` for lane ``q``: arrivals are goal holders
        in the request box, outside the lane, not admitted to ``q`` (evicted ones on their stored side)."""
        side = np.where(self.evicted == q, self.direction, d)
        arrivals = home & near & ~lane & (self.admitted != q)
        return near_mouth_evictions(s, s_goal, side, residents, arrivals, 2 * self.unit, self._evicted_by)

    def _deeper_first(self, q, p, s, d, near, lane, home, s_goal) -> np.ndarray:
        """(N,) bool, goal holders of lane ``q`` outside it that wait for a deeper one entering from their
        mouth (:func:`.aisle_order.deeper_first_holds`); robots in the request box enter from the side they
        are on, the others from their route's. A hold whose blocker moved counts as activity of ``q``."""
        s_entry = (self._entry_pts - p.center) @ p.u
        entry = entry_directions(s, s_entry, s_goal, p.half_length)
        here = near & ~lane
        entry[here] = d[here]
        held = deeper_first_holds(s, s_goal, entry, home, self._parked, 2 * self.unit)
        held &= ~lane & (self.admitted != q)
        self._held_for[self._held_for == q] = -1
        self._held_for[held] = q
        if held.any() and (self._moved & home & ~self._parked & ~held).any():
            self._passage_active[q] = self._clock
        return held

    def _hand_over(self, q: int, x: np.ndarray, mine: np.ndarray, uses: np.ndarray) -> bool:
        """On deck or in queue mode: an admitted robot not yet in line (not staged) hands its admission to
        a waiter of its side that is nearer the staging point (by more than a step) and within
        ``2 r_s + step`` of its way there; it takes the waiter's place in the queue. Returns whether it did
        (the waiters' slots need updating).

        Admission goes to the waiter nearest the staging point (on deck) or to the first come (a queue
        file), but waiters still walking to their slots, or parked in a one-robot-wide approach, can be
        between it and the mouth; the one in the way goes first instead of blocking.
        """
        if self._deck is None and not self.queue:
            return False
        moving = np.flatnonzero(mine & ~self.staged)
        if len(moving) != 1:
            return False
        a = int(moving[0])
        stage = self._stage[q, (1 - self.direction[a]) // 2]
        w = (self.waiting == q) & (self.direction == self.direction[a]) & uses & (self.admitted < 0)
        w = np.flatnonzero(w & (self._held_for != q))  # not to one waiting for a deeper goal (.aisle_order)
        if not len(w):
            return False
        ra = float(np.hypot(*(x[a] - stage)))
        rw = np.hypot(*(x[w] - stage).T)
        seg = stage - x[a]
        t = np.clip((x[w] - x[a]) @ seg / max(float(seg @ seg), 1e-12), 0.0, 1.0)
        off = np.hypot(*(x[w] - x[a] - t[:, None] * seg).T)
        ahead = (rw + self.step < ra) & (off < 2 * self.unit + self.step)
        if not ahead.any():
            return False
        b = int(w[ahead][np.argmin(rw[ahead])])
        self.admitted[a], self.waiting[a], self.joined[a] = -1, q, self.joined[b]
        self.admitted[b], self.waiting[b], self.staged[b] = q, -1, False
        self.slot[b] = np.nan
        return True

    def _decks_clear(self, q: int, x: np.ndarray) -> np.ndarray:
        """(2,) bool for directions +1, -1: no admitted robot of ``q`` not yet in line within ``2 r_s + step``
        of the deck."""
        out = np.ones(2, dtype=bool)
        if self._deck is None:
            return out
        moving = np.flatnonzero((self.admitted == q) & ~self.staged)
        for k, d in enumerate((1, -1)):
            deck = self._deck[q][d]
            if deck is not None and len(moving):
                out[k] = bool((np.hypot(*(x[moving] - deck).T) >= 2 * self.unit + self.step).all())
                # an admitted robot still behind the deck (further from the staging point) would find the
                # next head moved up into its way
                ahead = moving[self.direction[moving] == d]
                stage = self._stage[q, k]
                out[k] &= bool((np.hypot(*(x[ahead] - stage).T) < np.hypot(*(deck - stage))).all())
        return out

    def _head(self, q: int, p: Passage, x: np.ndarray, s: np.ndarray, grant: np.ndarray, mine: np.ndarray):
        """On deck and at queue files in sight (``self._sight``, the grant's direction): of the robots ``grant``
        may admit, only the one nearest the staging point, once every robot admitted before it has reached
        the staging point (one robot at a time leaves the file); otherwise the first come (ties: nearest the
        mouth), once every robot admitted before it has reached the staging point.

        Earlier releases: on deck, up to :func:`.passage_admission.files_abreast` robots (two at ``6 r_s``)
        walk to the staging point at once; at a file in sight of a room at least ``4 r_s`` wide, the head goes
        once it is a file's pitch behind every robot still walking there (:func:`.passage_queue.head_follows`).
        """
        out = np.zeros_like(grant)
        g = np.flatnonzero(grant)
        nearest = self._deck is not None or (self.queue and self._sight[q, (1 - self.direction[g[0]]) // 2])
        moving = np.flatnonzero(mine & ~self.staged)
        # on deck, as many robots walk to the staging point at once as files fit abreast in the passage
        # (.passage_admission.files_abreast: two at 6 r_s)
        lanes = files_abreast(p.width, self.unit) if self._deck is not None else 1
        if len(moving) >= lanes:
            # a file in sight of a room, one robot wide or more: its head follows the robots still walking to
            # the staging point a file's pitch behind (.passage_queue.head_follows)
            if not (self.queue and nearest and p.width >= 4 * self.unit * (1 - 1e-9)):
                return out
            stage = self._stage[q, (1 - self.direction[g]) // 2]
            c = int(np.argmin(np.hypot(*(x[g] - stage).T)))
            ahead = np.hypot(*(x[moving] - self._stage[q, (1 - self.direction[moving]) // 2]).T)
            out[g[c]] = head_follows(float(np.hypot(*(x[g[c]] - stage[c]))), ahead, self.unit, self.step)
            return out
        if nearest:
            # the robot nearest the staging point goes: on deck, the one on deck or whoever is ahead of it; in a
            # queue file, its head once the file has formed and, in a crowd still walking to its slots, the one
            # ahead of the others (admitting one behind other waiters sends it through them, and they wait for
            # it: a circular wait at the mouth)
            stage = self._stage[q, (1 - self.direction[g]) // 2]
            out[g[np.argmin(np.hypot(*(x[g] - stage).T))]] = True
            return out
        key = np.where(self.waiting[g] == q, self.joined[g], np.iinfo(np.int64).max)
        out[g[np.lexsort((np.abs(s[g]), key))[0]]] = True
        return out

    def _mark_staged(self, q: int, p: Passage, x: np.ndarray, s: np.ndarray, mine: np.ndarray) -> None:
        """Admitted robots of ``q`` in line with the passage (within ``w / 2 - r_s / 2`` of its axis) at or
        beyond the staging point (less one step) are staged: from now on they follow their route."""
        lane = max(p.width / 2 - self.unit, 0.0) + 0.5 * self.unit
        back = np.abs((self._stage[q] - p.center) @ p.u)  # (2,) per direction: +1, -1
        reach = np.where(self.direction > 0, back[0], back[1]) + self.step
        tie = 1 + LENGTH_RTOL  # a robot on the staging line exactly is on it at any scale and offset
        self.staged |= mine & (np.abs((x - p.center) @ p.n) <= lane * tie) & (self.direction * s >= -reach * tie)

    def release(self, rows) -> None:
        """Robots ``rows`` got new goals: they hold no token and wait nowhere."""
        self.admitted[rows] = -1
        self.waiting[rows] = -1
        self.evicted[rows] = -1
        self._evicted_by[rows] = -1
        self._order_evicted[rows] = False
        self.slot[rows] = np.nan
        self.joined[rows] = np.iinfo(np.int64).max

    @property
    def staging(self) -> np.ndarray:
        """(N,) bool, admitted robots (queue mode) still on their way to the staging point."""
        return (self.admitted >= 0) & ~self.staged if self.queue else np.zeros(len(self.admitted), dtype=bool)

    @property
    def holding(self) -> np.ndarray:
        """(N,) bool, robots waiting for a passage (parked on purpose) or on their way to its staging point.

        With ``patience``, only while the wait goes somewhere: a waiter's passage admitted, released or
        moved an admitted robot, and a staging robot moved, within the last ``patience`` updates. A robot
        that waits for a passage that never admits it is then seen by the stuck detector.
        """
        waiting, staging = self.waiting >= 0, self.staging
        if self.patience is None:
            return waiting | staging
        last = self._clock - 1  # the update that just ran
        live = np.zeros(len(waiting), dtype=bool)
        rows = np.flatnonzero(waiting)
        live[rows] = last - self._passage_active[self.waiting[rows]] <= self.patience
        staging &= last - self._robot_active <= self.patience
        return (waiting & live) | staging

    def staging_points(self, rows) -> np.ndarray:
        """(R, 2) the staging point of each admitted robot of ``rows (R,)``: on its passage's axis, before
        the mouth on the side it enters from, m."""
        rows = np.asarray(rows, dtype=np.int64)
        return self._stage[self.admitted[rows], (1 - self.direction[rows]) // 2]

    @property
    def staging_in_sight(self) -> np.ndarray:
        """(N,) bool, staging robots (:attr:`staging`) whose staging point they see: the segment to it
        lies in the free space, as of the last :meth:`update`."""
        out = np.zeros(len(self.admitted), dtype=bool)
        rows = np.flatnonzero(self.staging)
        if len(rows):
            out[rows] = self._in_sight(rows, self.staging_points(rows))
        return out

    def targets(self, targets: np.ndarray) -> np.ndarray:
        """(N, 2) ``targets`` with waiting robots sent to their parking slots and admitted robots not yet
        staged (queue mode) to the staging point on the passage axis, m."""
        w = self.waiting >= 0
        g = self.staging
        if not (w.any() or g.any()):
            return targets
        out = np.array(targets, dtype=float, copy=True)
        out[w] = self.slot[w]
        # a staging point hidden behind an obstacle corner would hold the robot at the corner
        # (a target it can never reach, while counted as waiting on purpose): until the point is
        # in sight the robot follows its route, which leads round the corner
        rows = np.flatnonzero(self.staging_in_sight)
        out[rows] = self.staging_points(rows)
        return out

    def _in_sight(self, rows: np.ndarray, points: np.ndarray, samples: int = 16) -> np.ndarray:
        """(len(rows),) bool: the segments from robots ``rows`` to ``points`` lie in free space."""
        if self._free is None or self._positions is None:
            return np.ones(len(rows), dtype=bool)
        t = np.linspace(0.0, 1.0, samples)[None, :, None]
        a = self._positions[rows][:, None]
        pts = a + t * (points[:, None] - a)  # (R, samples, 2)
        free = np.asarray(self._free(pts.reshape(-1, 2)), dtype=bool).reshape(len(rows), samples)
        return np.asarray(free.all(axis=1))
