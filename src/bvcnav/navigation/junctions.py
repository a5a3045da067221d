"""Roundabouts at route junctions: robots pass a busy roadmap node keeping it on their left.

Routes that cross at a roadmap node (the portal of a corridor crossing, a
corner node between blocks) meet there from several sides; robots then stop
in front of each other in the middle of the crossing. Here every route
through a *junction* (a node that at least ``min_routes`` routes pass and
where legs of at least three directions meet) is re-drawn around a disc of
radius ``rho`` about the node, counter-clockwise (right-hand traffic, the
node on the robot's left), like a roundabout:

* a robot arriving with heading ``d_in`` joins the circle at angle
  ``ang(d_in) + pi + delta`` (the side it comes from, ``delta`` to its
  right: its entry lane) and leaves it at ``ang(d_out) - delta`` (the side it
  leaves towards, on its right: its exit lane), ``delta = 45`` degrees;
* in between it follows the counter-clockwise arc, as waypoints at most 90
  degrees apart (a straight crossing: two points, ``rho / sqrt 2`` right of
  the centre line; a right turn: one; a left turn: three).

Flows that cross at the node then merge into one circulation instead of
meeting head-on or at right angles. A route is re-drawn only where every new
leg lies in the region of the leg it replaces (the arc in the overlap of
the incoming and outgoing leg regions) and misses the obstacles grown by the
roadmap's clearance (its own visibility test); else with ``rho / 2``, else
the node stays. Targets only: safety is untouched.
"""

from __future__ import annotations

import numpy as np

from ..geometry.convex import segments_clear

__all__ = ["junction_nodes", "roundabout_routes"]

#: Lane offset of the entry and exit points from the centre line (angle on the circle), rad.
ENTRY_ANGLE = np.pi / 4
#: Leg directions within this angle count as one direction of a junction, rad.
SAME_DIRECTION = np.deg2rad(20.0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.where(n > 0, n, 1.0)[..., None]


def _through(routes, starts, nodes, reach: float):
    """Route visits of roadmap nodes, per robot in route order.

    A visit ``(robot, k, node, kind)``: ``kind`` 0, waypoint ``k`` of
    ``[start] + route`` is the node; kind 1, the leg from point ``k`` to
    ``k + 1`` passes within ``reach`` of the node (the nearest node only,
    and not one the leg starts or ends at).
    """
    out: list[tuple[int, int, int, int]] = []
    if not len(nodes):
        return out
    for i, r in enumerate(routes):
        pts = np.vstack([np.asarray(starts[i], dtype=float)[None], r])
        at = np.full(len(pts), -1)
        for k in range(1, len(pts) - 1):
            d = np.hypot(*(nodes - pts[k]).T)
            j = int(np.argmin(d))
            if d[j] <= 1e-9 * (1 + np.hypot(*pts[k])):
                at[k] = j
        for k in range(len(pts) - 1):
            if at[k] >= 0:
                out.append((i, k, int(at[k]), 0))
            a, b = pts[k], pts[k + 1]
            e = b - a
            ll = float(e @ e)
            if ll <= 0:
                continue
            t = np.clip((nodes - a) @ e / ll, 0.0, 1.0)
            d = np.hypot(*(nodes - a - t[:, None] * e).T)
            d[(t <= 0) | (t >= 1)] = np.inf  # the leg must pass the node, not end at it
            j = int(np.argmin(d))
            if d[j] <= reach and j not in (at[k], at[k + 1] if k + 1 < len(pts) else -1):
                out.append((i, k, j, 1))
    return out


def _neighbours(routes, starts, i: int, k: int, kind: int) -> tuple[np.ndarray, np.ndarray]:
    """The route points before and after visit ``(i, k, kind)`` on the current route."""
    pts = np.vstack([np.asarray(starts[i], dtype=float)[None], routes[i]])
    return (pts[k - 1], pts[k + 1]) if kind == 0 else (pts[k], pts[k + 1])


def junction_nodes(routes, starts, nodes: np.ndarray, min_routes: int, reach: float = 0.0) -> np.ndarray:
    """Indices of roadmap nodes that are junctions of the given routes.

    Parameters
    ----------
    routes : list of (m_i, 2) arrays, m
        Waypoints of each robot (the last is its goal).
    starts : (N, 2) array, m
    nodes : (M, 2) array, m
        Roadmap nodes.
    min_routes : int
        A junction is visited by at least this many routes (as a waypoint,
        or by a leg passing within ``reach``), with legs of at least three
        directions (over all of them, in and out).
    reach : float, m

    Returns
    -------
    (J,) int array
    """
    nodes = np.asarray(nodes, dtype=float).reshape(-1, 2)
    legs: dict[int, list[float]] = {}
    count: dict[int, set] = {}
    for i, k, j, kind in _through(routes, starts, nodes, reach):
        c = nodes[j]
        prev, nxt = _neighbours(routes, starts, i, k, kind)
        back = prev - c if kind == 0 else prev - nxt
        ahead = nxt - c if kind == 0 else nxt - prev
        legs.setdefault(j, []).extend([float(np.arctan2(back[1], back[0])), float(np.arctan2(ahead[1], ahead[0]))])
        count.setdefault(j, set()).add(i)
    out = []
    for j, angles in legs.items():
        if len(count[j]) < min_routes:
            continue
        a = np.sort(np.mod(angles, 2 * np.pi))
        gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
        if int((gaps > SAME_DIRECTION).sum()) >= 3:  # at least three separated directions
            out.append(j)
    return np.array(sorted(out), dtype=np.int64)


def _arc(c: np.ndarray, d_in: np.ndarray, d_out: np.ndarray, rho: float) -> np.ndarray:
    """(k, 2) counter-clockwise arc waypoints about ``c`` from the entry to the exit point."""
    t_in = np.arctan2(d_in[1], d_in[0]) + np.pi + ENTRY_ANGLE
    t_out = np.arctan2(d_out[1], d_out[0]) - ENTRY_ANGLE
    sweep = np.mod(t_out - t_in, 2 * np.pi)
    if sweep > 2 * np.pi - 1e-9:
        sweep = 0.0
    k = int(np.ceil(sweep / (np.pi / 2) - 1e-9))
    t = t_in + sweep * np.arange(k + 1) / max(k, 1)
    return c + rho * np.column_stack([np.cos(t), np.sin(t)])


def roundabout_routes(routes, leg_regions, starts, roadmap, radius: float, min_routes: int = 2):
    """Routes re-drawn round the junctions they pass (see the module docstring).

    Parameters
    ----------
    routes : list of (m_i, 2) arrays, m
    leg_regions : list of (m_i,) int arrays
        Region of each leg (leg ``k`` ends at waypoint ``k``).
    starts : (N, 2) array, m
    roadmap : Roadmap
        Nodes, the workspace (region test) and the obstacle test (``block_A``, ``block_b``).
    radius : float, m
        ``rho``.
    min_routes : int

    Returns
    -------
    routes, leg_regions : new lists (the inputs are not modified)
    """
    routes = [np.array(r, dtype=float) for r in routes]
    regions = [np.array(g, dtype=np.int64) for g in leg_regions]
    junctions = junction_nodes(routes, starts, roadmap.nodes, min_routes, radius)
    if not len(junctions) or radius <= 0:
        return routes, regions
    ws = roadmap.ws
    is_junction = np.zeros(len(roadmap.nodes), dtype=bool)
    is_junction[junctions] = True
    # last visit first, so earlier indices stay valid while inserting
    for i, k, j, kind in reversed(_through(routes, starts, roadmap.nodes, radius)):
        if not is_junction[j]:
            continue
        c = roadmap.nodes[j]
        prev, nxt = _neighbours(routes, starts, i, k, kind)  # a later visit may be re-drawn already
        if kind == 0:  # waypoint k - 1 of the route is the node: replace it
            r_in, r_out = int(regions[i][k - 1]), int(regions[i][k])
            d_in, d_out = _unit(c - prev), _unit(nxt - c)
        else:  # leg k of the route passes the node: insert before waypoint k
            r_in = r_out = int(regions[i][k])
            d_in = d_out = _unit(nxt - prev)
        for rho in (radius, 0.5 * radius):
            if min(np.hypot(*(c - prev)), np.hypot(*(nxt - c))) <= rho:
                continue
            arc = _arc(c, d_in, d_out, rho)
            chain = np.vstack([prev[None], arc, nxt[None]])
            inside = ws.in_regions(arc)
            ok = inside[:, r_out].all() and inside[0, r_in]
            ok = ok and bool(segments_clear(chain[:-1], chain[1:], roadmap.block_A, roadmap.block_b).all())
            if not ok:
                continue
            if kind == 0:
                routes[i] = np.vstack([routes[i][: k - 1], arc, routes[i][k:]])
                head, tail = regions[i][: k - 1], regions[i][k:]
            else:
                routes[i] = np.vstack([routes[i][:k], arc, routes[i][k:]])
                head, tail = regions[i][:k], regions[i][k:]
            regions[i] = np.concatenate([head, [r_in], np.full(len(arc) - 1, r_out), tail])
            break
    return routes, regions
