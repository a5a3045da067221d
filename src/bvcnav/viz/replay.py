"""An interactive replay page of a run: one self-contained HTML file (data and script inlined).

The page (``templates/replay.html`` + ``templates/replay.js``, plain JavaScript
on a 2-D canvas, no network) plays, pauses and scrubs the run, pans and
zooms, toggles cells, paths, targets, goals, the center region, regions and
obstacles, shows a robot's id, status, speed, nearest-neighbour distance and
distance to goal on hover or click, and charts arrived robots and the minimum
pairwise distance over time.

Data embedded (JSON, arrays little-endian base64), with ``T`` steps, ``N``
robots and ``S`` recorded cell steps:

=================  ===========  ==================================================
field              shape        content
=================  ===========  ==================================================
positions          (T+1, N, 2)  float32, m (NaN while a robot is absent)
status             (T+1, N)     uint8: 0 moving, 1 stuck, 2 arrived, 3 absent
cells.steps        (S,)         the steps whose cells are stored: every K-th and T
cells.counts       (S, N)       uint16 vertices of each cell
cells.vertices     (V, 2)       float32, m, the cells of those steps, CCW
cells.targets      (S, N, 2)    float32, m, each robot's target at those steps
chart.arrived      (T+1,)       int32, robots within goal_tolerance
chart.min_distance (T+1,)       float32, m, minimum pairwise distance
=================  ===========  ==================================================

Per robot-step the page holds 8 bytes of positions and 1 of status; cells
add about ``8 * (vertices per cell) + 10`` bytes per robot per stored step;
base64 adds a third. Cells are stored only for every ``K``-th step
(:func:`default_cells_every`: all steps up to :data:`CELL_BUDGET` robot-cells,
else the smallest ``K`` that fits) and recomputed for exactly those steps with
:func:`bvcnav.viz.cells_at` (the run's World, targets and regions: the cells
the run used). Between stored steps the page draws the last stored cells and
says which step they belong to.

``stuck`` is the simulator's deadlock detection (see
:mod:`bvcnav.navigation.navigator`): a robot flagged ``stuck | no_progress``,
from the step it is flagged until the detour that resolves it ends (resolution
clears the flag in the step it is raised, so the flag alone is rarely seen).
It is recovered per robot by replaying the Navigator over the recorded
positions (navigation is a deterministic function of them); the replay is
checked against the recorded targets of every step and the recorded
``flagged_counts``. When it does not match (robots added or removed, goals changed mid-run) the page falls
back to the stall rule alone: a robot that moved less than
``stall_speed_fraction * max_speed * dt`` for ``stall_steps`` consecutive
steps.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = [
    "CELL_BUDGET",
    "MOVING",
    "STUCK",
    "ARRIVED",
    "ABSENT",
    "default_cells_every",
    "cell_steps",
    "step_status",
    "min_distances",
    "replay_payload",
    "replay_html",
    "write_replay",
]

#: Robot-cells stored by default (robots x stored steps): about 12 MB of page for
#: hexagonal cells. Runs below it store the cells of every step.
CELL_BUDGET = 200_000

#: Per-step status codes of the page.
MOVING, STUCK, ARRIVED, ABSENT = 0, 1, 2, 3
#: Final status codes (the order of :data:`bvcnav.simulation.STATUSES`).
_FINAL = ("reached", "deadlock", "timeout", "removed")


# --------------------------------------------------------------------- which steps


def default_cells_every(n_robots: int, steps: int, budget: int = CELL_BUDGET) -> int:
    """The smallest stride ``K`` with ``n_robots * ceil((steps + 1) / K) <= budget`` (at least 1).

    Examples
    --------
    >>> default_cells_every(100, 420), default_cells_every(1000, 2000)
    (1, 11)
    """
    frames = max(1, budget // max(n_robots, 1))
    return max(1, math.ceil((steps + 1) / frames))


def cell_steps(steps: int, every: int) -> np.ndarray:
    """Steps whose cells the page stores: ``0, K, 2K, ...`` and always the last step ``T``.

    Returns
    -------
    (S,) int array, increasing
    """
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise ValueError(f"cells_every: expected an integer >= 1, got {every!r}")
    return np.unique(np.append(np.arange(0, steps + 1, int(every)), steps))


# --------------------------------------------------------------------- derived per-step data


def _deadlock_options(result):
    from ..navigation import DeadlockOptions

    opts = (result.options or {}).get("deadlock")
    return opts if isinstance(opts, DeadlockOptions) else DeadlockOptions()


def _navigator_flags(result) -> np.ndarray | None:
    """(T+1, N) bool deadlock flags from a Navigator replayed over the positions; None if it disagrees."""
    from ..navigation import Navigator

    p = np.asarray(result.positions, dtype=float)
    counts = np.asarray(result.flagged_counts)
    targets = np.asarray(result.targets)
    if not np.isfinite(p).all() or len(counts) != len(p) - 1 or len(targets) != len(p) - 1:
        return None
    nav = Navigator(result.scenario, _deadlock_options(result))
    flags = np.zeros(p.shape[:2], dtype=bool)
    flagged = np.zeros(len(p) - 1, dtype=np.int64)
    for t in range(len(p) - 1):  # one vectorised update per step, as in the run
        if not np.array_equal(nav.targets(p[t]), targets[t]):
            return None  # not the run's navigation (goals changed, robots added or removed)
        nav.update(p[t], p[t + 1])
        flagged[t] = nav.flagged.sum()
        # Resolution clears a robot's flag the step it is raised; its detour shows it is stuck.
        flags[t + 1] = nav.flagged | (nav.detour_left > 0)
    return flags if np.array_equal(flagged, counts) else None


def _stall_flags(result, reached: np.ndarray) -> np.ndarray:
    """(T+1, N) bool: stalled (moved < stall_speed_fraction v dt) for stall_steps consecutive steps."""
    sc = result.scenario
    opt = _deadlock_options(result)
    p = np.asarray(result.positions, dtype=float)
    # mean distance per step between recorded rows (record_every K > 1 keeps every K-th step)
    moved = np.linalg.norm(np.diff(p, axis=0), axis=2) / np.diff(_row_steps(result))[:, None]
    stalled = np.zeros(p.shape[:2], dtype=bool)
    with np.errstate(invalid="ignore"):
        stalled[1:] = (moved < opt.stall_speed_fraction * sc.max_speed * sc.dt) & ~reached[1:]
    # run length of consecutive stalled steps ending at t: t - (last non-stalled step)
    t = np.arange(len(p))[:, None]
    last_break = np.maximum.accumulate(np.where(stalled, 0, t), axis=0)
    return (t - last_break) >= max(opt.stall_steps, 1)


def _row_steps(result) -> np.ndarray:
    """(T+1,) step index of each recorded row (``arange`` unless ``record_every`` thinned the run)."""
    recorded = getattr(result, "recorded_steps", None)
    n_rows = len(np.asarray(result.positions))
    return np.arange(n_rows) if recorded is None else np.asarray(recorded, dtype=np.int64)


def step_status(result) -> tuple[np.ndarray, str]:
    """Status of every robot at every recorded configuration.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    status : (T+1, N) uint8 array
        :data:`MOVING`, :data:`STUCK` (flagged by deadlock detection, until its detour ends),
        :data:`ARRIVED` (within ``goal_tolerance`` of its goal) or
        :data:`ABSENT` (NaN position).
    source : str
        ``"navigator"`` (exact flags, matching ``flagged_counts``) or
        ``"stall rule"`` (the fallback, see the module docstring).
    """
    sc = result.scenario
    p = np.asarray(result.positions, dtype=float)
    with np.errstate(invalid="ignore"):
        reached = np.linalg.norm(p - np.asarray(sc.goals)[None], axis=2) <= sc.goal_tolerance
    flags = _navigator_flags(result)
    source = "navigator"
    if flags is None:
        flags, source = _stall_flags(result, reached), "stall rule"
    status = np.full(p.shape[:2], MOVING, dtype=np.uint8)
    status[flags] = STUCK
    status[reached] = ARRIVED
    status[np.isnan(p).any(axis=2)] = ABSENT
    return status, source


def min_distances(positions) -> np.ndarray:
    """(T+1,) minimum pairwise distance at each configuration, m (inf with fewer than 2 robots).

    Each step looks only at pairs closer than ``d[t-1] + 2 max|p[t] - p[t-1]|``
    (the previous closest pair cannot have separated by more); any pair found
    that way gives the exact minimum, and when none is found a nearest-neighbour
    query over all robots does.

    Parameters
    ----------
    positions : (T+1, N, 2) array_like, m
        NaN rows (absent robots) are ignored.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(positions, dtype=float)
    out = np.full(len(p), np.inf)
    with np.errstate(invalid="ignore"):
        moves = np.nanmax(np.linalg.norm(np.diff(p, axis=0), axis=2), axis=1, initial=0.0) if p.shape[1] else None
    for t, q in enumerate(p):  # one k-d tree over all robots per step
        q = q[np.isfinite(q).all(axis=1)]
        if len(q) < 2:
            continue
        tree = cKDTree(q, balanced_tree=False, compact_nodes=False)
        if t > 0 and np.isfinite(out[t - 1]) and moves is not None:
            pairs = tree.query_pairs(out[t - 1] + 2 * moves[t - 1], output_type="ndarray")
            if len(pairs):
                out[t] = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1).min()
                continue
        d, _ = tree.query(q, k=2)
        out[t] = d[:, 1].min()
    return out


def _cells_and_targets(result, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertex counts (S, N), vertices (V, 2) and targets (S, N, 2) of the stored steps."""
    from .scene import cells_at, view_box

    sc = result.scenario
    n = sc.n_robots
    p = np.asarray(result.positions)
    targets = np.asarray(result.targets)
    view = view_box(result)
    counts = np.zeros((len(steps), n), dtype=np.int64)
    verts: list[np.ndarray] = []
    tgt = np.full((len(steps), n, 2), np.nan)
    for s, k in enumerate(steps):
        if len(targets):
            tgt[s] = targets[min(int(k), len(targets) - 1)]
        if not np.isfinite(p[k]).all():
            continue  # robots absent at this step: no cells stored
        cells = cells_at(result, int(k), view)
        counts[s] = cells.counts
        verts.append(np.asarray(cells.vertices))
    if counts.max(initial=0) > np.iinfo(np.uint16).max:
        raise ValueError(f"cells: a cell has {counts.max()} vertices, more than the page stores (65535)")
    vertices = np.concatenate(verts) if verts else np.zeros((0, 2))
    return counts, vertices, tgt


# --------------------------------------------------------------------- the page


def _b64(a, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<")).tobytes()).decode("ascii")


def _finite_json(value):
    """Metrics as JSON: non-finite floats become null, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {str(k): _finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_json(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def _polygons(polys) -> list[list[list[float]]]:
    return [] if polys is None else [np.asarray(q, dtype=float).round(6).tolist() for q in polys]


def _scene(result) -> dict:
    from .scene import view_box

    sc = result.scenario
    center = None
    if sc.center is not None:
        center = {"position": np.asarray(sc.center.position, dtype=float).tolist(), "radius": float(sc.center.radius)}
    return {
        "workspace": None if sc.workspace is None else _polygons([sc.workspace])[0],
        "regions": _polygons(sc.regions),
        "obstacles": _polygons(sc.obstacles),
        "erode": bool(sc.erode),
        "center": center,
        "view": view_box(result).tolist(),
    }


def replay_payload(result, cells_every: int | None = None) -> dict:
    """Everything the page shows, as a JSON-ready dict (arrays as base64 strings).

    Parameters
    ----------
    result : SimulationResult
        From :func:`bvcnav.simulate`, a :class:`~bvcnav.Simulator` or
        :func:`bvcnav.io.load_result`.
    cells_every : int, optional
        Store the cells (and targets) of every ``K``-th step and the last one;
        default :func:`default_cells_every`.

    Returns
    -------
    dict
        See the module docstring for the fields.
    """
    sc = result.scenario
    p = np.asarray(result.positions, dtype=float)
    steps, n = len(p) - 1, p.shape[1]
    every = default_cells_every(n, steps) if cells_every is None else cells_every
    stored = cell_steps(steps, every)
    status, source = step_status(result)
    counts, vertices, targets = _cells_and_targets(result, stored)
    final = np.asarray(result.status)
    final_code = np.select([final == s for s in _FINAL], np.arange(len(_FINAL)), len(_FINAL) - 1)
    return {
        "format": 1,
        "meta": {
            "name": sc.name,
            "controller": result.controller,
            "n": n,
            "steps": steps,
            "dt": float(sc.dt),
            # step index of each row when the run kept every K-th step only (else null)
            "row_steps": None if getattr(result, "recorded_steps", None) is None else _row_steps(result).tolist(),
            "safety_radius": float(sc.safety_radius),
            "max_speed": float(sc.max_speed),
            "goal_tolerance": float(sc.goal_tolerance),
            "status_source": source,
            "metrics": _finite_json(dict(result.metrics)),
        },
        "scene": _scene(result),
        "radius": _b64(_radii(sc), "f4"),
        "starts": _b64(sc.starts, "f4"),
        "goals": _b64(sc.goals, "f4"),
        "final_status": _b64(final_code, "u1"),
        "positions": _b64(p, "f4"),
        "headings": _headings(result, p.shape[:2]),
        "status": _b64(status, "u1"),
        "cells": {
            "every": int(every),
            "steps": stored.tolist(),
            "counts": _b64(counts, "u2"),
            "vertices": _b64(vertices, "f4"),
            "targets": _b64(targets, "f4"),
        },
        "chart": {
            "arrived": _b64((status == ARRIVED).sum(axis=1), "i4"),
            "min_distance": _b64(np.minimum(min_distances(p), np.finfo(np.float32).max), "f4"),
        },
    }


def _headings(result, shape: tuple) -> str | None:
    """(T+1) * N float32 headings (rad, base64) of robots that have one (differential drive), else None."""
    h = getattr(result, "headings", None)
    if h is None:
        return None
    h = np.asarray(h, dtype=float)
    if h.shape != tuple(shape):
        return None
    return _b64(np.nan_to_num(h, nan=0.0), "f4")


def _radii(scenario) -> np.ndarray:
    """(N,) drawn radius of each robot, m: its own radius in a mixed fleet, else ``safety_radius``."""
    radii = getattr(scenario, "radii", None)
    n = scenario.n_robots
    return np.full(n, scenario.safety_radius) if radii is None else np.broadcast_to(np.asarray(radii, float), (n,))


def _template(name: str) -> str:
    return resources.files("bvcnav.viz").joinpath("templates", name).read_text(encoding="utf-8")


def replay_html(result, cells_every: int | None = None) -> str:
    """The replay page of ``result`` as one HTML document (no external resources).

    Parameters
    ----------
    result : SimulationResult
    cells_every : int, optional
        See :func:`replay_payload`.

    Returns
    -------
    str
    """
    payload = json.dumps(replay_payload(result, cells_every), separators=(",", ":"), allow_nan=False)
    # Inside <script>, "</" could end the element early; "<\/" is the same JSON string.
    payload = payload.replace("</", "<\\/")
    script = _template("replay.js").replace("</", "<\\/")
    parts = {"TITLE": html.escape(f"bvcnav replay: {result.scenario.name}"), "DATA": payload, "SCRIPT": script}
    # one pass, so that text substituted (e.g. a scenario name) is never scanned for markers again
    return re.sub(r"__(TITLE|DATA|SCRIPT)__", lambda m: parts[m.group(1)], _template("replay.html"))


def write_replay(result, path, cells_every: int | None = None) -> Path:
    """Write :func:`replay_html` to ``path`` atomically (a temporary file renamed into place).

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
        Conventionally ``DIR/replay.html``; opens from disk in any browser.
    cells_every : int, optional
        See :func:`replay_payload`.

    Returns
    -------
    Path

    Examples
    --------
    >>> from bvcnav import scenarios, simulate
    >>> from bvcnav.viz.replay import write_replay
    >>> write_replay(simulate(scenarios.intersection()), "replay.html")  # doctest: +SKIP
    """
    from ..io import atomic_path

    page = replay_html(result, cells_every)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return path
