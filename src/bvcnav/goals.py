"""Goals as fleets use them: unlabelled assignment, goal slots in regions, formations, task streams.

Notation: ``s_i`` starts, ``g_j`` goals (m), ``r_s`` the safety radius, ``R``
the robot's radius in Turpin et al.'s notation (here ``R = r_s``).

Unlabelled assignment (CAPT)
----------------------------
Turpin, Michael and Kumar (*CAPT: Concurrent assignment and planning of
trajectories for multiple robots*, IJRR 2014) assign interchangeable robots to
goals by the permutation ``phi`` minimising ``sum_i |s_i - g_phi(i)|^2``. With
that assignment, if every pair of starts and every pair of goals is at least
``2 sqrt(2) R`` apart, the synchronised straight paths
``x_i(t) = (1 - t) s_i + t g_phi(i)`` never bring two robots closer than
``2 R`` (their Theorem 2). :func:`assign_goals` solves the assignment exactly
(``scipy.optimize.linear_sum_assignment``); :func:`capt_clearance` checks the
condition; :func:`min_distance_along_straight_paths` measures the resulting
minimum distance in closed form per pair (a quadratic in ``t``).

Goal slots
----------
A group that shares a destination (a region or a point) gets one slot per
robot: :func:`hexagonal_slots` lays out a hexagonal packing at spacing
``d >= 2 r_s`` inside a convex polygon or a disc (slots keep ``r_s`` from the
boundary when ``margin`` is set), nearest the centre first, and raises a
``ValueError`` naming the field when the region cannot hold them.

Formations
----------
:func:`formation_points` turns a short text (letters of a built-in 5 x 7 dot
font) into a point set of any size, e.g. goals for a drone show.

Task streams (lifelong operation)
---------------------------------
:class:`TaskStream` draws new goals, seeded: uniform in a box or polygon, or
from a list of stations, never within ``2 r_s`` of another robot's goal.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "assign_goals",
    "capt_clearance",
    "min_distance_along_straight_paths",
    "hexagonal_slots",
    "formation_points",
    "TaskStream",
]


def _points(x, name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.array(arr, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected an array of shape (N, 2), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    return arr


def assign_goals(starts, goals) -> np.ndarray:
    """The CAPT assignment: the permutation minimising the sum of squared distances.

    Parameters
    ----------
    starts : (N, 2) array_like, m
    goals : (M, 2) array_like, m, with ``M >= N``
        A set of goals; with ``M > N`` the N goals nearest in that sense are used.

    Returns
    -------
    (N,) int array
        ``goals[result[i]]`` is robot ``i``'s goal; the indices are distinct.

    Examples
    --------
    >>> assign_goals([[0.0, 0.0], [10.0, 0.0]], [[9.0, 0.0], [1.0, 0.0]]).tolist()
    [1, 0]
    """
    from scipy.optimize import linear_sum_assignment

    s = _points(starts, "starts")
    g = _points(goals, "goals")
    if len(g) < len(s):
        raise ValueError(f"goals: need at least one goal per robot ({len(s)}), got {len(g)}")
    # |s - g|^2 = |s|^2 - 2 s.g + |g|^2; the |s|^2 term is constant per row
    cost = (g**2).sum(axis=1)[None, :] - 2.0 * s @ g.T
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(len(s), dtype=np.int64)
    out[rows] = cols
    return out


def capt_clearance(starts, goals) -> float:
    """Smallest pairwise distance among the starts and among the goals, m.

    CAPT's straight paths are collision-free for robots of radius ``R`` when
    this is at least ``2 sqrt(2) R`` (Turpin et al. 2014, Theorem 2).
    """
    from scipy.spatial import cKDTree

    best = np.inf
    for pts in (_points(starts, "starts"), _points(goals, "goals")):
        if len(pts) > 1:
            d, _ = cKDTree(pts).query(pts, k=2)
            best = min(best, float(d[:, 1].min()))
    return best


def min_distance_along_straight_paths(starts, goals) -> float:
    """Minimum over pairs and ``t in [0, 1]`` of ``|x_i(t) - x_j(t)|``, m.

    ``x_i(t) = s_i + t (g_i - s_i)`` (synchronised straight paths). For a pair
    the squared distance ``|a + t b|^2`` is a quadratic in ``t`` with
    ``a = s_i - s_j``, ``b = (g_i - s_i) - (g_j - s_j)``; its minimum over
    ``[0, 1]`` is at ``t* = clip(-a.b / b.b, 0, 1)``. O(N^2) memory: for tests
    and small fleets.
    """
    s = _points(starts, "starts")
    g = _points(goals, "goals")
    if len(s) != len(g):
        raise ValueError(f"goals: expected {len(s)} rows (one per start), got {len(g)}")
    if len(s) < 2:
        return float("inf")
    i, j = np.triu_indices(len(s), 1)
    a = s[i] - s[j]
    b = (g[i] - s[i]) - (g[j] - s[j])
    bb = (b * b).sum(axis=1)
    t = np.where(bb > 0, np.clip(-(a * b).sum(axis=1) / np.where(bb > 0, bb, 1.0), 0.0, 1.0), 0.0)
    d = a + t[:, None] * b
    return float(np.sqrt((d * d).sum(axis=1).min()))


def _inside_convex(points: np.ndarray, polygon: np.ndarray, margin: float) -> np.ndarray:
    """(K,) bool: points at least ``margin`` inside the convex CCW ``polygon``."""
    e = np.roll(polygon, -1, axis=0) - polygon
    normal = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]  # outward
    off = (normal * polygon).sum(axis=1)
    return np.all(points @ normal.T <= off[None, :] - margin, axis=1)


def hexagonal_slots(
    n: int,
    spacing: float,
    *,
    polygon=None,
    center=None,
    radius: float | None = None,
    margin: float = 0.0,
    field: str = "goal_region",
) -> np.ndarray:
    """``n`` points of a hexagonal packing inside a region, nearest its centre first.

    Give either a convex ``polygon`` or a disc (``center``, optional
    ``radius``; without a radius the disc grows until it holds ``n`` slots:
    slots laid around a shared destination point).

    Parameters
    ----------
    n : int
        Slots wanted.
    spacing : float, m
        Distance between neighbouring slots (``>= 2 r_s`` for goals).
    polygon : (M, 2) array_like, m, optional
        Convex region (CCW or CW).
    center : (2,) array_like, m, optional
    radius : float, m, optional
    margin : float, m
        Slots keep this distance from the region's boundary (``r_s`` keeps
        whole robot discs inside).
    field : str
        Name used in error messages.

    Returns
    -------
    (n, 2) float array, m; pairwise ``>= spacing`` apart.

    Raises
    ------
    ValueError
        When the region cannot hold ``n`` slots at that spacing, naming ``field``.
    """
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"{field}: expected a slot count >= 1, got {n!r}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"{field}: expected a spacing > 0, got {spacing!r}")
    if polygon is not None:
        poly = _points(polygon, f"{field}.polygon")
        x, y = poly[:, 0], poly[:, 1]
        if 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) < 0:
            poly = poly[::-1]
        c = poly.mean(axis=0)
        extent = float(np.linalg.norm(poly - c, axis=1).max())
        keep = lambda pts: _inside_convex(pts, poly, margin)  # noqa: E731
    else:
        if center is None:
            raise ValueError(f"{field}: give a polygon or a center (and radius)")
        c = np.asarray(center, dtype=float).reshape(2)
        if radius is None:  # just large enough: the hexagonal density is 2 / (sqrt(3) d^2)
            area = n * np.sqrt(3) / 2 * spacing**2
            extent = float(np.sqrt(area / np.pi)) + 2 * spacing + margin
            keep = None
        else:
            extent = float(radius)
            keep = lambda pts: np.linalg.norm(pts - c, axis=1) <= extent - margin + 1e-12  # noqa: E731
    rows = int(np.ceil(extent / (spacing * np.sqrt(3) / 2))) + 1
    cols = int(np.ceil(extent / spacing)) + 1
    jj, ii = np.meshgrid(np.arange(-rows, rows + 1), np.arange(-cols, cols + 1), indexing="ij")
    lattice = np.stack([(ii + 0.5 * (jj % 2)) * spacing, jj * spacing * np.sqrt(3) / 2], axis=-1).reshape(-1, 2)
    pts = c + lattice
    if keep is not None:
        pts = pts[keep(pts)]
    if len(pts) < n:
        raise ValueError(
            f"{field}: holds {len(pts)} slots at spacing {spacing:g} m (margin {margin:g} m), need {n}; "
            "enlarge the region or reduce the group"
        )
    order = np.lexsort((pts[:, 0], pts[:, 1], np.round(np.linalg.norm(pts - c, axis=1), 9)))
    return pts[order[:n]].copy()


# A 5 x 7 dot font for formations: '#' is a dot.
_FONT = {
    "A": [" ### ", "#   #", "#   #", "#####", "#   #", "#   #", "#   #"],
    "B": ["#### ", "#   #", "#   #", "#### ", "#   #", "#   #", "#### "],
    "C": [" ####", "#    ", "#    ", "#    ", "#    ", "#    ", " ####"],
    "N": ["#   #", "##  #", "# # #", "#  ##", "#   #", "#   #", "#   #"],
    "V": ["#   #", "#   #", "#   #", "#   #", "#   #", " # # ", "  #  "],
    "O": [" ### ", "#   #", "#   #", "#   #", "#   #", "#   #", " ### "],
    "R": ["#### ", "#   #", "#   #", "#### ", "# #  ", "#  # ", "#   #"],
    "S": [" ####", "#    ", "#    ", " ### ", "    #", "    #", "#### "],
    "T": ["#####", "  #  ", "  #  ", "  #  ", "  #  ", "  #  ", "  #  "],
    "X": ["#   #", "#   #", " # # ", "  #  ", " # # ", "#   #", "#   #"],
    " ": ["     "] * 7,
}


def formation_points(text: str, n: int, spacing: float, *, center=(0.0, 0.0)) -> np.ndarray:
    """``n`` goal points spelling ``text`` in a dot font, pairwise ``>= spacing`` apart.

    The letters' strokes (5 x 7 font; letters ``A B C N O R S T V X`` and space)
    are sampled densely, then ``n`` points are picked from that outline by
    farthest-point sampling, so the shape reads at any ``n`` while every pair
    keeps the spacing; the drawing is scaled up until ``n`` such points fit.

    Parameters
    ----------
    text : str
    n : int
        Robots (points) in the formation.
    spacing : float, m
        Minimum distance between points (``>= 2 r_s`` for goals).
    center : (2,) array_like, m

    Returns
    -------
    (n, 2) float array, m
    """
    unknown = sorted({ch for ch in text.upper() if ch not in _FONT})
    if unknown or not text.strip():
        raise ValueError(f"text: expected letters from {''.join(sorted(_FONT)).strip()!r}, got {text!r}")
    dots = []
    for k, ch in enumerate(text.upper()):
        for row, line in enumerate(_FONT[ch]):
            for col, mark in enumerate(line):
                if mark == "#":
                    dots.append((6 * k + col, 6 - row))
    base = np.array(dots, dtype=float)
    base -= base.mean(axis=0)
    # strokes: segments between neighbouring dots (horizontal, vertical, diagonal)
    diff = np.abs(base[:, None, :] - base[None, :, :]).max(axis=2)
    a_idx, b_idx = np.nonzero(np.triu(diff <= 1.0 + 1e-9, k=1))
    c = np.asarray(center, dtype=float).reshape(2)
    scale = spacing
    for _ in range(64):
        # sample every stroke at half the spacing (in metres) at this scale
        k = max(2, int(np.ceil(scale / (0.5 * spacing))) + 1)
        t = np.linspace(0.0, 1.0, k)[:, None, None]
        seg = base[a_idx][None] + t * (base[b_idx] - base[a_idx])[None]
        cloud = np.unique(np.round(np.concatenate([base, seg.reshape(-1, 2)]) * scale, 9), axis=0)
        pts = _farthest_points(cloud, n, spacing)
        if pts is not None:
            return pts + c
        scale *= 1.25
    raise ValueError(f"n: could not place {n} points of {text!r} at spacing {spacing:g} m")


def _farthest_points(cloud: np.ndarray, n: int, spacing: float) -> np.ndarray | None:
    """Farthest-point sample of ``n`` points that are pairwise >= spacing apart, or None."""
    if len(cloud) < n:
        return None
    chosen = [int(np.argmin(np.linalg.norm(cloud - cloud.mean(axis=0), axis=1)))]
    dist = np.linalg.norm(cloud - cloud[chosen[0]], axis=1)
    for _ in range(n - 1):
        k = int(np.argmax(dist))
        if dist[k] < spacing - 1e-12:
            return None
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(cloud - cloud[k], axis=1))
    return cloud[chosen].copy()


@dataclass
class TaskStream:
    """A seeded stream of new goals for lifelong operation.

    Parameters
    ----------
    safety_radius : float, m
        New goals keep ``2 safety_radius`` (plus ``clearance``) from every
        other current goal.
    box : (2, 2) array_like, m, optional
        ``[[xmin, ymin], [xmax, ymax]]``: goals uniform in it.
    stations : (K, 2) array_like, m, optional
        Goals drawn from these points instead (K > number of robots).
    seed : int or None
    clearance : float, m
        Extra distance beyond ``2 safety_radius``.
    inside : callable((M, 2) array) -> (M,) bool, optional
        Extra acceptance test (e.g. free space of a workspace with obstacles).
    """

    safety_radius: float
    box: np.ndarray | None = None
    stations: np.ndarray | None = None
    seed: int | None = 0
    clearance: float = 0.0
    inside: object = None
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        if (self.box is None) == (self.stations is None):
            raise ValueError("lifelong: give exactly one of box or stations")
        if self.box is not None:
            self.box = np.asarray(self.box, dtype=float).reshape(2, 2)
        if self.stations is not None:
            self.stations = _points(self.stations, "lifelong.stations")
        self.rng = np.random.default_rng(self.seed)

    def next_goals(self, current_goals: np.ndarray, robots: np.ndarray) -> np.ndarray:
        """New goals for ``robots`` (rows of ``current_goals``), apart from all others.

        Parameters
        ----------
        current_goals : (N, 2) array, m
        robots : (K,) int array

        Returns
        -------
        (K, 2) array, m
        """
        goals = np.array(current_goals, dtype=float)
        need = 2 * self.safety_radius + self.clearance
        out = np.empty((len(robots), 2))
        for k, i in enumerate(np.asarray(robots, dtype=np.int64)):
            others = np.delete(goals, i, axis=0)
            for _ in range(1000):
                if self.stations is not None:
                    cand = self.stations[self.rng.integers(len(self.stations))]
                else:
                    assert self.box is not None
                    cand = self.rng.uniform(self.box[0], self.box[1])
                if np.linalg.norm(cand - goals[i]) < need:
                    continue  # a task elsewhere
                if len(others) and np.linalg.norm(others - cand, axis=1).min() < need:
                    continue
                if callable(self.inside) and not bool(np.asarray(self.inside(cand[None]))[0]):
                    continue
                break
            else:
                raise ValueError("lifelong: no free goal found in 1000 draws (too many robots for the stations/box?)")
            goals[i] = cand
            out[k] = cand
        return out
