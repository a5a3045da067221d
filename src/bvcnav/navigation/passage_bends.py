"""Bent one-lane corridors: straight one-lane stretches chained at their bends.

A one-lane passage (:mod:`bvcnav.navigation.passage_shapes`) is straight: the
axis ``x(t) = g + t u`` through its gate stays one lane (chord ``c(t) < L``,
``L = 2 r_s + width``) and both ends open into free space. The straight axis of
one leg of an L, U or zigzag corridor runs into the outer wall at the bend, so
no leg is a passage and two-way traffic in the corridor has no traffic rule:
files from both rooms meet head on at the bend and stay there (every cell safe,
none makes progress; ``passage_rule = false`` freezes too).

Notation
--------
*piece*
    a straight one-lane stretch ``[t_0, t_1]`` of the axis through a gate, with
    for each end whether it is an *open mouth* (the chord widens there and the
    axis beyond stays free with clearance ``r_s`` for ``L``,
    :func:`bvcnav.navigation.passage_shapes._mouth_open`). In a union of
    regions a piece is a narrow-region passage
    (:func:`bvcnav.navigation.passages.find_region_passages`); its ends are
    region portals.
*link*
    two pieces whose axes are not parallel (more than 15 degrees apart) and
    meet at a free point ``X`` within ``L`` of a closed end of each (within
    ``L`` of an end of each between regions): the bend.
*bend corridor*
    a path of two or more linked pieces whose two outer ends are open mouths.
    Its *axis* is the polyline mouth, bends ``X``, mouth; its *gates* are the
    cross-sections ``M +- (w / 2) n`` at the two mouths ``M``.

A T or X junction of one-lane aisles (a warehouse) is no bend corridor: the
cross aisle's axis meets the other aisle in its middle, not near an end, and a
piece with an end linked twice ends the chain there.

Everything here is geometry of the static workspace, computed once per
scenario. The traffic rule over bend corridors is
:mod:`bvcnav.navigation.passage_bend_rule`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .passage_shapes import _PARALLEL, _Axis, _mouth_open, _Space, _stretch_end

__all__ = ["BendCorridor", "find_bend_corridors", "outside_bends"]


@dataclass(frozen=True)
class BendCorridor:
    """A one-lane corridor of straight legs joined at bends, open at both ends.

    Attributes
    ----------
    axis : (K, 2) array, m
        Polyline from mouth ``A`` through the bends to mouth ``B`` (``K >= 3``).
    mouths : (2, 2) array, m
        ``A`` and ``B``: where the one-lane stretch opens (the polyline's ends).
    out : (2, 2) array
        Unit directions out of the corridor at ``A`` and ``B``.
    gates : (2, 2, 2) array, m
        Cross-section of the corridor at each mouth, ``M -+ (w / 2) n``.
    width : float, m
        Smallest free width (wall to wall) of its legs.
    """

    axis: np.ndarray
    mouths: np.ndarray
    out: np.ndarray
    gates: np.ndarray
    width: float

    @property
    def length(self) -> float:
        """Length of the axis, m."""
        return float(np.hypot(*np.diff(self.axis, axis=0).T).sum())

    def axis_distance(self, points) -> np.ndarray:
        """(S,) distance from each point ``(S, 2)`` to the axis polyline, m."""
        from .routing import _point_segment_distance

        x = np.asarray(points, dtype=float).reshape(-1, 2)
        return _point_segment_distance(x[:, None], self.axis[None, :-1], self.axis[None, 1:]).min(axis=1)


@dataclass
class _Piece:
    g: np.ndarray  # a point of the axis (the gate's midpoint), m
    u: np.ndarray  # unit axis direction
    n: np.ndarray  # unit across
    width: float  # free width, m
    t: tuple[float, float]  # stretch [t0, t1] along u from g, m
    open_: tuple[bool, bool]  # whether each end is an open mouth
    link: list  # per end: (piece index, end index, bend point) or None


def _pieces_in_space(gates, ws, width: float) -> list[_Piece]:
    """Straight one-lane stretches through the gates of a one-region workspace, each axis once."""
    margin = float(ws.margin)
    walls = np.asarray(ws.regions[0], dtype=float)
    bound = 2.0 * margin + width
    space = _Space([np.asarray(o, dtype=float) for o in ws.obstacles], walls, bound)
    max_t = float(np.hypot(*(walls.max(axis=0) - walls.min(axis=0))))
    out: list[_Piece] = []
    for p in gates:
        g = 0.5 * (p.a + p.b)
        if any(_on_axis(q, g, p.u) for q in out):
            continue  # the same stretch, found between other pieces of the same walls
        axis = _Axis(space, g, p.u, p.n, p.width, max_t)
        ends, opens = [], []
        for sign in (-1.0, 1.0):
            end, blocked = _stretch_end(axis, sign, max_t)
            ends.append(end)
            opens.append(not blocked and _mouth_open(axis, sign, end, margin, bound))
        if ends[0] + ends[1] <= 0.0:
            continue
        out.append(_Piece(g, p.u, p.n, p.width, (-ends[0], ends[1]), (opens[0], opens[1]), [None, None]))
    return out


def _on_axis(q: _Piece, x: np.ndarray, u: np.ndarray) -> bool:
    """Whether ``x`` lies in the box of piece ``q`` and ``u`` is parallel to its axis."""
    d = x - q.g
    s, r = float(d @ q.u), float(d @ q.n)
    return abs(float(u @ q.u)) >= _PARALLEL and q.t[0] <= s <= q.t[1] and abs(r) <= 0.5 * q.width


def _region_pieces(found) -> list[_Piece]:
    """The narrow-region passages of a union of regions as pieces: ends at portals, open unless linked."""
    return [
        _Piece(p.center, p.u, p.n, p.width, (-p.half_length, p.half_length), (True, True), [None, None]) for p in found
    ]


def _link(pieces: list[_Piece], bound: float, free, closed_only: bool) -> None:
    """Link the ends of non-parallel pieces whose axes meet within ``bound`` of both (nearest first)."""
    cand = []
    for i, p in enumerate(pieces):
        for j in range(i + 1, len(pieces)):
            q = pieces[j]
            if abs(float(p.u @ q.u)) >= _PARALLEL:
                continue
            # g_p + a u_p = g_q + b u_q
            M = np.column_stack([p.u, -q.u])
            a, b = np.linalg.solve(M, q.g - p.g)
            X = p.g + a * p.u
            ei = int(a > 0.5 * (p.t[0] + p.t[1]))
            ej = int(b > 0.5 * (q.t[0] + q.t[1]))
            da, db = abs(a - p.t[ei]), abs(b - q.t[ej])
            if da > bound or db > bound:
                continue
            if closed_only and (p.open_[ei] or q.open_[ej]):
                continue
            # the longest pieces first: a short stretch across a bend (a gate from the inner corner to the outer
            # wall) meets both legs' axes near their ends too
            shorter = min(p.t[1] - p.t[0], q.t[1] - q.t[0])
            cand.append((-shorter, da + db, i, ei, j, ej, X))
    cand.sort(key=lambda c: c[:2])
    if not cand:
        return
    ok = free(np.array([c[6] for c in cand]))
    for c, f in zip(cand, ok):
        _, _, i, ei, j, ej, X = c
        if not f or pieces[i].link[ei] is not None or pieces[j].link[ej] is not None:
            continue
        pieces[i].link[ei] = (j, ej, X)
        pieces[j].link[ej] = (i, ei, X)


def _chains(pieces: list[_Piece]) -> list[BendCorridor]:
    """Paths of linked pieces with open outer ends."""
    seen = np.zeros(len(pieces), dtype=bool)
    out = []
    for start, p in enumerate(pieces):
        if seen[start] or (p.link[0] is None) == (p.link[1] is None):
            continue  # walk from a piece linked at exactly one end
        e = 0 if p.link[0] is None else 1  # its free end
        if not p.open_[e]:
            continue
        pts = [p.g + p.t[e] * p.u]
        mouths, outs, gates, widths = [pts[0]], [(1.0 if e else -1.0) * p.u], [], [p.width]
        gates.append(np.array([pts[0] - 0.5 * p.width * p.n, pts[0] + 0.5 * p.width * p.n]))
        i, members = start, [start]
        while True:
            q = pieces[i]
            nxt = q.link[1 - e]
            if nxt is None:
                break
            j, ej, X = nxt
            if j in members:
                members = []  # a cycle
                break
            pts.append(X)
            members.append(j)
            widths.append(pieces[j].width)
            i, e = j, ej
        if len(members) < 2:
            continue
        q = pieces[i]
        end = 1 - e
        if q.link[end] is not None or not q.open_[end]:
            continue
        m = q.g + q.t[end] * q.u
        pts.append(m)
        mouths.append(m)
        outs.append((1.0 if end else -1.0) * q.u)
        gates.append(np.array([m - 0.5 * q.width * q.n, m + 0.5 * q.width * q.n]))
        seen[members] = True
        out.append(BendCorridor(np.array(pts), np.array(mouths), np.array(outs), np.array(gates), float(min(widths))))
    return out


def find_bend_corridors(gates, found, ws, width: float) -> list[BendCorridor]:
    """The bent one-lane corridors of a workspace (module docstring).

    Parameters
    ----------
    gates : list of Passage
        Open gates (:func:`bvcnav.navigation.passage_gates.open_passages`).
    found : list of Passage
        The straight passages planned (:func:`bvcnav.navigation.passage_shapes.workspace_passages`).
    ws : Workspace
    width : float, m
        One-lane eroded width (``passage_width_rs r_s``).

    Returns
    -------
    list of BendCorridor
    """
    if ws is None:
        return []
    bound = 2.0 * float(ws.margin) + float(width)
    if ws.n_regions == 1:
        pieces = _pieces_in_space(list(gates), ws, width)

        def free(x):
            return _Space(list(ws.obstacles), ws.regions[0], bound).query(x, np.array([1.0, 0.0]))[0]

        closed_only = True
    else:
        pieces = _region_pieces(found)

        def free(x):
            return ws.in_regions(x).any(axis=1)

        closed_only = False
    if len(pieces) < 2:
        return []
    _link(pieces, bound, free, closed_only)
    return _chains(pieces)


def outside_bends(found, bends: list[BendCorridor], bound: float = 0.0) -> list:
    """The straight passages ``found`` whose centre is neither on a bend corridor (within half its width of
    the axis) nor within ``bound`` (m, the one-lane bound ``L``) of one of its mouths: a gap right at a
    mouth would hold the robots the corridor's rule admits or parks."""
    if not bends:
        return list(found)
    keep = []
    for p in found:
        on = any(
            float(b.axis_distance(p.center)[0]) <= 0.5 * b.width + 1e-9
            or float(np.hypot(*(b.mouths - p.center).T).min()) <= bound
            for b in bends
        )
        if not on:
            keep.append(p)
    return keep
