"""Per-robot observation vectors, built for all robots at once.

Robot ``i`` observes the concatenation, in this order, of the features listed
in :attr:`ObservationConfig.features` (SI units, relative quantities in the
world frame)::

    position    p_i                                   2    m
    velocity    v_i = (p_i[t] - p_i[t-1]) / dt        2    m/s (executed, after the shield)
    goal        g_i - p_i                             2    m
    neighbours  K x (p_j - p_i, v_j - v_i, present)   5K   m, m/s, 0/1  (K nearest, nearest first)
    cell        rays:       R distances from p_i along the directions 2 pi r / R
                            to the boundary of BVC_i, capped at ``sensing_range``   R   m
                halfplanes: E x (n_k, d_k, present), the E nearest edges of
                            BVC_i = {x : n_k . x <= b_k}, with d_k = b_k - n_k . p_i
                            >= 0 capped at ``sensing_range``, nearest first        4E  -, m, 0/1

Missing neighbours (fewer than K other robots) and edges (cells with fewer
than E edges) are zero rows with ``present = 0``; an empty cell (only in an
already colliding configuration) has zero ray distances and no edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cells import Cells
from ..geometry.halfplanes import cell_halfplanes

__all__ = ["FEATURES", "ObservationConfig", "observation_bounds", "observations"]

#: Observation features, in the order they are concatenated.
FEATURES = ("position", "velocity", "goal", "neighbours", "cell")
_CELL_KINDS = ("rays", "halfplanes")


@dataclass(frozen=True)
class ObservationConfig:
    """What each robot observes.

    Attributes
    ----------
    features : tuple of str
        A subset of :data:`FEATURES` (concatenated in the order of :data:`FEATURES`).
    k_neighbours : int
        K, nearest neighbours observed (``neighbours`` feature).
    cell : {"rays", "halfplanes"}
        Form of the ``cell`` feature.
    n_rays : int
        R, rays of the ``rays`` form.
    max_edges : int
        E, edges of the ``halfplanes`` form.
    sensing_range : float or None, m
        Cap of ray and edge distances; default ``10 max_speed dt`` (ten full steps).
    """

    features: tuple[str, ...] = FEATURES
    k_neighbours: int = 4
    cell: str = "rays"
    n_rays: int = 8
    max_edges: int = 8
    sensing_range: float | None = None

    def __post_init__(self) -> None:
        feats = tuple(self.features)
        for f in feats:
            if f not in FEATURES:
                raise ValueError(f"observation.features: unknown feature {f!r} (valid: {', '.join(FEATURES)})")
        if not feats:
            raise ValueError("observation.features: expected at least one feature")
        object.__setattr__(self, "features", tuple(f for f in FEATURES if f in feats))
        if self.cell not in _CELL_KINDS:
            raise ValueError(f"observation.cell: expected one of {', '.join(_CELL_KINDS)}, got {self.cell!r}")
        for name in ("k_neighbours", "n_rays", "max_edges"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"observation.{name}: expected an integer >= 1, got {value!r}")
        r = self.sensing_range
        if r is not None and not (isinstance(r, int | float) and np.isfinite(r) and r > 0):
            raise ValueError(f"observation.sensing_range: expected a number > 0 m or None, got {r!r}")

    @classmethod
    def of(cls, value) -> ObservationConfig:
        """``value`` as a config: an ObservationConfig, a dict of its fields, or None (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            valid = cls.__dataclass_fields__
            for key in value:
                if key not in valid:
                    raise ValueError(f"observation: unknown option {key!r} (valid: {', '.join(valid)})")
            return cls(**value)
        raise ValueError(f"observation: expected ObservationConfig, dict or None, got {type(value).__name__}")

    def range_for(self, max_speed: float, dt: float) -> float:
        """The sensing range in m for a scenario's ``max_speed * dt``."""
        return float(self.sensing_range) if self.sensing_range is not None else 10.0 * max_speed * dt

    def size(self) -> int:
        """D, length of one robot's observation vector."""
        cell = self.n_rays if self.cell == "rays" else 4 * self.max_edges
        sizes = {"position": 2, "velocity": 2, "goal": 2, "neighbours": 5 * self.k_neighbours, "cell": cell}
        return sum(sizes[f] for f in self.features)


def observation_bounds(config: ObservationConfig, max_speed: float, sensing_range: float):
    """(low, high) float32 arrays of shape (D,) bounding every observation vector."""
    inf = np.inf
    parts: list[tuple[list[float], list[float]]] = []
    for f in config.features:
        if f in ("position", "goal"):
            parts.append(([-inf] * 2, [inf] * 2))
        elif f == "velocity":
            parts.append(([-max_speed] * 2, [max_speed] * 2))
        elif f == "neighbours":
            lo = [-inf, -inf, -2 * max_speed, -2 * max_speed, 0.0]
            hi = [inf, inf, 2 * max_speed, 2 * max_speed, 1.0]
            parts.append((lo * config.k_neighbours, hi * config.k_neighbours))
        elif config.cell == "rays":
            parts.append(([0.0] * config.n_rays, [sensing_range] * config.n_rays))
        else:
            parts.append(([-1.0, -1.0, 0.0, 0.0] * config.max_edges, [1.0, 1.0, sensing_range, 1.0] * config.max_edges))
    low = np.concatenate([np.asarray(lo, dtype=np.float32) for lo, _ in parts])
    high = np.concatenate([np.asarray(hi, dtype=np.float32) for _, hi in parts])
    return low, high


def _nearest(p: np.ndarray, k: int, n_blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, k) indices of each robot's k nearest others in its block, nearest first, and a presence mask.

    The robots form ``n_blocks`` consecutive blocks of equal size (stacked environments).
    """
    n = len(p)
    m = n // n_blocks
    kk = min(k, m - 1)
    base = (np.arange(n_blocks) * m)[:, None, None]
    if m <= 64:  # all pairs within each block: (B, m, m)
        x, y = p[:, 0].reshape(n_blocks, m), p[:, 1].reshape(n_blocks, m)
        d2 = (x[:, :, None] - x[:, None, :]) ** 2 + (y[:, :, None] - y[:, None, :]) ** 2
        d2[:, np.arange(m), np.arange(m)] = np.inf
        if kk < m - 1:  # the kk smallest, unordered, then ordered below
            part = np.argpartition(d2, kk - 1, axis=2)[:, :, :kk]
        else:  # every other robot (the robot itself, at inf, sorts last)
            part = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]
        order = np.argsort(np.take_along_axis(d2, part, axis=2), axis=2, kind="stable")
        idx = (np.take_along_axis(part, order, axis=2) + base).reshape(n, kk)
    else:  # large crowds: a k-d tree per block
        from scipy.spatial import cKDTree

        idx = np.concatenate(
            [
                np.asarray(cKDTree(q).query(q, kk + 1)[1]).reshape(m, kk + 1)[:, 1:] + b * m
                for b, q in enumerate(p.reshape(n_blocks, m, 2))
            ]
        )
    ok = np.ones((n, kk), dtype=bool)
    if kk < k:
        idx = np.pad(idx, ((0, 0), (0, k - kk)))
        ok = np.pad(ok, ((0, 0), (0, k - kk)))
    return idx, ok


def _cell_features(cells: Cells, p: np.ndarray, config: ObservationConfig, sensing_range: float) -> np.ndarray:
    """(N, R) ray distances or (N, 4E) edge rows of each robot's cell."""
    hp = cell_halfplanes(cells)
    assert hp.origin is not None and hp.b_local is not None
    # distance from p_i to each edge line, accurate in the cell's local frame
    d = hp.b_local - np.einsum("nkc,nc->nk", hp.A, p - hp.origin)
    d = np.where(hp.mask, np.maximum(d, 0.0), np.inf)
    n = len(p)
    if config.cell == "rays":
        ang = 2 * np.pi * np.arange(config.n_rays) / config.n_rays
        u = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (R, 2)
        cos = np.einsum("nkc,rc->nrk", hp.A, u)  # n_k . u_r
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(cos > 1e-12, d[:, None, :] / cos, np.inf)  # ray hits edge line k at t
        rays = np.minimum(t.min(axis=2), sensing_range)
        rays[hp.empty] = 0.0
        return rays
    e = config.max_edges
    order = np.argsort(d, axis=1, kind="stable")[:, :e]
    dd = np.take_along_axis(d, order, axis=1)
    nrm = np.take_along_axis(hp.A, order[:, :, None], axis=1)
    present = np.isfinite(dd) & ~hp.empty[:, None]
    out = np.zeros((n, e, 4))
    k = order.shape[1]
    out[:, :k, 0:2] = np.where(present[:, :, None], nrm, 0.0)
    out[:, :k, 2] = np.where(present, np.minimum(dd, sensing_range), 0.0)
    out[:, :k, 3] = present
    return out.reshape(n, 4 * e)


def observations(
    config: ObservationConfig,
    positions: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    cells: Cells | None,
    *,
    max_speed: float,
    sensing_range: float,
    n_blocks: int = 1,
) -> np.ndarray:
    """Observation vectors of all robots (module docstring).

    Parameters
    ----------
    config : ObservationConfig
    positions, velocities, goals : (N, 2) float arrays, m, m/s, m
    cells : Cells or None
        Buffered Voronoi cells of ``positions`` (needed with the ``cell`` feature).
    max_speed : float, m/s
        Velocities are clipped to ``[-max_speed, max_speed]`` (relative ones to twice that).
    sensing_range : float, m
    n_blocks : int
        Environments stacked in the rows (consecutive blocks of ``N / n_blocks``
        robots); neighbours come from the robot's own block.

    Returns
    -------
    (N, D) float32 array, D = ``config.size()``.
    """
    p, v, g = positions, velocities, goals
    n = len(p)
    cols: list[np.ndarray] = []
    for f in config.features:
        if f == "position":
            cols.append(p)
        elif f == "velocity":
            cols.append(np.clip(v, -max_speed, max_speed))
        elif f == "goal":
            cols.append(g - p)
        elif f == "neighbours":
            idx, ok = _nearest(p, config.k_neighbours, n_blocks)
            rel_p = np.where(ok[:, :, None], p[idx] - p[:, None, :], 0.0)
            rel_v = np.where(ok[:, :, None], np.clip(v[idx] - v[:, None, :], -2 * max_speed, 2 * max_speed), 0.0)
            cols.append(np.concatenate([rel_p, rel_v, ok[:, :, None]], axis=2).reshape(n, -1))
        else:
            if cells is None:
                raise ValueError("cells: the 'cell' observation feature needs the cells of the positions")
            cols.append(_cell_features(cells, p, config, sensing_range))
    return np.concatenate(cols, axis=1).astype(np.float32)
