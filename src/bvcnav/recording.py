"""What a run keeps of its configurations: every K-th, in memory or streamed to disk.

A run of T steps passes through configurations ``p_0 .. p_T`` (each ``(N_t,
2)``, ``N_t`` robots present at step t, identified by their ids). A
:class:`Recording` keeps the configurations of the steps::

    kept = {t : t mod K == 0}  U  {T}  U  {steps at which a result was taken}

(``K = record_every``), with the target of each kept step and, optionally,
its cells, headings and router regions. The newest configuration (the
*tail*) stays in memory until the next step makes it final: measured
positions (``Simulator.step(positions)``) and joining robots replace it.

With ``to=DIR`` the kept rows are appended to raw files in ``DIR`` as they
become final (one configuration in memory, whatever T), and
:meth:`Channel.stacked` returns read-only :class:`numpy.memmap` views of them.
Quantities that need every step (path length, smoothness, collision rates
of sensed runs) are accumulated by :class:`MotionAccumulator` as each
configuration becomes final, never from the thinned rows.

Files in ``DIR`` (little-endian, C order, rows in the order of ``steps``)::

    positions.f64  (sum N_t, 2) float64   m
    ids.i64        (sum N_t,)   int64     robot id of each position row
    targets.f64    (sum N'_t, 2) float64  m, target of each kept step but the last
    target_ids.i64 (sum N'_t,)  int64
    headings.f64   (sum N_t,)   float64   rad (robots with headings)
    regions.i32    (sum N_t,)   int32     router region (worlds with regions)
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

__all__ = ["Channel", "MotionAccumulator", "Recording", "record_every_arg", "record_to_arg"]


def record_every_arg(value) -> int:
    """``record_every`` as an int >= 1; ValueError naming it otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"record_every: expected an integer >= 1, got {value!r}")
    return int(value)


def record_to_arg(value) -> Path | None:
    """``record_to`` as a directory path (created), or None; ValueError naming it otherwise."""
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)) or str(value).strip() == "" or "\0" in str(value):
        raise ValueError(f"record_to: expected a directory path, got {value!r}")
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise ValueError(f"record_to: {path} exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    return path


class Channel:
    """Ragged rows ``(N_t, *shape)`` of one recorded quantity, in memory or in a file.

    Parameters
    ----------
    dtype : numpy dtype
    shape : tuple
        Trailing shape of a row's items (``(2,)`` for points, ``()`` for scalars).
    path : Path, optional
        Append the rows to this file (truncated first) instead of keeping them.

    In memory the rows are kept as given (not copied): pass arrays nobody
    mutates afterwards.
    """

    def __init__(self, dtype, shape: tuple = (), path: Path | None = None):
        self.dtype = np.dtype(dtype)
        self.shape = tuple(shape)
        self.path = path
        self.lengths: list[int] = []  # N_t of each row
        self._rows: list[np.ndarray] = []
        self._offset = 0  # bytes before the last row
        self._file = None
        if path is not None:
            self._file = open(path, "w+b")  # closed in close() or when collected

    def __len__(self) -> int:
        return len(self.lengths)

    @property
    def in_memory(self) -> int:
        """Rows held in memory (0 when streaming)."""
        return len(self._rows)

    def append(self, row: np.ndarray) -> None:
        """Add a row (copied in memory, or written to the file)."""
        row = np.ascontiguousarray(row, dtype=self.dtype)
        if self._file is None:
            self._rows.append(row)
        else:
            self._offset = self._file.seek(0, os.SEEK_END)
            self._file.write(row.data)
        self.lengths.append(len(row))

    def replace_last(self, row: np.ndarray) -> None:
        """Overwrite the last row (it may grow: robots joined)."""
        row = np.ascontiguousarray(row, dtype=self.dtype)
        if self._file is None:
            self._rows[-1] = row
        else:
            self._file.seek(self._offset)
            self._file.write(row.data)
        self.lengths[-1] = len(row)

    def _flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def stacked(self) -> np.ndarray:
        """``(M, N, *shape)`` of rows of equal length: a stack in memory, a read-only memmap on disk."""
        m = len(self.lengths)
        n = self.lengths[0] if m else 0
        if self._file is None:
            return np.stack(self._rows) if m else np.empty((0, n, *self.shape), self.dtype)
        self._flush()
        if m == 0 or n == 0 or self.path is None:
            return np.empty((m, n, *self.shape), self.dtype)
        return np.memmap(self.path, dtype=self.dtype, mode="r", shape=(m, n, *self.shape))

    def rows(self):
        """Iterate over the rows (read from the file when streaming)."""
        if self._file is None:
            yield from self._rows
            return
        self._flush()
        assert self.path is not None
        size = self.dtype.itemsize * math.prod(self.shape)
        start = 0
        for n in self.lengths:
            if n == 0:
                yield np.empty((0, *self.shape), self.dtype)
                continue
            yield np.memmap(self.path, dtype=self.dtype, mode="r", offset=start, shape=(n, *self.shape))
            start += n * size

    def padded(self, ids: Channel, width: int, fill, name: str) -> np.ndarray:
        """``(M, width, *shape)``: row t scattered to the columns ``ids`` row t; ``fill`` elsewhere.

        In memory an array; when streaming a new ``.npy`` memmap ``name`` next to the file.
        """
        shape = (len(self.lengths), width, *self.shape)
        if self._file is None:
            out = np.full(shape, fill, dtype=self.dtype)
        else:
            assert self.path is not None
            out = np.lib.format.open_memmap(self.path.with_name(name), mode="w+", dtype=self.dtype, shape=shape)
            out[...] = fill
        for t, (i, q) in enumerate(zip(ids.rows(), self.rows())):
            out[t, i] = q
        if isinstance(out, np.memmap):
            out.flush()
        return out

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


class MotionAccumulator:
    """Path lengths and smoothness over every configuration, accumulated one step at a time.

    The same arithmetic as :func:`bvcnav.metrics.path_lengths` (so path
    lengths are bit-identical to those of the whole trajectory) and as
    :func:`bvcnav.smoothness.smoothness` (finite differences of the padded
    trajectory; the means are summed with :func:`math.fsum`, so they agree
    with numpy's pairwise sum to rounding). Robots are columns by id; NaN
    where a robot is absent, so differences through an absence add nothing.

    Parameters
    ----------
    dt : float, s
    sensing : SensedCells, optional
        Also count :func:`bvcnav.metrics.collision_rate` pair-steps.
    scenario_of : callable, optional
        The scenario of the current fleet (for the sensing model).
    """

    def __init__(self, dt: float, sensing=None, scenario_of=None):
        self.dt = float(dt)
        self.lengths = np.zeros(0)
        self._last: np.ndarray | None = None  # (m, 2) newest final configuration, NaN absent
        self._d1: np.ndarray | None = None  # first difference ending at it
        self._d2: np.ndarray | None = None  # second difference ending at it
        self._sq: dict[str, list[float]] = {"mean_sq_accel": [], "mean_sq_jerk": []}  # per-step sums
        self._count = {"mean_sq_accel": 0, "mean_sq_jerk": 0}
        self._sensing, self._scenario_of = sensing, scenario_of
        self._collision_counts: dict[str, int] = {}

    @staticmethod
    def _grow(a: np.ndarray | None, m: int) -> np.ndarray | None:
        if a is None or len(a) >= m:
            return a
        return np.concatenate([a, np.full((m - len(a), *a.shape[1:]), np.nan)])

    def add(self, p: np.ndarray, ids: np.ndarray, width: int) -> None:
        """Fold in the next final configuration: ``p[k]`` is robot ``ids[k]``'s position; ``width`` ids so far."""
        c = np.full((width, 2), np.nan)
        c[ids] = p
        if len(self.lengths) < width:
            self.lengths = np.concatenate([self.lengths, np.zeros(width - len(self.lengths))])
        if self._last is not None:
            last = self._grow(self._last, width)
            assert last is not None
            d1 = c - last
            step = np.linalg.norm(d1, axis=1)
            self.lengths += np.where(np.isnan(step), 0.0, step)  # as np.nansum over the steps
            if self._sensing is not None:
                self._count_collisions(np.stack([last, c]))
            d1p = self._grow(self._d1, width)
            d2 = None
            if d1p is not None:
                d2 = d1 - d1p
                self._fold("mean_sq_accel", d2 / self.dt**2)
                d2p = self._grow(self._d2, width)
                if d2p is not None:
                    self._fold("mean_sq_jerk", (d2 - d2p) / self.dt**3)
            self._d1, self._d2 = d1, d2
        self._last = c

    def _fold(self, key: str, d: np.ndarray) -> None:
        sq = np.einsum("nd,nd->n", d, d)
        present = sq[np.isfinite(sq)]
        self._sq[key].append(float(present.sum()))
        self._count[key] += len(present)

    def _count_collisions(self, pair: np.ndarray) -> None:
        assert self._scenario_of is not None
        got = self._sensing.metrics(pair, self._scenario_of())
        for key, value in got.items():
            if not key.startswith("collision_rate"):
                self._collision_counts[key] = self._collision_counts.get(key, 0) + int(value)

    def smoothness(self) -> dict:
        """``mean_sq_accel``, ``mean_sq_jerk`` of the configurations so far (0.0 with too few)."""
        return {k: math.fsum(v) / self._count[k] if self._count[k] else 0.0 for k, v in self._sq.items()}

    def collision_rates(self) -> dict:
        """The :func:`bvcnav.metrics.collision_rate` dict of the configurations so far (sensed runs)."""
        c = self._collision_counts
        out = {
            "collision_rate": c.get("collision_pair_steps", 0) / c["pair_steps"] if c.get("pair_steps") else 0.0,
            "pair_steps": c.get("pair_steps", 0),
            "collision_pair_steps": c.get("collision_pair_steps", 0),
        }
        if "near_pair_steps" in c:
            near, hit = c["near_pair_steps"], c["near_collision_pair_steps"]
            out |= {
                "collision_rate_near": hit / near if near else 0.0,
                "near_pair_steps": near,
                "near_collision_pair_steps": hit,
            }
        return out

    def copy(self) -> MotionAccumulator:
        """An independent copy (to fold in a provisional tail for a result)."""
        new = object.__new__(MotionAccumulator)
        new.__dict__.update(self.__dict__)
        new.lengths = self.lengths.copy()
        new._sq = {k: list(v) for k, v in self._sq.items()}
        new._count = dict(self._count)
        new._collision_counts = dict(self._collision_counts)
        return new


class Recording:
    """The recorded configurations of one run (module docstring): keep policy, channels, tail.

    Parameters
    ----------
    every : int
        Keep every ``every``-th configuration (and the first and the last).
    to : Path, optional
        Stream the kept rows into this directory instead of memory.
    dt : float, s
    headings, regions, cells : bool
        Whether configurations carry headings, router regions, cells.
    sensing : SensedCells, optional
        Count collision-rate pair-steps online (thinned or streamed runs).
    scenario_of : callable, optional
        The scenario of the current fleet (for ``sensing``).
    """

    def __init__(
        self,
        every: int,
        to: Path | None,
        dt: float,
        *,
        headings: bool,
        regions: bool,
        cells: bool,
        sensing=None,
        scenario_of=None,
    ):
        self.every = every
        self.to = to

        def channel(name: str, dtype, shape: tuple = ()) -> Channel:
            return Channel(dtype, shape, None if to is None else to / name)

        self.positions = channel("positions.f64", np.float64, (2,))
        self.ids = channel("ids.i64", np.int64)
        self.targets = channel("targets.f64", np.float64, (2,))
        self.target_ids = channel("target_ids.i64", np.int64)
        self.headings = channel("headings.f64", np.float64) if headings else None
        self.regions = channel("regions.i32", np.int32) if regions else None
        self.cells: list | None = [] if cells else None
        self.steps: list[int] = []  # step index of each kept configuration
        #: exact motion metrics over every configuration, when rows are thinned or on disk
        self.motion = MotionAccumulator(dt, sensing, scenario_of) if every > 1 or to is not None else None
        self._tail: dict = {}
        self._pinned = False  # the tail is already a kept row (a result was taken at its step)
        self._first_ids: np.ndarray | None = None
        self.uniform = True  # every kept row has the first row's robots (the same ids object)

    @property
    def thinned(self) -> bool:
        """Whether rows are kept selectively or on disk (metrics then come from :attr:`motion`)."""
        return self.motion is not None

    def _channels(self):
        return (
            ("positions", self.positions),
            ("ids", self.ids),
            ("headings", self.headings),
            ("regions", self.regions),
        )

    def start(self, positions, ids, headings=None, regions=None) -> None:
        """Configuration 0 becomes the tail."""
        self._first_ids = ids
        self._tail = {"step": 0, "positions": positions, "ids": ids, "headings": headings, "regions": regions}

    def set_tail(self, **fields) -> None:
        """Replace fields of the newest configuration (measured positions, robots joined)."""
        self._tail.update(fields)
        if self._pinned:
            for name, ch in self._channels():
                if ch is not None and name in fields:
                    ch.replace_last(fields[name])
            if "ids" in fields:
                self.uniform = self.uniform and fields["ids"] is self._first_ids

    def measure_tail(self, ids: np.ndarray, positions: np.ndarray) -> None:
        """Measured positions of the robots ``ids`` replace theirs in the tail.

        Robots removed since the tail was made keep their last position there
        (their trajectory ends at this step).
        """
        tail_ids = self._tail["ids"]
        if tail_ids is ids or np.array_equal(tail_ids, ids):
            self.set_tail(positions=positions)
            return
        merged = np.array(self._tail["positions"], dtype=float)
        merged[np.searchsorted(tail_ids, ids)] = positions  # ids ascend: robots join with new, larger ids
        self.set_tail(positions=merged)

    def log_step(self, targets, target_ids, cells=None) -> None:
        """The targets (and cells) of the step now run from the tail."""
        self._tail["targets"], self._tail["target_ids"], self._tail["cells"] = targets, target_ids, cells

    def push(self, positions, ids, width: int, headings=None, regions=None) -> None:
        """The next configuration: the tail becomes final (kept or dropped), this one the tail."""
        tail = self._tail
        if self.motion is not None:
            self.motion.add(tail["positions"], tail["ids"], width)
        if self._pinned or tail["step"] % self.every == 0:
            if not self._pinned:
                self._write_config(tail)
            self.targets.append(tail["targets"])
            self.target_ids.append(tail["target_ids"])
            if self.cells is not None:
                self.cells.append(tail["cells"])
        step = tail["step"] + 1
        self._tail = {"step": step, "positions": positions, "ids": ids, "headings": headings, "regions": regions}
        self._pinned = False

    def _write_config(self, tail: dict) -> None:
        for name, ch in self._channels():
            if ch is not None:
                ch.append(tail[name])
        self.uniform = self.uniform and tail["ids"] is self._first_ids
        self.steps.append(tail["step"])

    def pin(self) -> None:
        """Make the tail a kept row (a result is taken now); it stays replaceable until the next step."""
        if not self._pinned:
            self._write_config(self._tail)
            self._pinned = True

    def motion_with_tail(self, width: int) -> MotionAccumulator | None:
        """The motion metrics including the tail (the run's state is not changed)."""
        if self.motion is None:
            return None
        acc = self.motion.copy()
        acc.add(self._tail["positions"], self._tail["ids"], width)
        return acc

    def in_memory_rows(self) -> int:
        """Rows of configurations and targets held in memory (0 when streaming; not counting the tail)."""
        return sum(ch.in_memory for _, ch in self._channels() if ch is not None) + self.targets.in_memory

    def close(self) -> None:
        for _, ch in (*self._channels(), ("targets", self.targets), ("target_ids", self.target_ids)):
            if ch is not None:
                ch.close()
