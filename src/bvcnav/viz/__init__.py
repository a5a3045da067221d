"""Pictures of a simulation: snapshots with cells, trajectories, animated GIFs.

The only part of bvcnav that imports matplotlib. Every function takes a
:class:`~bvcnav.simulation.SimulationResult` (from :func:`bvcnav.simulate` or
:func:`bvcnav.io.load_result`). Cells are taken from ``result.cells`` when the
run recorded them (``simulate(..., record_cells=True)``) and otherwise
recomputed from the positions for the drawn steps only.

Functions given ``ax=None`` create a figure with :mod:`matplotlib.pyplot`
(matplotlib falls back to the non-interactive Agg backend when there is no
display). :func:`snapshots_figure`, :func:`trajectories_figure` and
:func:`animate` build a bare :class:`matplotlib.figure.Figure` with an Agg
canvas, never touching pyplot, so they work headless and leave no open figures.

Examples
--------
>>> from bvcnav import scenarios, simulate, viz
>>> result = simulate(scenarios.intersection())
>>> fig = viz.snapshots_figure(result)           # start, middle, end
>>> fig.savefig("snapshots.png")                 # doctest: +SKIP
>>> viz.animate(result, "run.gif")               # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .scene import SceneArtists, cells_at, display_name, robot_colors, view_box

__all__ = [
    "plot_snapshot",
    "save_png",
    "plot_trajectories",
    "snapshots_figure",
    "trajectories_figure",
    "animate",
    "animation_job",
    "snapshot_steps",
    "frame_steps",
    "robot_colors",
    "view_box",
    "cells_at",
]


def _new_axes(figsize=(6.0, 6.0)):
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def _agg_figure(figsize, dpi=100):
    """A Figure with an Agg canvas, not registered with pyplot (headless, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _check_step(result, step: int) -> int:
    last = len(result.positions) - 1
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or not -last - 1 <= step <= last:
        raise ValueError(f"step: expected an integer in [0, {last}], got {step!r}")
    return int(step) % (last + 1)


def snapshot_steps(result, count: int = 3) -> np.ndarray:
    """``count`` evenly spaced steps from 0 to T (start, middle, end for 3).

    Returns
    -------
    (count,) int array
    """
    return np.linspace(0, len(result.positions) - 1, count).round().astype(int)


def frame_steps(result, max_frames: int = 150) -> np.ndarray:
    """Evenly spaced steps from 0 to T, at most ``max_frames``, always including both ends.

    Returns
    -------
    (F,) int array, F <= max_frames
    """
    if max_frames < 2:
        raise ValueError(f"max_frames: expected an integer >= 2, got {max_frames}")
    last = len(result.positions) - 1
    return np.unique(np.linspace(0, last, min(last + 1, max_frames)).round().astype(int))


def _zoom_view(result, step: int, view: np.ndarray) -> np.ndarray | None:
    """A square box around the densest 80 % of robots at ``step`` when they crowd a small part of ``view``."""
    p = np.asarray(result.positions[step])
    lo, hi = np.quantile(p, 0.1, axis=0), np.quantile(p, 0.9, axis=0)
    extent = float((hi - lo).max())
    if result.scenario.n_robots <= 30 or extent > 0.3 * float((view[1] - view[0]).min()):
        return None
    half = 0.5 * extent + max(0.15 * extent, 4 * result.scenario.safety_radius)
    mid = 0.5 * (lo + hi)
    return np.array([mid - half, mid + half])


def plot_snapshot(result, step: int, ax=None, *, show_cells: bool = True, view=None, zoom="auto"):
    """Draw the configuration at ``step``: cells, robots, trajectories so far.

    Shows the workspace outline, the center region (dashed), each robot's
    buffered Voronoi cell as a translucent polygon in the robot's colour, each
    robot as a disc of radius ``safety_radius``, start (o) and goal (x)
    markers, and the path of every robot up to ``step``.

    Parameters
    ----------
    result : SimulationResult
    step : int
        0 <= step <= T (negative counts from the end).
    ax : matplotlib Axes, optional
        Default: a new 6 x 6 inch figure.
    show_cells : bool
    view : (2, 2) array, m, optional
        Axis limits ``[[xmin, ymin], [xmax, ymax]]``; default :func:`view_box`.
    zoom : "auto" or bool
        Add an inset magnifying the robots when more than 30 of them crowd
        less than 30 % of the view (e.g. all in the center region); ``"auto"``
        does so only then, False never.

    Returns
    -------
    matplotlib Axes
    """
    step = _check_step(result, step)
    ax = _new_axes() if ax is None else ax
    scene = SceneArtists(ax, result, view, show_cells=show_cells)
    scene.update(step)
    inset_view = _zoom_view(result, step, scene.view) if zoom else None
    if inset_view is not None:
        inset = ax.inset_axes([0.0, 0.0, 0.46, 0.46], zorder=10)
        zoomed = SceneArtists(inset, result, inset_view, show_cells=show_cells, show_trails=False)
        zoomed.update(step)
        zoomed.title.set_text("")
        inset.set_xlabel("")
        inset.set_ylabel("")
        inset.tick_params(labelleft=False, labelbottom=False, direction="in")
        inset.set_facecolor("white")
        ax.indicate_inset_zoom(inset, edgecolor="0.2")
    return ax


def plot_trajectories(result, ax=None, *, view=None):
    """Draw every robot's whole path, its start (o), goal (x) and final disc.

    Robots that did not reach their goal get a red outline.

    Parameters
    ----------
    result : SimulationResult
    ax : matplotlib Axes, optional
    view : (2, 2) array, m, optional

    Returns
    -------
    matplotlib Axes
    """
    ax = _new_axes() if ax is None else ax
    scene = SceneArtists(ax, result, view, show_cells=False)
    last = len(result.positions) - 1
    scene.update(last)
    failed = np.asarray(result.status) != "reached"
    edges = np.zeros((len(failed), 4))
    edges[:, 3] = 1.0
    edges[failed] = (0.85, 0.0, 0.0, 1.0)
    scene.robots.set_edgecolors(edges)
    scene.robots.set_linewidths(np.where(failed, 1.5, scene.robots.get_linewidths()[0]))
    _draw_goal_changes(ax, result)
    from ..simulation import STATUSES

    counts = {s: int(np.count_nonzero(np.asarray(result.status) == s)) for s in STATUSES}
    summary = ", ".join(f"{v} {k}" for k, v in counts.items() if v)
    steps = getattr(result, "steps", last)  # steps run (rows are the kept steps with record_every)
    scene.title.set_text(f"{display_name(result.scenario.name)}: trajectories, {steps} steps ({summary})")
    ax.legend(loc="upper right", fontsize="small", framealpha=0.8)
    return ax


def _draw_goal_changes(ax, result) -> None:
    """Unlabelled assignments (start to assigned goal, dotted) and every goal a robot was given (small x)."""
    from matplotlib.collections import LineCollection

    sc = result.scenario
    if getattr(sc, "assignment", "labelled") == "unlabelled":
        segs = np.stack([np.asarray(sc.starts), np.asarray(sc.goals)], axis=1)
        ax.add_collection(
            LineCollection(list(segs), colors="0.45", linestyles=":", linewidths=0.6, zorder=1, label="assignment")
        )
    hist = getattr(result, "goal_history", None)
    if hist is not None and len(hist) > sc.n_robots:
        ax.scatter(hist[:, 2], hist[:, 3], marker="x", s=8, c="0.55", linewidths=0.6, zorder=1, label="goals given")


def save_png(fig, path, *, colors: int | None = 256) -> Path:
    """Save ``fig`` as PNG, by default reduced to a ``colors``-colour palette (about 4x smaller).

    The figures are flat colours and translucent polygons, so a 256-colour
    palette without dithering is visually lossless. ``colors=None`` keeps RGBA.

    Parameters
    ----------
    fig : matplotlib Figure
    path : str or Path
    colors : int or None

    Returns
    -------
    Path
    """
    import io

    from PIL import Image

    path = Path(path)
    if colors is None:
        fig.savefig(path, format="png")
        return path
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    with Image.open(buf) as im:
        rgb = im.convert("RGB")
    rgb.quantize(colors=colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
        path, format="PNG", optimize=True
    )
    return path


def snapshots_figure(result, steps=None, *, dpi: int = 100, panel_size: float = 5.0):
    """A row of :func:`plot_snapshot` panels (default: start, middle, end).

    Parameters
    ----------
    result : SimulationResult
    steps : sequence of int, optional
        Default :func:`snapshot_steps` (3 panels).
    dpi : int
    panel_size : float, inches

    Returns
    -------
    matplotlib Figure (Agg canvas; call ``fig.savefig(path)``)
    """
    steps = snapshot_steps(result) if steps is None else [_check_step(result, s) for s in steps]
    fig = _agg_figure((panel_size * len(steps), panel_size + 0.4), dpi)
    axes = fig.subplots(1, len(steps), squeeze=False)[0]
    view = view_box(result)
    for ax, step in zip(axes, steps):
        plot_snapshot(result, int(step), ax, view=view)
    for ax in axes[1:]:
        ax.set_ylabel("")
    return fig


def trajectories_figure(result, *, dpi: int = 100, size: float = 6.0):
    """:func:`plot_trajectories` on its own Agg figure.

    Returns
    -------
    matplotlib Figure
    """
    fig = _agg_figure((size, size), dpi)
    plot_trajectories(result, fig.add_subplot())
    return fig


def _trail_steps(result, trail_seconds: float | None) -> int | None:
    if trail_seconds is None and result.scenario.n_robots > 30:
        trail_seconds = 10.0
    if trail_seconds is None:
        return None
    rows = np.asarray(result.step_indices)  # recorded steps (every K-th with record_every K)
    row_dt = result.scenario.dt * (rows[-1] - rows[0]) / max(len(rows) - 1, 1) if len(rows) > 1 else result.scenario.dt
    return max(1, round(trail_seconds / max(row_dt, result.scenario.dt)))  # in recorded rows


def animation_job(
    result,
    path,
    max_frames: int = 150,
    fps: float = 12.0,
    *,
    dpi: int = 80,
    size: float = 6.0,
    trail_seconds: float | None = None,
    workers: int = 1,
):
    """Start rendering the animation of :func:`animate`; returns an :class:`~bvcnav.viz.gif.AnimationJob`.

    With ``workers > 1`` the frames render in that many forked processes while
    the caller goes on (e.g. draws the PNGs); ``job.finish(progress)`` writes
    the file. Parameters as for :func:`animate`.
    """
    from .gif import AnimationJob

    return AnimationJob(
        result,
        path,
        frame_steps(result, max_frames),
        fps=fps,
        workers=workers,
        dpi=dpi,
        size=size,
        trail_steps=_trail_steps(result, trail_seconds),
    )


def animate(
    result,
    path,
    max_frames: int = 150,
    fps: float = 12.0,
    *,
    dpi: int = 80,
    size: float = 6.0,
    trail_seconds: float | None = None,
    progress=None,
    workers: int = 1,
) -> Path:
    """Write an animated GIF of the run: cells and robots moving, with trails.

    Frames are :func:`frame_steps` (at most ``max_frames``, evenly spaced over
    the run, first and last included); cells are recomputed for those steps
    only unless ``result.cells`` holds them. The artists are created once and
    updated per frame and blitted over a cached background, and all frames
    share one palette (see :mod:`bvcnav.viz.gif`); Pillow writes the file (no
    external programs, works headless).

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
        Output file; should end in ``.gif``.
    max_frames : int
    fps : float
        Frames per second of the GIF.
    dpi : int
        Pixels per inch; the GIF is ``size * dpi`` pixels square.
    size : float, inches
    trail_seconds : float, s, optional
        Length of the drawn trails. Default: the whole path for up to 30
        robots, the last 10 s for more (full paths of 100 robots hide the cells).
    progress : callable(done, total), optional
        Called after every frame.
    workers : int
        Processes that render frames (contiguous chunks, forked; 1 = this
        process). The file is the same for any number.

    Returns
    -------
    Path
    """
    job = animation_job(result, path, max_frames, fps, dpi=dpi, size=size, trail_seconds=trail_seconds, workers=workers)
    return job.finish(progress)
