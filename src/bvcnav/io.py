"""Simulation results to and from files: ``trajectory.npz``, ``trajectory.csv``, ``metrics.json``.

Layout of a result directory (what ``bvcnav run`` writes)::

    trajectory.npz   everything needed to rebuild the SimulationResult (no cells)
    trajectory.csv   step,t,robot,x,y  -- one row per step per robot, (T+1)*N rows
    metrics.json     result.metrics + scenario, controller, status_counts, bvcnav_version
    *.png, *.gif     pictures (see :mod:`bvcnav.viz`)

Every file is written to a temporary name in the same directory and then
moved into place with :func:`os.replace`, so a reader never sees a half-written
file. ``metrics.json`` is written last: its presence means the run completed.

``trajectory.npz`` keys (``format_version`` 1; arrays are float64 in SI units):

==================  ==============  =========================================
key                 shape           meaning
==================  ==============  =========================================
positions           (T+1, N, 2)     m, from the starts
starts, goals       (N, 2)          m
status              (N,) str        ``reached`` / ``deadlock`` / ``timeout``
targets             (T, N, 2)       m, the point each robot aimed at
flagged_counts      (T,) int        robots flagged stuck after each step
step_times          (T,)            s, wall time of each step
dt, safety_radius   ()              s, m
max_speed           ()              m/s
goal_tolerance      ()              m
max_steps           () int
workspace           (M, 2)          m, only when the scenario has one
center_position     (2,)            m, only when the scenario has a center region
center_radius       ()              m, idem
regions_vertices    (V, 2)          m, all regions' vertices (union-of-regions workspaces)
regions_offsets     (R+1,) int      region k is ``regions_vertices[o[k]:o[k+1]]``
obstacles_vertices  (V, 2)          m, likewise for static obstacles
obstacles_offsets   (O+1,) int
erode               () bool         whether the workspace is eroded by r_s
scenario            () str          scenario name
controller          () str          controller name
controller_options  () str          JSON object
deadlock_options    () str          JSON object (DeadlockOptions fields)
metrics             () str          JSON object (result.metrics)
==================  ==============  =========================================
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
from pathlib import Path

import numpy as np

from .navigation import DeadlockOptions
from .scenarios.model import CenterRegion, Scenario
from .simulation import STATUSES, SimulationResult

__all__ = [
    "save_result",
    "load_result",
    "save_trajectory_npz",
    "save_trajectory_csv",
    "save_metrics",
    "metrics_record",
    "atomic_path",
    "TRAJECTORY_NPZ",
    "TRAJECTORY_CSV",
    "METRICS_JSON",
]

TRAJECTORY_NPZ = "trajectory.npz"
TRAJECTORY_CSV = "trajectory.csv"
METRICS_JSON = "metrics.json"
FORMAT_VERSION = 1
_REQUIRED_KEYS = (
    "format_version",
    "positions",
    "starts",
    "goals",
    "status",
    "dt",
    "safety_radius",
    "max_speed",
    "goal_tolerance",
    "max_steps",
    "scenario",
    "controller",
)


class atomic_path:
    """Context manager yielding a temporary path next to ``path``; moved onto ``path`` on success.

    The temporary name keeps the suffix (``.x.tmp123.gif``) so writers that pick a
    format from the extension (Pillow, matplotlib) still work. On an exception
    the temporary file is removed and ``path`` is left untouched.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    >>> (d / "a.txt").read_text(), sorted(p.name for p in d.iterdir())
    ('hello', ['a.txt'])
    """

    def __init__(self, path):
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{os.getpid()}{self.path.suffix}")

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
        return False


def _json_value(value):
    """Plain JSON types; non-finite floats become None (JSON has no inf/NaN)."""
    if isinstance(value, dict):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_json_value(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"cannot store {type(value).__name__} {value!r} as JSON")


def _status_counts(status: np.ndarray) -> dict[str, int]:
    return {s: int(np.count_nonzero(status == s)) for s in STATUSES}


def metrics_record(result: SimulationResult) -> dict:
    """The content of ``metrics.json``: ``result.metrics`` plus provenance.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    dict
        Every key of ``result.metrics`` (non-finite floats as None), plus
        ``scenario``, ``controller``, ``controller_options``, ``status_counts``
        (status -> number of robots) and ``bvcnav_version``.
    """
    from . import __version__

    record = _json_value(dict(result.metrics))
    record.update(
        scenario=result.scenario.name,
        controller=result.controller,
        controller_options=_json_value(_controller_options(result)),
        status_counts=_status_counts(np.asarray(result.status)),
        bvcnav_version=__version__,
    )
    return record


def _controller_options(result: SimulationResult) -> dict:
    return dict(result.options.get("controller_options", {})) if result.options else {}


def _deadlock_options(result: SimulationResult) -> dict:
    opts = result.options.get("deadlock") if result.options else None
    return dataclasses.asdict(opts) if isinstance(opts, DeadlockOptions) else {}


def save_trajectory_npz(result: SimulationResult, path) -> Path:
    """Write ``result`` (without cells) to a compressed ``.npz`` file, atomically.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
        The file to write (conventionally ``DIR/trajectory.npz``).

    Returns
    -------
    Path
    """
    sc = result.scenario
    arrays = dict(
        format_version=np.int64(FORMAT_VERSION),
        positions=np.asarray(result.positions, dtype=float),
        starts=np.asarray(sc.starts, dtype=float),
        goals=np.asarray(sc.goals, dtype=float),
        status=np.asarray(result.status, dtype=str),
        targets=np.asarray(result.targets, dtype=float),
        flagged_counts=np.asarray(result.flagged_counts, dtype=np.int64),
        step_times=np.asarray(result.step_times, dtype=float),
        dt=np.float64(sc.dt),
        safety_radius=np.float64(sc.safety_radius),
        max_speed=np.float64(sc.max_speed),
        goal_tolerance=np.float64(sc.goal_tolerance),
        max_steps=np.int64(sc.max_steps),
        scenario=np.str_(sc.name),
        controller=np.str_(result.controller),
        controller_options=np.str_(json.dumps(_json_value(_controller_options(result)))),
        deadlock_options=np.str_(json.dumps(_json_value(_deadlock_options(result)))),
        metrics=np.str_(json.dumps(_json_value(dict(result.metrics)), allow_nan=False)),
    )
    if sc.workspace is not None:
        arrays["workspace"] = np.asarray(sc.workspace, dtype=float)
    if sc.center is not None:
        arrays["center_position"] = np.asarray(sc.center.position, dtype=float)
        arrays["center_radius"] = np.float64(sc.center.radius)
    for key in ("regions", "obstacles"):  # lists of polygons, stored flat + offsets
        polys = getattr(sc, key, None)
        if polys is not None:
            arrays[f"{key}_vertices"] = np.concatenate([np.asarray(q, dtype=float) for q in polys])
            arrays[f"{key}_offsets"] = np.cumsum([0] + [len(q) for q in polys]).astype(np.int64)
    arrays["erode"] = np.bool_(getattr(sc, "erode", False))
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def save_trajectory_csv(result: SimulationResult, path) -> Path:
    """Write the positions as CSV ``step,t,robot,x,y``, atomically.

    One row per step per robot, step-major: ``(T+1) * N`` rows after the
    header. ``t`` in s, ``x, y`` in m.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path

    Returns
    -------
    Path
    """
    pos = np.asarray(result.positions, dtype=float)
    steps, n = pos.shape[:2]
    step = np.repeat(np.arange(steps), n)
    table = np.column_stack(
        [
            step,
            step * result.scenario.dt,
            np.tile(np.arange(n), steps),
            pos.reshape(-1, 2),
        ]
    )
    path = Path(path)
    with atomic_path(path) as tmp:
        np.savetxt(
            tmp,
            table,
            fmt=["%d", "%.10g", "%d", "%.10g", "%.10g"],
            delimiter=",",
            header="step,t,robot,x,y",
            comments="",
        )
    return path


def save_metrics(result: SimulationResult, path) -> Path:
    """Write :func:`metrics_record` as indented JSON, atomically.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path

    Returns
    -------
    Path
    """
    path = Path(path)
    text = json.dumps(metrics_record(result), indent=2, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def save_result(result: SimulationResult, directory) -> dict[str, Path]:
    """Write ``trajectory.npz``, ``trajectory.csv`` and (last) ``metrics.json`` into ``directory``.

    The directory is created if needed. A ``metrics.json`` from an earlier run
    is removed first, so it only exists once all three files are complete.

    Parameters
    ----------
    result : SimulationResult
    directory : str or Path

    Returns
    -------
    dict
        ``{"npz": path, "csv": path, "metrics": path}``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / METRICS_JSON).unlink(missing_ok=True)
    npz = save_trajectory_npz(result, directory / TRAJECTORY_NPZ)
    csv = save_trajectory_csv(result, directory / TRAJECTORY_CSV)
    metrics = save_metrics(result, directory / METRICS_JSON)
    return {"npz": npz, "csv": csv, "metrics": metrics}


def load_result(path) -> SimulationResult:
    """Rebuild a :class:`SimulationResult` from a saved ``trajectory.npz``.

    Parameters
    ----------
    path : str or Path
        A result directory or the ``.npz`` file itself.

    Returns
    -------
    SimulationResult
        With the scenario rebuilt (and validated) from the saved fields and
        ``cells=None``; the :mod:`bvcnav.viz` functions accept it.

    Raises
    ------
    ValueError
        If the file is missing or is not a bvcnav result file.
    """
    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NPZ
    if not path.is_file():
        raise ValueError(f"{path}: no such file (expected the {TRAJECTORY_NPZ} written by 'bvcnav run')")
    try:
        with np.load(path, allow_pickle=False) as data:
            saved = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read as .npz ({exc})") from None
    missing = [k for k in _REQUIRED_KEYS if k not in saved]
    if missing:
        raise ValueError(f"{path}: missing key {missing[0]!r} (not a bvcnav result file?)")
    version = int(saved["format_version"])
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version: expected {FORMAT_VERSION}, got {version}")
    center = None
    if "center_position" in saved:
        center = CenterRegion(saved["center_position"], float(saved["center_radius"]))
    polygons = {}
    for key in ("regions", "obstacles"):
        if f"{key}_vertices" in saved:
            v, o = saved[f"{key}_vertices"], saved[f"{key}_offsets"]
            polygons[key] = [v[a:b] for a, b in itertools.pairwise(o)]
    if "erode" in saved:
        polygons["erode"] = bool(saved["erode"])
    scenario = Scenario(
        name=str(saved["scenario"]),
        starts=saved["starts"],
        goals=saved["goals"],
        dt=float(saved["dt"]),
        safety_radius=float(saved["safety_radius"]),
        max_speed=float(saved["max_speed"]),
        goal_tolerance=float(saved["goal_tolerance"]),
        max_steps=int(saved["max_steps"]),
        workspace=saved.get("workspace"),
        center=center,
        **polygons,
    )
    n = scenario.n_robots
    positions = saved["positions"]
    if positions.ndim != 3 or positions.shape[1:] != (n, 2) or len(positions) < 1:
        raise ValueError(f"{path}: positions: expected shape (T+1, {n}, 2), got {positions.shape}")
    steps = len(positions) - 1
    empty = np.empty((0, n, 2))
    deadlock = json.loads(str(saved.get("deadlock_options", "{}")))
    return SimulationResult(
        scenario=scenario,
        controller=str(saved["controller"]),
        positions=positions,
        status=saved["status"].astype("<U8"),
        metrics=json.loads(str(saved.get("metrics", "{}"))),
        targets=saved.get("targets", empty) if steps else empty,
        flagged_counts=saved.get("flagged_counts", np.zeros(steps, dtype=np.int64)),
        step_times=saved.get("step_times", np.zeros(steps)),
        cells=None,
        options={
            "controller_options": json.loads(str(saved.get("controller_options", "{}"))),
            "deadlock": DeadlockOptions(**deadlock) if deadlock else None,
        },
    )
