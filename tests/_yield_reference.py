"""The reactive yield's loop before :mod:`bvcnav.navigation.yield_kernels` (test reference).

``Navigator._make_blockers_yield`` verbatim up to 2026-12-17 (the k-d tree ball
queries and the Python loop over the flagged robots and their neighbours), as a
method that :func:`patch` puts back on the navigator, and as a function of arrays.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from bvcnav.geometry.vectors import distances


def blockers_yield_loop(
    idx, p, nominal, dist, remaining, reached, holding, contracting, detour_left, yield_left,
    yield_parked, priority, radius, distance, yield_steps, step, waypoint, stall_count, last_progress,
    best_distance,
) -> int:  # fmt: skip
    """The loop, on arrays (written in place like the pass); returns the number of yields."""
    events = 0
    tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
    for i, near in zip(idx, tree.query_ball_point(p[idx], radius, return_sorted=True)):
        if dist[i] <= 0:
            continue
        u = (nominal[i] - p[i]) / dist[i]
        for j in near:
            if j == i or yield_left[j] > 0 or detour_left[j] > 0:
                continue
            if contracting[j]:
                continue
            if reached[j] or holding[j]:
                if not yield_parked:
                    continue
            elif not priority:
                continue
            elif (remaining[j], -j) >= (remaining[i], -i):  # j has priority over i
                continue
            off = p[j] - p[i]
            ahead = off @ u
            lateral = u[0] * off[1] - u[1] * off[0]  # > 0: j left of i's path
            if ahead <= 0 or abs(lateral) >= radius:
                continue
            side = 1.0 if lateral >= 0 else -1.0
            perp = np.array([-u[1], u[0]]) * side
            waypoint[j] = p[j] + distance * perp
            yield_left[j] = yield_steps
            stall_count[j] = 0
            last_progress[j] = step
            best_distance[j] = np.inf
            events += 1
    return events


def _make_blockers_yield(self, idx, p, nominal, dist) -> None:
    """``Navigator._make_blockers_yield`` as it was (the k-d tree and the loop)."""
    opt = self.options
    contracting = np.zeros(len(p), dtype=bool) if self.packings is None else self.packings.contracting()
    parked = self._reached | self._holding
    can = (self.yield_left == 0) & (self.detour_left == 0) & ~contracting
    can &= (parked & opt.yield_parked) | (~parked & opt.priority)
    if not can.any():
        return
    remaining = distances(p, self.scenario.goals)
    self.yield_events += blockers_yield_loop(
        idx, p, nominal, dist, remaining, self._reached, self._holding, contracting, self.detour_left,
        self.yield_left, opt.yield_parked, opt.priority, self._yield_radius, self._yield_distance,
        opt.yield_steps, self.step, self.waypoint, self.stall_count, self.last_progress, self.best_distance,
    )  # fmt: skip


def patch(monkeypatch) -> None:
    """Put the loop back on :class:`bvcnav.navigation.navigator.Navigator`."""
    from bvcnav.navigation import navigator

    monkeypatch.setattr(navigator.Navigator, "_make_blockers_yield", _make_blockers_yield)
