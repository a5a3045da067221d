"""Sensing: what each robot believes about itself and its neighbours.

Notation (one step, robot ``i`` observing neighbour ``j``)::

    p_i            true position of robot i (m)
    p_hat_i        = p_i + e_ii               its own position estimate
    q_ij           = p_j(t - k) + e_ij        its estimate of neighbour j (k = delay_steps)
    d_hat_ij       = q_ij - p_hat_i           the relative position robot i believes

The errors ``e`` are independent per observer and per pair (decentralised
sensing: no two robots share a snapshot): Gaussian ``N(0, sigma^2 I)``
(``noise_std``) or uniform in the disc of radius ``b`` (``noise_bound``).
Only neighbours within ``range`` (true distance) are seen; the own position
is current (odometry), neighbours are ``delay_steps`` old.

:class:`SensingModel` holds the parameters (validated once);
:class:`Sensor` holds the state of a run (random generator, position
history for the delay) and draws :class:`Estimates` for every observer-neighbour
pair at once. The cells built from estimates live in
:mod:`bvcnav.uncertain_cells`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["SensingModel", "Sensor", "Estimates", "SENSING_KEYS"]

#: Keys of the ``[sensing]`` TOML table.
SENSING_KEYS = ("noise_std", "noise_bound", "range", "delay_steps", "collision_probability", "seed", "compensate")


def _nonneg(value, name: str, *, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if math.isnan(v) or v < 0 or (math.isinf(v) and not allow_inf):
        want = "a number >= 0 (inf allowed)" if allow_inf else "a finite number >= 0"
        raise ValueError(f"{name}: expected {want}, got {v}")
    return v


def _covariances(value) -> np.ndarray:
    """(N, 2, 2) read-only float copy of ``value``: finite, symmetric, positive semi-definite."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"sensing.noise_cov: expected real numbers, got dtype {arr.dtype}")
    arr = np.array(arr, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (2, 2) or len(arr) == 0:
        raise ValueError(f"sensing.noise_cov: expected an array of shape (N, 2, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("sensing.noise_cov: expected finite numbers, got inf or nan")
    scale = np.abs(arr).max(axis=(1, 2))
    asym = np.abs(arr[:, 0, 1] - arr[:, 1, 0]) > 1e-12 * np.maximum(scale, 1e-300)
    if asym.any():
        i = int(np.flatnonzero(asym)[0])
        raise ValueError(f"sensing.noise_cov[{i}]: expected a symmetric matrix, got {arr[i].tolist()}")
    arr[:, 1, 0] = arr[:, 0, 1]
    a, b, c = arr[:, 0, 0], arr[:, 0, 1], arr[:, 1, 1]
    low = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)  # smallest eigenvalue
    bad = low < -1e-12 * np.maximum(scale, 1e-300)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"sensing.noise_cov[{i}]: expected a positive semi-definite matrix (m^2), got {arr[i].tolist()}"
        )
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class SensingModel:
    """Noisy, range-limited, delayed sensing of neighbours (validated on construction).

    Parameters
    ----------
    noise_std : float, m
        Gaussian noise: every position estimate is off by ``N(0, sigma^2 I)``
        (isotropic, per coordinate). Exclusive with ``noise_bound``.
    noise_bound : float, m
        Bounded noise: every estimate is off by at most ``b`` (drawn
        uniformly in the disc; the cells hold for *any* error in it).
    range : float, m
        A robot sees only neighbours within this true distance (inf: all).
    delay_steps : int
        Neighbour estimates are this many steps old.
    noise_cov : (N, 2, 2) array_like, m^2, optional
        Gaussian noise with a covariance per robot (API only): every estimate
        of robot ``k``'s position (its own and its neighbours') is off by
        ``N(0, noise_cov[k])``; symmetric positive semi-definite. Exclusive
        with ``noise_std`` and ``noise_bound``; the run must have N robots.
    collision_probability : float
        ``delta`` in (0, 0.5): the chance-constrained cells (Gaussian noise)
        keep the probability that a pair collides in one step below it.
    seed : int
        Seeds the noise of a run.
    compensate : bool
        Grow the buffers for the noise and delay (default). False builds
        plain buffered Voronoi cells from the same estimates: the baseline
        that collides under noise.

    Raises
    ------
    ValueError
        Naming the field: ``sensing.noise_std: expected a finite number >= 0, got -1.0``.
    """

    noise_std: float = 0.0
    noise_bound: float = 0.0
    range: float = math.inf
    delay_steps: int = 0
    collision_probability: float = 1e-2
    seed: int = 0
    compensate: bool = True
    noise_cov: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("noise_std", _nonneg(self.noise_std, "sensing.noise_std"))
        set_("noise_bound", _nonneg(self.noise_bound, "sensing.noise_bound"))
        if self.noise_std > 0 and self.noise_bound > 0:
            raise ValueError("sensing.noise_bound: give either noise_std (Gaussian) or noise_bound (bounded), not both")
        if self.noise_cov is not None:
            if self.noise_std > 0 or self.noise_bound > 0:
                raise ValueError("sensing.noise_cov: give one of noise_std, noise_bound or noise_cov, not several")
            set_("noise_cov", _covariances(self.noise_cov))
        set_("range", _nonneg(self.range, "sensing.range", allow_inf=True))
        if self.range == 0:
            raise ValueError("sensing.range: expected a number > 0 (inf: unlimited), got 0")
        k = self.delay_steps
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"sensing.delay_steps: expected an integer >= 0, got {k!r}")
        set_("delay_steps", int(k))
        delta = self.collision_probability
        if isinstance(delta, bool) or not isinstance(delta, (int, float, np.floating)) or not 0 < delta < 0.5:
            raise ValueError(f"sensing.collision_probability: expected a number in (0, 0.5), got {delta!r}")
        set_("collision_probability", float(delta))
        s = self.seed
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ValueError(f"sensing.seed: expected an integer >= 0, got {s!r}")
        set_("seed", int(s))
        if not isinstance(self.compensate, (bool, np.bool_)):
            raise ValueError(f"sensing.compensate: expected true or false, got {self.compensate!r}")
        set_("compensate", bool(self.compensate))

    def __eq__(self, other) -> bool:
        if not isinstance(other, SensingModel):
            return NotImplemented
        names = [f.name for f in fields(self) if f.name != "noise_cov"]
        if any(getattr(self, k) != getattr(other, k) for k in names):
            return False
        a, b = self.noise_cov, other.noise_cov
        return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))

    __hash__ = None  # type: ignore[assignment]

    @property
    def kind(self) -> str:
        """``"gaussian"``, ``"bounded"`` or ``"exact"`` (no noise)."""
        if self.noise_std > 0 or self.noise_cov is not None:
            return "gaussian"
        return "bounded" if self.noise_bound > 0 else "exact"

    @property
    def noise_scale(self) -> float:
        """Largest standard deviation of an estimate in any direction (Gaussian), m."""
        if self.noise_cov is None:
            return self.noise_std
        a, b, c = self.noise_cov[:, 0, 0], self.noise_cov[:, 0, 1], self.noise_cov[:, 1, 1]
        return float(np.sqrt(np.max(0.5 * (a + c) + np.hypot(0.5 * (a - c), b))))

    def covariances(self, n: int) -> np.ndarray | None:
        """(n, 2, 2) per-robot covariances, m^2, or None for isotropic ``noise_std``.

        Raises
        ------
        ValueError
            When ``noise_cov`` is given for a different number of robots.
        """
        if self.noise_cov is None:
            return None
        if len(self.noise_cov) != n:
            raise ValueError(
                f"sensing.noise_cov: expected one covariance per robot ({n}, 2, 2), got {self.noise_cov.shape}"
            )
        return self.noise_cov

    @classmethod
    def from_dict(cls, table: dict, prefix: str = "sensing") -> SensingModel:
        """From a ``[sensing]`` TOML table; unknown keys raise ``ValueError`` naming them."""
        if not isinstance(table, dict):
            raise ValueError(f"{prefix}: expected a table, got {type(table).__name__}")
        for key in table:
            if key not in SENSING_KEYS:
                raise ValueError(f"{prefix}.{key}: unknown key (allowed: {', '.join(sorted(SENSING_KEYS))})")
        return cls(**table)


@dataclass(frozen=True, eq=False)
class Estimates:
    """One step's estimates of every observer, packed by observer (CSR).

    Attributes
    ----------
    own : (N, 2) float array, m
        Each robot's estimate of its own position ``p_hat_i``.
    ptr, idx : (N + 1,) and (E,) int64 arrays
        Robot ``i`` sees neighbours ``idx[ptr[i]:ptr[i + 1]]``.
    relative : (E, 2) float array, m
        ``d_hat_ij = q_ij - p_hat_i`` for every seen pair, in the same order.
    """

    own: np.ndarray
    ptr: np.ndarray
    idx: np.ndarray
    relative: np.ndarray


def _disc(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """(n, 2) points uniform in the disc of ``radius`` (m)."""
    r = radius * np.sqrt(rng.random(n))
    a = rng.random(n) * (2 * np.pi)
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)


def _psd_factors(cov: np.ndarray) -> np.ndarray:
    """(N, 2, 2) ``L`` with ``L L' = cov`` (symmetric square roots; semi-definite allowed)."""
    vals, vecs = np.linalg.eigh(cov)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))[:, None, :]


class Sensor:
    """The sensing state of one run: random generator and the delayed history.

    Parameters
    ----------
    model : SensingModel
    rng : np.random.Generator, int or None
        Default: ``model.seed``.
    """

    def __init__(self, model: SensingModel, rng: np.random.Generator | int | None = None) -> None:
        if not isinstance(model, SensingModel):
            raise ValueError(f"sensing: expected a SensingModel, got {type(model).__name__}")
        self.model = model
        self.rng = np.random.default_rng(model.seed if rng is None else rng)
        self._history: deque[np.ndarray] = deque(maxlen=model.delay_steps + 1)
        self._factors: np.ndarray | None = None if model.noise_cov is None else _psd_factors(model.noise_cov)

    def record(self, positions: np.ndarray) -> None:
        """Note the true positions of a new step (once per step; the fleet size resets the history)."""
        p = np.array(positions, dtype=float)
        if self._history and self._history[-1].shape != p.shape:
            self._history.clear()  # robots joined or left: no delayed view of the new fleet
        if not self._history or not np.array_equal(self._history[-1], p):
            self._history.append(p)

    def delayed(self) -> np.ndarray:
        """(N, 2) the positions ``delay_steps`` ago (the oldest recorded before that many steps ran), m."""
        return self._history[0]

    def _noise(self, n: int, robots: np.ndarray | None = None) -> np.ndarray:
        """(n, 2) errors of estimates of ``robots`` (their covariances), m."""
        m = self.model
        factors = self._factors
        if factors is not None and robots is not None:
            z = self.rng.normal(0.0, 1.0, (n, 2, 1))
            return np.matmul(factors[robots], z)[:, :, 0]
        if m.kind == "gaussian":
            return self.rng.normal(0.0, m.noise_std, (n, 2))
        if m.kind == "bounded":
            return _disc(self.rng, n, m.noise_bound)
        return np.zeros((n, 2))

    def observe(self, positions, ptr: np.ndarray, idx: np.ndarray) -> Estimates:
        """Every robot's estimates of itself and of its neighbours ``idx[ptr[i]:ptr[i + 1]]``.

        Parameters
        ----------
        positions : (N, 2) array_like, m
            True positions now (recorded for the delay).
        ptr, idx : CSR int arrays
            The pairs seen (already limited to the sensing range).

        Returns
        -------
        Estimates
        """
        p = np.array(positions, dtype=float)
        self.record(p)
        self.model.covariances(len(p))  # one per robot present
        own = p + self._noise(len(p), np.arange(len(p)))
        rows = np.repeat(np.arange(len(p)), np.diff(ptr))
        seen = self.delayed()[idx] + self._noise(len(idx), np.asarray(idx, dtype=np.int64))
        return Estimates(own, np.asarray(ptr, dtype=np.int64), np.asarray(idx, dtype=np.int64), seen - own[rows])

    def snapshot(self, positions) -> np.ndarray:
        """(N, 2) one shared estimate of every robot: its position ``delay_steps`` ago plus its noise, m.

        For controllers that take one position per robot (ORCA through RVO2):
        robot ``j`` is seen by everyone at ``p_j(t - k) + e_j``. Per pair the
        relative error ``e_j - e_i`` has the distribution of the cells'
        ``e_ij - e_ii`` (no delay); the errors are shared by all observers, and
        with a delay the robot's own position is as old as its neighbours'.

        Parameters
        ----------
        positions : (N, 2) array_like, m
            True positions now (recorded for the delay).
        """
        p = np.array(positions, dtype=float)
        self.record(p)
        self.model.covariances(len(p))
        return self.delayed() + self._noise(len(p), np.arange(len(p)))
