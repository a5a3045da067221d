"""Pictures of 3D runs: mplot3d snapshots, top and side projections, an animated GIF.

Every function takes a :class:`bvcnav.space3d.SimulationResult3D` and builds
bare Agg figures (no pyplot state). Cells are drawn (translucent hulls of the
buffered polyhedra, clipped to the workspace or the scene box) only for runs
of at most :data:`MAX_CELLS_DRAWN` robots, where they stay readable.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _agg_figure, save_png
from .scene import display_name, robot_colors

__all__ = [
    "snapshots_3d_figure",
    "projections_figure",
    "trajectories_3d_figure",
    "animate_3d",
    "MAX_CELLS_DRAWN",
]

#: Cells are drawn for runs with at most this many robots.
MAX_CELLS_DRAWN = 40


def _steps(result, count: int) -> np.ndarray:
    return np.unique(np.linspace(0, result.steps, count).round().astype(int))


def _bounds(result) -> tuple[np.ndarray, np.ndarray]:
    sc = result.scenario
    if sc.box is not None:
        return np.asarray(sc.box[0]), np.asarray(sc.box[1])
    p = result.positions.reshape(-1, 3)
    pad = 2 * sc.safety_radius * max(1.0, sc.downwash)
    return np.nanmin(p, axis=0) - pad, np.nanmax(p, axis=0) + pad


def _box_edges(ax, lo, hi) -> None:
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for a in range(8):
        for b in range(a + 1, 8):
            if np.count_nonzero(corners[a] != corners[b]) == 1:
                ax.plot(*corners[[a, b]].T, color="0.6", lw=0.6)


def _draw_cells(ax, result, step: int, colors, lo, hi) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from scipy.spatial import ConvexHull, QhullError

    from ..space3d.cells import buffered_cells_3d

    sc = result.scenario
    cells = buffered_cells_3d(
        result.positions[step], sc.safety_radius, downwash=sc.downwash, workspace=sc.workspace_halfspaces
    )
    for i in range(cells.n_robots):
        v = cells.vertices(i, (lo, hi))
        if len(v) < 4:
            continue
        try:
            hull = ConvexHull(v)
        except QhullError:
            continue
        ax.add_collection3d(Poly3DCollection(v[hull.simplices], facecolor=colors[i], edgecolor="none", alpha=0.08))


def _panel(ax, result, step: int, lo, hi, *, cells: bool) -> None:
    sc = result.scenario
    p = result.positions
    colors = robot_colors(sc.n_robots)
    _box_edges(ax, lo, hi)
    if cells and sc.n_robots <= MAX_CELLS_DRAWN:
        _draw_cells(ax, result, step, colors, lo, hi)
    if step > 0 and sc.n_robots <= 200:
        for i in range(sc.n_robots):
            ax.plot(*p[: step + 1, i].T, color=colors[i], lw=0.6, alpha=0.7)
    ax.scatter(*sc.goals.T, marker="x", s=8, c=colors, alpha=0.5, depthshade=False)
    ax.scatter(*p[step].T, s=max(2.0, 400.0 / np.sqrt(sc.n_robots)), c=colors, depthshade=True)
    if sc.center is not None:
        u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 8j]
        c, r = sc.center.position, sc.center.radius
        ax.plot_wireframe(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="0.7",
            lw=0.4,
        )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{display_name(sc.name)}: t = {step * sc.dt:.1f} s (step {step})", fontsize=9)


def snapshots_3d_figure(result, steps=None, *, dpi: int = 100, panel_size: float = 5.0):
    """Start / middle / end in 3D (mplot3d): robots, paths so far, goals (x), workspace box, cells (small runs).

    Parameters
    ----------
    result : SimulationResult3D
    steps : sequence of int, optional
        Default: start, middle, end.

    Returns
    -------
    matplotlib Figure (Agg canvas)
    """
    steps = _steps(result, 3) if steps is None else np.asarray(steps, dtype=int)
    fig = _agg_figure((panel_size * len(steps), panel_size), dpi)
    lo, hi = _bounds(result)
    for k, step in enumerate(steps):
        ax = fig.add_subplot(1, len(steps), k + 1, projection="3d")
        _panel(ax, result, int(step), lo, hi, cells=True)
    return fig


def trajectories_3d_figure(result, *, dpi: int = 100, size: float = 6.0):
    """All paths in 3D at the end of the run."""
    fig = _agg_figure((size, size), dpi)
    lo, hi = _bounds(result)
    _panel(fig.add_subplot(projection="3d"), result, result.steps, lo, hi, cells=False)
    return fig


def projections_figure(result, *, dpi: int = 100, size: float = 5.0):
    """Top (x-y) and side (x-z) projections of every path; robots that did not arrive in red.

    Returns
    -------
    matplotlib Figure (Agg canvas)
    """
    sc = result.scenario
    p = result.positions
    colors = robot_colors(sc.n_robots)
    lo, hi = _bounds(result)
    fig = _agg_figure((2 * size, size), dpi)
    failed = np.asarray(result.status) != "reached"
    for k, (a, b, title) in enumerate(((0, 1, "top view (x-y)"), (0, 2, "side view (x-z)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        stride = max(1, sc.n_robots // 300)
        for i in range(0, sc.n_robots, stride):
            ax.plot(p[:, i, a], p[:, i, b], color=colors[i], lw=0.5, alpha=0.8)
        ax.scatter(sc.starts[:, a], sc.starts[:, b], s=6, facecolors="none", edgecolors=colors)
        ax.scatter(sc.goals[:, a], sc.goals[:, b], s=6, marker="x", c=colors)
        if failed.any():
            ax.scatter(p[-1, failed, a], p[-1, failed, b], s=20, facecolors="none", edgecolors="red")
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[a] + " (m)")
        ax.set_ylabel("xyz"[b] + " (m)")
        ax.set_title(f"{display_name(sc.name)}: {title}", fontsize=9)
    return fig


def animate_3d(result, path, max_frames: int = 40, fps: float = 8.0, *, dpi: int = 70, size: float = 6.0) -> Path:
    """An animated GIF of the robots moving in 3D (the view turns slowly about the vertical).

    One figure is drawn once and its artists updated per frame (robots,
    paths, title, view angle).

    Parameters
    ----------
    result : SimulationResult3D
    path : str or Path
    max_frames : int
    fps : float
    """
    from PIL import Image

    sc = result.scenario
    p = result.positions
    steps = _steps(result, max_frames)
    lo, hi = _bounds(result)
    fig = _agg_figure((size, size), dpi)
    ax = fig.add_subplot(projection="3d")
    _panel(ax, result, 0, lo, hi, cells=False)
    colors = robot_colors(sc.n_robots)
    robots = ax.collections[-1]
    trails = []
    if sc.n_robots <= 200:
        trails = [
            ax.plot(p[:1, i, 0], p[:1, i, 1], p[:1, i, 2], color=colors[i], lw=0.6)[0] for i in range(sc.n_robots)
        ]
    frames = []
    for k, step in enumerate(steps):
        robots._offsets3d = tuple(p[step].T)
        for i, line in enumerate(trails):
            line.set_data_3d(*p[: step + 1, i].T)
        ax.set_title(f"{display_name(sc.name)}: t = {step * sc.dt:.1f} s (step {step})", fontsize=9)
        ax.view_init(elev=25, azim=-60 + 90 * k / max(len(steps) - 1, 1))
        fig.canvas.draw()
        rgba = np.asarray(fig.canvas.buffer_rgba())
        frames.append(Image.fromarray(rgba[..., :3]).quantize(colors=128, dither=Image.Dither.NONE))
    path = Path(path)
    frames[0].save(
        path, format="GIF", save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0, optimize=True
    )
    return path


def save_pictures_3d(result, directory, *, gif: bool = True) -> dict[str, Path]:
    """snapshots.png, projections.png, final.png and (``gif``) animation.gif, each written atomically."""
    from ..io import atomic_path

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, make in (
        ("snapshots.png", snapshots_3d_figure),
        ("projections.png", projections_figure),
        ("final.png", trajectories_3d_figure),
    ):
        with atomic_path(d / name) as tmp:
            save_png(make(result), tmp)
        out[name] = d / name
    if gif:
        with atomic_path(d / "animation.gif") as tmp:
            animate_3d(result, tmp)
        out["animation.gif"] = d / "animation.gif"
    return out
