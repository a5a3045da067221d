"""A direction token per bent one-lane corridor, requested at its two mouths.

The corridors are :class:`bvcnav.navigation.passage_bends.BendCorridor`: a
polyline axis from mouth ``A`` to mouth ``B`` with a gate (cross-section)
at each mouth. The rule is the single-lane bridge of
:mod:`bvcnav.navigation.passages` with the bridge bent:

* a robot *uses* corridor ``k`` while its remaining route crosses the gate
  of ``A`` or of ``B``; its direction is ``+1`` (``A -> B``) if it is
  nearer ``A`` (``-1`` otherwise; inside the corridor: towards the gate its
  route crosses);
* within ``approach`` of a mouth (or inside) it requests the corridor; the
  token is a direction, and every requester of the token's direction is
  admitted at once (a one-way file needs no serialising: the legs are one
  lane, so the file keeps its order, and one-way files pass as with no rule);
* while robots of the other direction wait, no new robot of the token's
  direction is admitted, so the corridor empties; when it holds no admitted
  robot, the token goes to the waiting side (both waiting: the side not
  served last);
* an admitted robot is released ``exit`` beyond the far mouth (or off its
  route and ``exit`` beyond either mouth, or parked at the end of its route);
* waiting robots park at slots in front of their mouth, at least ``park``
  back and beside the *exit strip* (the corridor's width plus ``2 r_s`` each
  side, straight out of the mouth), nearest the mouth first, each slot free
  (``free``) and in sight of the mouth.

Targets only move, so safety (Zhou et al. 2017, Lemma 1) is untouched.
:class:`PassageRules` runs this rule after the straight passages'
(:class:`bvcnav.navigation.passages.PassageRule`) with the same interface.
"""

from __future__ import annotations

import numpy as np

from .passages import _crosses

__all__ = ["BendRule", "PassageRules", "free_space_test", "mouth_slots", "plan_bends"]

#: Slots a mouth needs (:func:`mouth_slots`) for its corridor to get a token: room to wait beside it.
_MIN_SLOTS = 4

#: Slot rows per mouth (along the outward direction) and columns per side of the exit strip.
_ROWS, _COLS = 6, 4
#: Spacing of the slot grid, units of r_s (two parked robots 2 r_s apart, plus a lane's slack).
_SPACING_RS = 2.5


def free_space_test(ws, extra: float):
    """``free(points (K, 2)) -> (K,) bool``: in a region and ``extra`` beyond every obstacle's margin."""
    from .routing import inflated_obstacles

    A, b = inflated_obstacles(ws, extra)

    def free(pts):
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        s = np.einsum("kej,nj->nke", A, pts) - b[None]
        return ws.in_regions(pts).any(axis=1) & ~(s.max(axis=2) < 0).any(axis=1)

    return free


def mouth_slots(bend, e: int, unit: float, step: float, back: float, free=None, sight=None) -> np.ndarray:
    """(S, 2) parking slots in front of mouth ``e`` of ``bend``, nearest the mouth first, m.

    A grid ``_ROWS x 2 _COLS``, ``2.5 r_s`` apart, at least ``back`` (and ``2 r_s + step``) out of the
    mouth and beside the exit strip (``w / 2 + 2 r_s`` off the axis), each slot ``free`` and in sight of
    the mouth (``sight``, a centre's free space, on 16 points of the segment to it; None: ``free``).
    """
    sight = free if sight is None else sight
    m, o = bend.mouths[e], bend.out[e]
    n = np.array([-o[1], o[0]])
    gap = _SPACING_RS * unit
    strip = 0.5 * bend.width + 2.0 * unit
    a = max(back, 2.0 * unit + step) + gap * np.arange(_ROWS)
    c = strip + gap * np.arange(_COLS)
    c = np.r_[-c, c]
    pts = (m[None, None] + a[:, None, None] * o[None, None] + c[None, :, None] * n[None, None]).reshape(-1, 2)
    if free is not None:
        pts = pts[np.asarray(free(pts), dtype=bool)]
    if sight is not None and len(pts):
        t = np.linspace(0.0, 1.0, 16)[None, :, None]
        seg = m[None, None] + t * (pts[:, None] - m[None, None])
        ok = np.asarray(sight(seg.reshape(-1, 2)), dtype=bool).reshape(len(pts), -1)[:, 1:].all(axis=1)
        pts = pts[ok]
    return pts[np.argsort(np.hypot(*(pts - m).T), kind="stable")]


class BendRule:
    """Direction tokens for bent one-lane corridors (module docstring).

    Parameters
    ----------
    bends : list of BendCorridor
    n_robots : int
    unit : float, m
        ``r_s``; ``approach``, ``park``, ``exit`` are in this unit.
    step : float, m
        ``max_speed * dt``.
    approach, park, exit : float, units of r_s
    free : callable, optional
        ``free(points (K, 2)) -> (K,) bool``: where a centre may park.
    patience : int, optional
        Updates a waiter counts as holding without an admission or release at its corridor (None: always).
    sight : callable, optional
        Like ``free``: where a centre may pass (slots in sight of their mouth). None: ``free``.
    """

    def __init__(self, bends, n_robots: int, unit: float, step: float, approach=8.0, park=3.0, exit=2.0,
                 free=None, patience: int | None = None, sight=None):  # fmt: skip
        self.bends = list(bends)
        self.unit, self.step = float(unit), float(step)
        self._approach = approach * unit + 2 * step
        self._exit = exit * unit + step
        self._free = free
        self._sight = sight
        B = len(self.bends)
        self.token = np.zeros(B, dtype=np.int64)
        self.last_served = np.zeros(B, dtype=np.int64)
        self.admitted = np.full(n_robots, -1, dtype=np.int64)
        self.direction = np.zeros(n_robots, dtype=np.int64)
        self.waiting = np.full(n_robots, -1, dtype=np.int64)
        self.slot = np.full((n_robots, 2), np.nan)
        self.patience = None if patience is None else int(patience)
        self._clock = 0
        self._active = np.zeros(B, dtype=np.int64)
        self._slots = [[self._make_slots(b, e, park * unit) for e in (0, 1)] for b in self.bends]
        self.admissions = 0

    def _make_slots(self, bend, e: int, back: float) -> np.ndarray:
        """(S, 2) parking slots in front of mouth ``e`` (:func:`mouth_slots`), m."""
        return mouth_slots(bend, e, self.unit, self.step, back, self._free, self._sight)

    def update(self, positions: np.ndarray, wp: np.ndarray, leg: np.ndarray, busy=None) -> None:
        """Requests, releases and token passes after a step.

        Parameters
        ----------
        positions : (N, 2) array, m
        wp : (N, m, 2) array, m
            Each robot's padded waypoint table (last repeated).
        leg : (N,) int array
            Index of each robot's current waypoint.
        busy : (N,) bool array, optional
            Robots waiting for another rule's passage: they request nothing here.
        """
        x = np.asarray(positions, dtype=float)
        wp = np.asarray(wp, dtype=float)
        m = wp.shape[1]
        k = np.arange(m)[None, :]
        here = (k == leg[:, None])[..., None]
        start = np.where(here, x[:, None, :], np.roll(wp, 1, axis=1))
        live = k >= leg[:, None]
        parked = np.hypot(*(x - wp[:, -1]).T) <= self.step
        busy = np.zeros(len(x), dtype=bool) if busy is None else np.asarray(busy, dtype=bool)
        for q, bend in enumerate(self.bends):
            cross = [(_crosses(start, wp, g[0][None, None], g[1][None, None]) & live).any(axis=1) for g in bend.gates]
            uses = cross[0] | cross[1]
            out = [(x - bend.mouths[e]) @ bend.out[e] for e in (0, 1)]  # > 0: beyond mouth e
            dist = [np.hypot(*(x - bend.mouths[e]).T) for e in (0, 1)]
            inside = (bend.axis_distance(x) <= 0.5 * bend.width + self.unit) & (out[0] <= 0) & (out[1] <= 0)
            mine = self.admitted == q
            beyond = np.where(self.direction > 0, out[1], out[0]) > self._exit
            away = (out[0] > self._exit) | (out[1] > self._exit)
            done = mine & (beyond | (~uses & (away | parked)))
            if done.any():
                self.admitted[done] = -1
                self._active[q] = self._clock
            mine &= ~done
            near = uses & ((dist[0] <= self._approach) | (dist[1] <= self._approach) | inside)
            d = np.where(inside, np.where(cross[1], 1, -1), np.where(dist[0] <= dist[1], 1, -1))
            req = near & (self.admitted < 0) & ~busy & ((self.waiting < 0) | (self.waiting == q))
            self.waiting[(self.waiting == q) & ~req] = -1
            self.direction[req] = d[req]
            occupied = bool(mine.any())
            sides = set(np.unique(d[req]).tolist())
            if not occupied:
                if len(sides) == 2:
                    self.token[q] = -self.last_served[q] if self.last_served[q] else 1
                elif sides:
                    self.token[q] = sides.pop()
                else:
                    self.token[q] = 0
            t = int(self.token[q])
            other_waits = bool((req & (d == -t)).any())
            grant = req & (d == t) & (not occupied or not other_waits)
            if grant.any():
                self.admitted[grant] = q
                self.last_served[q] = t
                self.admissions += int(grant.sum())
                self._active[q] = self._clock
            wait = req & ~grant
            new = wait & (self.waiting != q)
            self.waiting[grant] = -1
            self.waiting[wait] = q
            if new.any() or grant.any() or done.any():
                for e, side in ((0, 1), (1, -1)):  # waiters of each side, nearest the mouth first
                    w = np.flatnonzero(wait & (d == side))
                    if not len(w):
                        continue
                    order = w[np.argsort(dist[e][w], kind="stable")]
                    slots = self._slots[q][e]
                    n_s = min(len(order), len(slots))
                    self.slot[order[:n_s]] = slots[:n_s]
                    self.slot[order[n_s:]] = x[order[n_s:]]  # no slot left: wait where it stands
        self.slot[self.waiting < 0] = np.nan
        self._clock += 1

    @property
    def holding(self) -> np.ndarray:
        """(N,) bool, robots waiting for a corridor (with ``patience``: one that admitted or released a robot
        within the last ``patience`` updates)."""
        waiting = self.waiting >= 0
        if self.patience is None:
            return waiting
        rows = np.flatnonzero(waiting)
        live = np.zeros(len(waiting), dtype=bool)
        live[rows] = self._clock - 1 - self._active[self.waiting[rows]] <= self.patience
        return waiting & live

    def release(self, rows) -> None:
        """Robots ``rows`` got new goals: they hold no token and wait nowhere."""
        self.admitted[rows] = -1
        self.waiting[rows] = -1
        self.slot[rows] = np.nan

    def targets(self, targets: np.ndarray) -> np.ndarray:
        """(N, 2) ``targets`` with waiting robots sent to their parking slots, m."""
        w = self.waiting >= 0
        if not w.any():
            return targets
        out = np.array(targets, dtype=float, copy=True)
        out[w] = self.slot[w]
        return out


def plan_bends(gates, found, ws, width: float, unit: float, step: float, n_robots: int, options):
    """The bend corridors' rule of a workspace and the straight passages not on them.

    Parameters
    ----------
    gates, found : list of Passage
        Open gates and the straight passages planned from them (:func:`.passage_bends.find_bend_corridors`).
    ws : Workspace
    width : float, m
        One-lane eroded width.
    unit, step : float, m
        ``r_s`` and ``max_speed * dt``.
    n_robots : int
    options : DeadlockOptions
        ``passage_approach_rs``, ``passage_park_rs``, ``passage_exit_rs``, ``progress_window``.

    Returns
    -------
    rule : BendRule or None
        None when no corridor has room to wait at both mouths (``_MIN_SLOTS`` slots each: a corridor
        between two junctions of a maze, whose mouths open into other corridors, keeps its straight passages).
    found : list of Passage
    """
    from .passage_bends import find_bend_corridors, outside_bends

    bends = find_bend_corridors(gates, found, ws, width)
    if not bends:
        return None, found
    free, sight = free_space_test(ws, unit), free_space_test(ws, 0.0)
    back = options.passage_park_rs * unit
    room = [[len(mouth_slots(b, e, unit, step, back, free, sight)) for e in (0, 1)] for b in bends]
    roomy = [b for b, r in zip(bends, room) if min(r) >= _MIN_SLOTS]
    if not roomy:
        return None, found
    rule = BendRule(roomy, n_robots, unit, step, approach=options.passage_approach_rs, park=options.passage_park_rs,
                    exit=options.passage_exit_rs, free=free, patience=options.progress_window, sight=sight)  # fmt: skip
    return rule, outside_bends(found, roomy, 2.0 * unit + width)


class PassageRules:
    """The straight passages' rule and the bend corridors' rule as one (the interface of ``PassageRule``).

    Parameters
    ----------
    straight : PassageRule or None
    bends : BendRule
    """

    def __init__(self, straight, bends: BendRule):
        self.straight = straight
        self.bend_rule = bends

    def __getattr__(self, name):
        if name in ("straight", "bend_rule"):
            raise AttributeError(name)
        if self.straight is None:
            raise AttributeError(name)
        return getattr(self.straight, name)

    @property
    def passages(self) -> list:
        return [] if self.straight is None else self.straight.passages

    def _none(self) -> np.ndarray:
        return np.zeros(len(self.bend_rule.admitted), dtype=bool)

    def update(self, positions, wp, leg) -> None:
        busy = None
        if self.straight is not None:
            self.straight.update(positions, wp, leg)
            busy = self.straight.waiting >= 0
        self.bend_rule.update(positions, wp, leg, busy=busy)

    def targets(self, targets):
        out = targets if self.straight is None else self.straight.targets(targets)
        return self.bend_rule.targets(out)

    @property
    def holding(self) -> np.ndarray:
        base = self._none() if self.straight is None else self.straight.holding
        return base | self.bend_rule.holding

    @property
    def staging(self) -> np.ndarray:
        return self._none() if self.straight is None else self.straight.staging

    @property
    def staging_in_sight(self) -> np.ndarray:
        return self._none() if self.straight is None else self.straight.staging_in_sight

    def release(self, rows) -> None:
        if self.straight is not None:
            self.straight.release(rows)
        self.bend_rule.release(rows)
