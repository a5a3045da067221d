"""Results of 3D runs to and from files (the 2D formats of :mod:`bvcnav.io` with a z column).

=================  ==========================================================
file               content
=================  ==========================================================
``trajectory.npz`` ``positions (T+1, N, 3)``, ``starts``, ``goals (N, 3)``,
                   ``status (N,)``, ``targets (T, N, 3)``, ``dt``,
                   ``safety_radius``, ``downwash``, ``box (2, 3)`` or
                   ``halfspaces (W, 4)`` (absent: open space), ``center``
                   ``(4,)`` (x, y, z, radius; absent: none), ``dimension = 3``,
                   ``format_version``, ``name``, ``controller``
``trajectory.csv`` ``step,t,robot,x,y,z``, ``(T+1) N`` rows
``metrics.json``   as in 2D (:func:`bvcnav.io.metrics_record`), plus
                   ``dimension: 3`` and ``downwash``; written last
=================  ==========================================================
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..io import _json_value, atomic_path
from .scenario import CenterBall, Scenario3D
from .simulation import SimulationResult3D

__all__ = ["save_result_3d", "load_result_3d", "FORMAT_VERSION_3D"]

FORMAT_VERSION_3D = 1


def _save_npz(result: SimulationResult3D, path: Path) -> None:
    sc = result.scenario
    data: dict[str, Any] = {
        "positions": result.positions,
        "starts": sc.starts,
        "goals": sc.goals,
        "status": np.asarray(result.status, dtype="<U8"),
        "targets": result.targets,
        "dt": np.float64(sc.dt),
        "safety_radius": np.float64(sc.safety_radius),
        "max_speed": np.float64(sc.max_speed),
        "goal_tolerance": np.float64(sc.goal_tolerance),
        "downwash": np.float64(sc.downwash),
        "dimension": np.int64(3),
        "format_version": np.int64(FORMAT_VERSION_3D),
        "name": np.str_(sc.name),
        "controller": np.str_(result.controller),
    }
    if sc.box is not None:
        data["box"] = sc.box
    if sc.halfspaces is not None:
        data["halfspaces"] = sc.halfspaces
    if sc.center is not None:
        data["center"] = np.append(sc.center.position, sc.center.radius)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **data)


def _save_csv(result: SimulationResult3D, path: Path) -> None:
    p = result.positions
    t1, n = p.shape[:2]
    step = np.repeat(np.arange(t1), n)
    table = np.column_stack([step, step * result.scenario.dt, np.tile(np.arange(n), t1), p.reshape(-1, 3)])
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write("step,t,robot,x,y,z\n")
        np.savetxt(fh, table, fmt=["%d", "%.6g", "%d", "%.17g", "%.17g", "%.17g"], delimiter=",")


def metrics_record_3d(result: SimulationResult3D) -> dict:
    """``metrics.json`` of a 3D run: the metrics plus provenance."""
    from .. import __version__

    status = np.asarray(result.status)
    record = _json_value(dict(result.metrics))
    record.update(
        scenario=result.scenario.name,
        controller=result.controller,
        controller_options=_json_value(dict(result.options.get("controller_options", {}))),
        status_counts={s: int(np.count_nonzero(status == s)) for s in ("reached", "deadlock", "timeout")},
        dimension=3,
        downwash=result.scenario.downwash,
        bvcnav_version=__version__,
    )
    return record


def save_result_3d(result: SimulationResult3D, directory) -> dict[str, Path]:
    """Write trajectory.npz, trajectory.csv and metrics.json (last) into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = {"npz": d / "trajectory.npz", "csv": d / "trajectory.csv", "json": d / "metrics.json"}
    _save_npz(result, paths["npz"])
    _save_csv(result, paths["csv"])
    with atomic_path(paths["json"]) as tmp:
        tmp.write_text(json.dumps(metrics_record_3d(result), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return paths


def is_3d_npz(path) -> bool:
    """Whether a saved ``trajectory.npz`` holds a 3D run."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return "dimension" in z.files and int(z["dimension"]) == 3
    except Exception:  # unreadable or not an npz: the 2D loader reports it
        return False


def load_result_3d(path) -> SimulationResult3D:
    """Read a 3D run back from ``trajectory.npz`` (a directory or the file); metrics from ``metrics.json``."""
    path = Path(path)
    npz = path / "trajectory.npz" if path.is_dir() else path
    with np.load(npz, allow_pickle=False) as z:
        saved = {k: z[k] for k in z.files}
    center = None
    if "center" in saved:
        center = CenterBall(saved["center"][:3], float(saved["center"][3]))
    sc = Scenario3D(
        name=str(saved["name"]),
        starts=saved["starts"],
        goals=saved["goals"],
        dt=float(saved["dt"]),
        safety_radius=float(saved["safety_radius"]),
        max_speed=float(saved["max_speed"]),
        goal_tolerance=float(saved["goal_tolerance"]),
        downwash=float(saved["downwash"]),
        box=saved.get("box"),
        halfspaces=saved.get("halfspaces"),
        center=center,
        max_steps=max(len(saved["positions"]) - 1, 1),
    )
    metrics_path = npz.with_name("metrics.json")
    metrics = json.loads(metrics_path.read_text(encoding="utf-8")) if metrics_path.exists() else {}
    t = len(saved["positions"]) - 1
    return SimulationResult3D(
        scenario=sc,
        controller=str(saved["controller"]),
        positions=saved["positions"],
        status=saved["status"],
        metrics=metrics,
        targets=saved["targets"],
        flagged_counts=np.zeros(t, dtype=np.int64),
        step_times=np.zeros(t),
    )
