"""Simulation results to and from files: ``trajectory.npz``, ``trajectory.csv``, ``metrics.json``.

Layout of a result directory (what ``bvcnav run`` writes)::

    trajectory.npz   everything needed to rebuild the SimulationResult (no cells)
    trajectory.csv   step,t,robot,x,y  -- one row per recorded step per robot, M*N rows
                     (step,t,robot,x,y,theta for robots with headings, theta in rad)
    metrics.json     result.metrics + scenario, controller, status_counts, held_counts, bvcnav_version
    *.png, *.gif     pictures (see :mod:`bvcnav.viz`)

Every file is written to a temporary name in the same directory and then
moved into place with :func:`os.replace`, so a reader never sees a half-written
file. ``metrics.json`` is written last: its presence means the run completed.

``trajectory.npz`` keys (``format_version`` 1; arrays are float64 in SI units):

==================  ==============  =========================================
key                 shape           meaning
==================  ==============  =========================================
positions           (M, N, 2)       m, from the starts, at the recorded steps (M = T+1: every step)
steps               (M,) int        step index of each row of positions (only when not every step was kept)
starts, goals       (N, 2)          m
status              (N,) str        ``reached`` / ``deadlock`` / ``timeout``
targets             (M-1, N, 2)     m, the point each robot aimed at in each recorded step but the last
flagged_counts      (T,) int        robots flagged stuck after each step (every step)
robot_regions       (M, N) int      region each cell was clipped from (regions / obstacles only)
goal_history        (K, 4)          ``[step, robot, x, y]`` of every goal given (only when goals changed)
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
robot_radii         (N,)            m, per-robot radii (mixed fleets only)
robot_speeds        (N,)            m/s, per-robot top speeds (mixed fleets only)
robot_weights       (N,)            per-robot weights (weighted cells only)
headings            (M, N)          rad, heading at every recorded configuration (differential drive only)
kinematics          () str          ``single_integrator`` or ``diff_drive`` (diff_drive only)
max_turn_rate       ()              rad/s, the scenario's turn-rate limit (when given)
max_acceleration    ()              m/s^2, the scenario's acceleration limit (when given)
max_turn_acceleration () rad/s^2, the scenario's turn-acceleration limit (when given)
robot_headings      (N,)            rad, the scenario's start headings, NaN: facing the first target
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
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:  # imported in the functions: reading a file list or an error needs no numba
    from .simulation import SimulationResult

__all__ = [
    "save_result",
    "load_result",
    "save_trajectory_npz",
    "save_trajectory_csv",
    "save_metrics",
    "metrics_record",
    "atomic_path",
    "remove_stale_temporaries",
    "TRAJECTORY_NPZ",
    "TRAJECTORY_CSV",
    "METRICS_JSON",
]

TRAJECTORY_NPZ = "trajectory.npz"
TRAJECTORY_CSV = "trajectory.csv"
GOALS_CSV = "goals.csv"
METRICS_JSON = "metrics.json"
FORMAT_VERSION = 1
#: Final statuses of a robot (as in :data:`bvcnav.simulation.STATUSES`).
_STATUSES = ("reached", "deadlock", "timeout", "removed")
#: The files of a result directory; only their temporaries are ever cleaned up.
RESULT_FILES = (
    TRAJECTORY_NPZ,
    TRAJECTORY_CSV,
    GOALS_CSV,
    METRICS_JSON,
    "snapshots.png",
    "final.png",
    "animation.gif",
    "replay.html",
)

#: npz key -> (kind, ndim): kind "f" any real number, "i" integer, "b" bool, "U" text.
_REQUIRED_KEYS = {
    "format_version": ("i", 0),
    "positions": ("f", 3),
    "starts": ("f", 2),
    "goals": ("f", 2),
    "status": ("U", 1),
    "dt": ("f", 0),
    "safety_radius": ("f", 0),
    "max_speed": ("f", 0),
    "goal_tolerance": ("f", 0),
    "max_steps": ("i", 0),
    "scenario": ("U", 0),
    "controller": ("U", 0),
}
_OPTIONAL_KEYS = {
    "steps": ("i", 1),
    "targets": ("f", 3),
    "flagged_counts": ("i", 1),
    "robot_regions": ("i", 2),
    "goal_history": ("f", 2),
    "step_times": ("f", 1),
    "workspace": ("f", 2),
    "center_position": ("f", 1),
    "center_radius": ("f", 0),
    "regions_vertices": ("f", 2),
    "regions_offsets": ("i", 1),
    "obstacles_vertices": ("f", 2),
    "obstacles_offsets": ("i", 1),
    "erode": ("b", 0),
    "robot_radii": ("f", 1),
    "robot_speeds": ("f", 1),
    "robot_weights": ("f", 1),
    "headings": ("f", 2),
    "kinematics": ("U", 0),
    "max_turn_rate": ("f", 0),
    "max_acceleration": ("f", 0),
    "max_turn_acceleration": ("f", 0),
    "robot_headings": ("f", 1),
    "controller_options": ("U", 0),
    "deadlock_options": ("U", 0),
    "metrics": ("U", 0),
}
#: Scenario per-robot arrays stored as ``robot_<attr>`` when present.
_FLEET_KEYS = ("radii", "speeds", "weights")
_KIND_NAMES = {"f": "a real number", "i": "an integer", "b": "a bool", "U": "text"}
_KIND_CODES = {"f": "fiu", "i": "iu", "b": "b", "U": "U"}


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

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        if exc_type is None:
            try:
                os.replace(self.tmp, self.path)
            except BaseException:
                self.tmp.unlink(missing_ok=True)
                raise
        else:
            self.tmp.unlink(missing_ok=True)
        return False


_TEMPORARY = re.compile(r"^\.(?P<stem>.+)\.tmp(?P<pid>\d+)(?P<suffix>\.[A-Za-z]+)$")


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # called before this process writes anything: a leftover of a reused PID
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists (another user's) or cannot tell: keep the file
    return True


def remove_stale_temporaries(directory) -> list[Path]:
    """Delete temporaries of :data:`RESULT_FILES` left in ``directory`` by processes that died.

    :class:`atomic_path` names them ``.<stem>.tmp<pid><suffix>``; a process
    killed with SIGKILL cannot remove its own. Files of live processes and
    every other file are left alone.

    Parameters
    ----------
    directory : str or Path

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    for path in Path(directory).iterdir():
        match = _TEMPORARY.match(path.name)
        if match is None or match["stem"] + match["suffix"] not in RESULT_FILES or not path.is_file():
            continue
        if not _process_alive(int(match["pid"])):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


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
    return {s: int(np.count_nonzero(status == s)) for s in _STATUSES}


def _held_counts(result: SimulationResult) -> dict[str, int]:
    """Unfinished robots held by each navigation rule at the end (rules holding nobody left out)."""
    held = getattr(result, "held_by", None)
    if held is None:
        return {}
    held = np.asarray(held)[np.asarray(result.status) != "reached"]
    names, counts = np.unique(held[held != ""], return_counts=True)
    return {str(k): int(c) for k, c in zip(names, counts, strict=True)}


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
        (status -> number of robots), ``held_counts`` (navigation rule ->
        number of unfinished robots it holds at the end: why they stand,
        :data:`bvcnav.navigation.HOLD_RULES`) and ``bvcnav_version``.
    """
    from . import __version__

    record = _json_value(dict(result.metrics))
    record.update(
        scenario=result.scenario.name,
        controller=result.controller,
        controller_options=_json_value(_controller_options(result)),
        status_counts=_status_counts(np.asarray(result.status)),
        held_counts=_held_counts(result),
        bvcnav_version=__version__,
    )
    return record


def _controller_options(result: SimulationResult) -> dict:
    return dict(result.options.get("controller_options", {})) if result.options else {}


def _deadlock_options(result: SimulationResult) -> dict:
    from .navigation import DeadlockOptions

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
    arrays: dict[str, Any] = dict(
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
    if result.regions is not None:
        arrays["robot_regions"] = np.asarray(result.regions, dtype=np.int32)
    if result.goal_history is not None:
        arrays["goal_history"] = np.asarray(result.goal_history, dtype=float)
    for attr in _FLEET_KEYS:
        value = getattr(sc, attr, None)
        if value is not None:
            arrays[f"robot_{attr}"] = np.asarray(value, dtype=float)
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
    arrays.update(_heading_arrays(result))
    recorded = getattr(result, "recorded_steps", None)
    if recorded is not None:  # record_every > 1: the kept steps
        arrays["steps"] = np.asarray(recorded, dtype=np.int64)
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def _goal_history(path: Path, saved) -> np.ndarray | None:
    if "goal_history" not in saved:
        return None
    g = saved["goal_history"]
    if g.ndim != 2 or g.shape[1] != 4 or not np.isfinite(g).all():
        raise ValueError(f"{path}: goal_history: expected finite values of shape (K, 4), got {g.shape}")
    return g.astype(float)


def save_goals_csv(result: SimulationResult, path) -> Path:
    """Write the goal history as CSV ``step,t,robot,goal_x,goal_y``, atomically.

    One row each time a robot was given a goal (its first at step 0, then
    missions, lifelong tasks, goal swaps); see ``SimulationResult.goal_history``.
    """
    hist = np.asarray(result.goal_history, dtype=float).reshape(-1, 4)
    table = np.column_stack([hist[:, 0], hist[:, 0] * result.scenario.dt, hist[:, 1], hist[:, 2:]])
    path = Path(path)
    with atomic_path(path) as tmp:
        np.savetxt(
            tmp,
            table,
            fmt=["%d", "%.10g", "%d", "%.10g", "%.10g"],
            delimiter=",",
            header="step,t,robot,goal_x,goal_y",
            comments="",
        )
    return path


def _heading_arrays(result: SimulationResult) -> dict[str, Any]:
    """The npz keys of robots with a heading (``headings``, ``kinematics``, ...); none for holonomic runs."""
    sc = result.scenario
    out: dict[str, Any] = {}
    if getattr(result, "headings", None) is not None:
        out["headings"] = np.asarray(result.headings, dtype=float)
    if getattr(sc, "kinematics", "single_integrator") != "single_integrator":
        out["kinematics"] = np.str_(sc.kinematics)
    if getattr(sc, "max_turn_rate", None) is not None:
        out["max_turn_rate"] = np.float64(sc.max_turn_rate)
    for key in ("max_acceleration", "max_turn_acceleration"):
        if getattr(sc, key, None) is not None:
            out[key] = np.float64(getattr(sc, key))
    if getattr(sc, "headings", None) is not None:
        out["robot_headings"] = np.asarray(sc.headings, dtype=float)
    return out


def _step_indices(result: SimulationResult) -> np.ndarray:
    """(M,) step index of each row of ``result.positions``."""
    recorded = getattr(result, "recorded_steps", None)
    return np.arange(len(result.positions)) if recorded is None else np.asarray(recorded, dtype=np.int64)


def save_trajectory_csv(result: SimulationResult, path) -> Path:
    """Write the positions as CSV ``step,t,robot,x,y``, atomically.

    One row per recorded step per robot, step-major: ``M * N`` rows after
    the header (``M = T+1`` when every step was kept; else ``step`` is the
    kept step's index). ``t`` in s, ``x, y`` in m. Results with headings
    (differential drive) add a column ``theta`` (rad). Written one step at a
    time, so memory stays at one configuration's table.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path

    Returns
    -------
    Path
    """
    pos = result.positions
    n = pos.shape[1]
    fmt, header = ["%d", "%.10g", "%d", "%.10g", "%.10g"], "step,t,robot,x,y"
    headings = getattr(result, "headings", None)
    if headings is not None:
        fmt, header = [*fmt, "%.10g"], header + ",theta"
    robot = np.arange(n)
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(header + "\n")
        for k, step in enumerate(_step_indices(result)):
            columns = [np.full(n, step), np.full(n, step * result.scenario.dt), robot, np.asarray(pos[k], dtype=float)]
            if headings is not None:
                columns.append(np.asarray(headings[k], dtype=float))
            np.savetxt(fh, np.column_stack(columns), fmt=fmt, delimiter=",")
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
    """Write ``trajectory.npz``, ``trajectory.csv``, ``goals.csv`` (if goals changed) and (last) ``metrics.json``.

    The directory is created if needed. A ``metrics.json`` from an earlier run
    is removed first, so it only exists once all three files are complete.

    Parameters
    ----------
    result : SimulationResult
    directory : str or Path

    Returns
    -------
    dict
        ``{"npz": path, "csv": path, "metrics": path}`` (and ``"goals_csv"``).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / METRICS_JSON).unlink(missing_ok=True)
    npz = save_trajectory_npz(result, directory / TRAJECTORY_NPZ)
    csv = save_trajectory_csv(result, directory / TRAJECTORY_CSV)
    out = {"npz": npz, "csv": csv}
    if result.goal_history is not None:  # goals changed during the run
        out["goals_csv"] = save_goals_csv(result, directory / GOALS_CSV)
    out["metrics"] = save_metrics(result, directory / METRICS_JSON)
    return out


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file; ValueError naming the file for anything unreadable."""
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # BadZipFile, EOFError, zlib.error, OSError, ValueError
        raise ValueError(f"{path}: cannot read as .npz ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not an .npz archive (a single .npy array?)")
    try:
        with data:
            return {k: data[k] for k in data.files}
    except Exception as exc:  # a damaged member: CRC error, truncated stream, bad header
        raise ValueError(f"{path}: cannot read as .npz ({type(exc).__name__}: {exc})") from None


def _check_keys(path: Path, saved: dict[str, np.ndarray]) -> None:
    """Every required key present, every known key of the right kind and number of dimensions."""
    for key in _REQUIRED_KEYS:
        if key not in saved:
            raise ValueError(f"{path}: missing key {key!r} (not a bvcnav result file?)")
    for key, (kind, ndim) in {**_REQUIRED_KEYS, **_OPTIONAL_KEYS}.items():
        if key not in saved:
            continue
        value = saved[key]
        if value.dtype.kind not in _KIND_CODES[kind] or value.ndim != ndim:
            what = "a scalar" if ndim == 0 else f"a {ndim}-d array"
            raise ValueError(
                f"{path}: {key}: expected {what} of {_KIND_NAMES[kind]}, "
                f"got dtype {value.dtype.str} and shape {value.shape}"
            )


def _json_field(path: Path, saved: dict[str, np.ndarray], key: str) -> dict:
    try:
        value = json.loads(str(saved[key])) if key in saved else {}
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {key}: invalid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {key}: expected a JSON object, got {type(value).__name__}")
    return value


def _polygons(path: Path, saved: dict[str, np.ndarray], key: str) -> list[np.ndarray] | None:
    """The polygons stored flat as ``<key>_vertices`` + ``<key>_offsets``, or None."""
    if f"{key}_vertices" not in saved:
        return None
    v, o = saved[f"{key}_vertices"], saved.get(f"{key}_offsets")
    if o is None or len(o) < 2 or o[0] != 0 or o[-1] != len(v) or np.any(np.diff(o) < 0) or v.shape[1:] != (2,):
        raise ValueError(f"{path}: {key}_offsets: expected increasing offsets from 0 to {len(v)} into {key}_vertices")
    return [v[a:b] for a, b in itertools.pairwise(o)]


def _scenario_of(path: Path, saved: dict[str, np.ndarray]):
    from .scenarios.model import CenterRegion, Scenario

    center = None
    if "center_position" in saved:
        if "center_radius" not in saved:
            raise ValueError(f"{path}: missing key 'center_radius' (center_position is present)")
        center = CenterRegion(saved["center_position"], float(saved["center_radius"]))
    extra: dict = {}
    for key in ("regions", "obstacles"):
        polys = _polygons(path, saved, key)
        if polys is not None:
            extra[key] = polys
    if "erode" in saved:
        extra["erode"] = bool(saved["erode"])
    for attr in _FLEET_KEYS:
        if f"robot_{attr}" in saved:
            extra[attr] = saved[f"robot_{attr}"]
    for key, attr in (
        ("kinematics", "kinematics"),
        ("max_turn_rate", "max_turn_rate"),
        ("robot_headings", "headings"),
        ("max_acceleration", "max_acceleration"),
        ("max_turn_acceleration", "max_turn_acceleration"),
    ):
        if key in saved:
            extra[attr] = saved[key] if saved[key].ndim else saved[key].item()
    try:
        return Scenario(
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
            **extra,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _array_of_shape(path: Path, saved, key: str, shape: tuple, default: np.ndarray) -> np.ndarray:
    value = saved.get(key, default)
    if value.shape != shape:
        raise ValueError(f"{path}: {key}: expected shape {shape}, got {value.shape}")
    return value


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
        If the file is missing, unreadable (truncated, corrupted, not an
        ``.npz``) or is not a bvcnav result file (a key missing or of the wrong
        type or shape); the message names the file and the key.
    """
    from .navigation import DeadlockOptions
    from .simulation import SimulationResult

    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NPZ
    if not path.is_file():
        raise ValueError(f"{path}: no such file (expected the {TRAJECTORY_NPZ} written by 'bvcnav run')")
    saved = _read_npz(path)
    _check_keys(path, saved)
    version = int(saved["format_version"])
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version: expected {FORMAT_VERSION}, got {version}")
    scenario = _scenario_of(path, saved)
    n = scenario.n_robots
    positions = saved["positions"].astype(float)
    # NaN marks a robot absent at that step (fleet changes: Simulator.add_robots / remove_robots)
    present = ~np.isnan(positions).any(axis=-1) if positions.ndim == 3 else np.zeros((0, 0), dtype=bool)
    if (
        positions.shape[1:] != (n, 2)
        or len(positions) < 1
        or np.isinf(positions).any()
        or not present.any(axis=0).all()
        or not np.array_equal(np.isnan(positions[..., 0]), np.isnan(positions[..., 1]))
    ):
        raise ValueError(
            f"{path}: positions: expected values of shape (T+1, {n}, 2), finite or NaN while a robot is absent "
            f"(each robot present at some step), got shape {positions.shape}"
        )
    rows = len(positions)
    recorded = _recorded_steps(path, saved, rows)
    steps = rows - 1 if recorded is None else int(recorded[-1])  # T
    status = saved["status"]
    if status.shape != (n,) or not np.isin(status, _STATUSES).all():
        raise ValueError(f"{path}: status: expected {n} of {', '.join(_STATUSES)}")
    deadlock = _json_field(path, saved, "deadlock_options")
    try:
        deadlock_options = DeadlockOptions(**deadlock) if deadlock else None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: deadlock_options: {exc}") from None
    return SimulationResult(
        scenario=scenario,
        controller=str(saved["controller"]),
        positions=positions,
        status=status.astype("<U8"),
        metrics=_json_field(path, saved, "metrics"),
        targets=_array_of_shape(path, saved, "targets", (rows - 1, n, 2), np.empty((rows - 1, n, 2)))
        if rows > 1
        else np.empty((0, n, 2)),
        flagged_counts=_array_of_shape(path, saved, "flagged_counts", (steps,), np.zeros(steps, dtype=np.int64)),
        step_times=_array_of_shape(path, saved, "step_times", (steps,), np.zeros(steps)),
        cells=None,
        options={
            "controller_options": _json_field(path, saved, "controller_options"),
            "deadlock": deadlock_options,
        },
        goal_history=_goal_history(path, saved),
        regions=_array_of_shape(path, saved, "robot_regions", (rows, n), np.zeros(0))
        if "robot_regions" in saved
        else None,
        headings=_array_of_shape(path, saved, "headings", (rows, n), np.zeros(0)).astype(float)
        if "headings" in saved
        else None,
        recorded_steps=recorded,
    )


def _recorded_steps(path: Path, saved, rows: int) -> np.ndarray | None:
    """The ``steps`` key: (rows,) increasing step indices from 0, or None when absent (every step)."""
    if "steps" not in saved:
        return None
    s = saved["steps"].astype(np.int64)
    if len(s) != rows or s[0] != 0 or np.any(np.diff(s) <= 0):
        raise ValueError(
            f"{path}: steps: expected {rows} increasing step indices from 0 (one per row of positions), "
            f"got shape {s.shape}"
        )
    return s
