"""The drawn scene of one step: workspace, center region, cells, robots, trails.

:class:`SceneArtists` creates every matplotlib artist once and
:meth:`SceneArtists.update` only changes their data, so a snapshot and every
frame of an animation are drawn by the same code, and an animation frame costs
one ``set_verts`` / ``set_offsets`` / ``set_segments`` per collection.

Robots are discs of their true radius (``r_s``, or ``r_i`` in a mixed fleet) in data units (an
``EllipseCollection`` with ``units="xy"``: unlike markers it scales with the
axes, and unlike a ``PatchCollection`` of ``Circle`` patches its centres can be
moved with ``set_offsets``).
"""

from __future__ import annotations

import copy

import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.colors import hsv_to_rgb
from matplotlib.patches import Circle, Polygon

from ..cells import Cells, compute_cells, open_plane_bounds
from ..workspace import workspace_of

__all__ = ["robot_colors", "display_name", "view_box", "cells_at", "SceneArtists"]

_GOLDEN = 0.6180339887498949


def robot_colors(n: int) -> np.ndarray:
    """(n, 3) RGB colours; consecutive robots (neighbours on a circle) get far-apart hues.

    Hue ``i * 0.618 mod 1`` (golden-ratio stepping), with saturation and value
    varied in a short cycle so that many robots stay distinguishable.
    """
    i = np.arange(n)
    hsv = np.stack([(i * _GOLDEN) % 1.0, 0.55 + 0.2 * (i % 3) / 2, 0.95 - 0.15 * (i % 2)], axis=1)
    return hsv_to_rgb(hsv)


def display_name(name: str, limit: int = 40) -> str:
    """A scenario name fit for a title: control characters as ``?``, at most ``limit`` characters."""
    text = "".join(c if c.isprintable() else "?" for c in name)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def view_box(result) -> np.ndarray:
    """Axis limits ``[[xmin, ymin], [xmax, ymax]]`` (m) that show the whole run.

    The workspace's bounding box when there is one; otherwise the bounding box
    of all positions, goals and the center region, grown by
    ``max(5 % of the extent, 4 r_s, 0.5 m)`` on every side.
    """
    sc = result.scenario
    if sc.workspace is not None or sc.regions:
        pts = np.asarray(sc.workspace) if sc.workspace is not None else np.concatenate(sc.regions)
        margin = 0.02 * float(np.ptp(pts, axis=0).max())
    else:
        parts = [np.asarray(result.positions).reshape(-1, 2), sc.goals]
        if sc.center is not None:
            c, r = sc.center.position, sc.center.radius
            parts.append(np.array([c - r, c + r]))
        pts = np.concatenate(parts)
        margin = max(0.05 * float((np.nanmax(pts, axis=0) - np.nanmin(pts, axis=0)).max()), 4 * sc.max_radius, 0.5)
    return np.array([np.nanmin(pts, axis=0) - margin, np.nanmax(pts, axis=0) + margin])


def cells_at(result, step: int, view: np.ndarray | None = None) -> Cells:
    """The cells of ``result.positions[step]``: the ones the run used.

    Recorded cells when the run kept them; otherwise recomputed through the
    run's world model (:class:`bvcnav.world.World`) with the step's targets
    and, with regions or obstacles, the recorded region of each robot, so
    the picture shows exactly the cells the run used.

    Parameters
    ----------
    result : SimulationResult
    step : int
        0 <= step <= T.
    view : (2, 2) array, m, optional
        ``[[xmin, ymin], [xmax, ymax]]``; in the open plane the run's box is
        intersected with this box (default :func:`view_box`) so that every
        polygon is bounded and drawable (the cells inside the view are
        unchanged).

    Returns
    -------
    Cells
    """
    if result.cells is not None and len(result.cells) == len(result.positions):
        return result.cells[step]
    from ..world import World

    sc = result.scenario
    world = World(sc)
    p = np.asarray(result.positions[step], dtype=float)
    targets = np.asarray(result.targets[min(step, len(result.targets) - 1)]) if len(result.targets) else sc.goals
    region = None if result.regions is None else np.asarray(result.regions[step])
    present = ~np.isnan(p[:, 0])  # robots absent at this step (fleet changes) have no cell
    if not present.all():
        rows = np.flatnonzero(present)
        world = copy.copy(world)
        for name in ("radii", "weights"):
            value = getattr(world, name)
            if isinstance(value, np.ndarray):
                setattr(world, name, value[rows])
        p, targets = p[rows], np.asarray(targets)[rows]
        region = None if region is None else region[rows]
    targets = np.where(np.isnan(targets), p, targets)  # a robot that joined this step has no target yet
    if world.kind != "open":
        return _padded_cells(world.cells(p, targets, region=region), present)
    view = view_box(result) if view is None else np.asarray(view, dtype=float)
    box = open_plane_bounds(p, targets)
    lo = np.maximum(box[0], view[0])
    hi = np.minimum(box[2], view[1])
    bounds = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    return _padded_cells(compute_cells(p, world.radii, None, bounds=bounds, weights=world.weights), present)


def _padded_cells(cells: Cells, present: np.ndarray) -> Cells:
    """``cells`` of the robots ``present`` (N,) bool, with empty cells for the absent ones."""
    if present.all():
        return cells
    rows = np.flatnonzero(present)
    n = len(present)
    offsets = np.zeros(n + 1, dtype=np.int64)
    offsets[rows + 1] = np.diff(cells.offsets)
    ptr = np.zeros(n + 1, dtype=np.int64)
    ptr[rows + 1] = np.diff(cells.neighbour_ptr)
    return Cells(cells.vertices, np.cumsum(offsets), np.cumsum(ptr), rows[cells.neighbour_idx].astype(np.int64))


def draw_workspace_model(ax, scenario) -> None:
    """Regions (light fill, thin outlines: overlaps show darker) and obstacles (grey, with the
    ``r_s`` grown outline when eroded) of a scenario; nothing for Guo & Zuo's convex workspace."""
    regions = scenario.regions or ()
    for k, r in enumerate(regions):
        ax.add_patch(
            Polygon(
                r,
                closed=True,
                facecolor=(0.2, 0.4, 0.8, 0.07),
                edgecolor=(0.1, 0.2, 0.5, 0.8),
                linewidth=1.0,
                zorder=1,
                label="regions" if k == 0 else None,
            )
        )
    # eroded regions (not the stand-in box of obstacles in the open plane)
    ws = workspace_of(scenario) if scenario.erode and scenario.regions else None
    if ws is not None:
        for r in ws.free_regions:
            if len(r):
                ax.add_patch(
                    Polygon(
                        r,
                        closed=True,
                        fill=False,
                        edgecolor=(0.1, 0.2, 0.5, 0.35),
                        linestyle=":",
                        linewidth=0.8,
                        zorder=1,
                    )
                )
    for k, o in enumerate(scenario.obstacles or ()):
        ax.add_patch(
            Polygon(
                o,
                closed=True,
                facecolor="0.45",
                edgecolor="0.15",
                linewidth=0.8,
                zorder=2.5,
                label="obstacles" if k == 0 else None,
            )
        )
        if scenario.erode:
            ring = _grown_outline(o, scenario.safety_radius)
            ax.add_patch(
                Polygon(ring, closed=True, fill=False, edgecolor="0.3", linestyle=":", linewidth=0.8, zorder=2.5)
            )


def _grown_outline(poly: np.ndarray, r: float, arc_points: int = 8) -> np.ndarray:
    """Outline of a CCW convex polygon grown by a disc of radius r (edges moved out, round corners)."""
    v = np.asarray(poly, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    out = []
    for k in range(len(v)):
        a0 = np.arctan2(*nrm[k - 1][::-1])
        a1 = np.arctan2(*nrm[k][::-1])
        if a1 < a0:
            a1 += 2 * np.pi
        for a in np.linspace(a0, a1, arc_points):
            out.append(v[k] + r * np.array([np.cos(a), np.sin(a)]))
    return np.array(out)


class SceneArtists:
    """All artists of one step of ``result`` on ``ax``; :meth:`update` moves them to another step.

    Parameters
    ----------
    ax : matplotlib Axes
    result : SimulationResult
    view : (2, 2) array, m, optional
        Axis limits (default :func:`view_box`).
    show_cells, show_trails : bool
    trail_steps : int, optional
        Draw only the last ``trail_steps`` steps of each path (default: all).
    """

    def __init__(
        self,
        ax,
        result,
        view=None,
        *,
        show_cells: bool = True,
        show_trails: bool = True,
        trail_steps: int | None = None,
    ):
        self.trail_steps = trail_steps
        sc = result.scenario
        self.ax = ax
        self.result = result
        self.view = view_box(result) if view is None else np.asarray(view, dtype=float)
        n = sc.n_robots
        self.colors = robot_colors(n)
        # Line widths and marker sizes shrink with the number of robots.
        small = n > 30
        ax.set_aspect("equal")
        ax.set_xlim(self.view[0, 0], self.view[1, 0])
        ax.set_ylim(self.view[0, 1], self.view[1, 1])
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        if sc.workspace is not None:
            ax.add_patch(Polygon(sc.workspace, closed=True, fill=False, edgecolor="black", linewidth=1.5, zorder=1))
        draw_workspace_model(ax, sc)
        if sc.center is not None:
            ax.add_patch(
                Circle(
                    sc.center.position,
                    sc.center.radius,
                    facecolor=(0.5, 0.5, 0.5, 0.12),
                    edgecolor="0.25",
                    linestyle="--",
                    linewidth=1.2,
                    zorder=4,
                )
            )
        self.cells = None
        if show_cells:
            self.cells = PolyCollection(
                [],
                facecolors=np.column_stack([self.colors, np.full(n, 0.35)]),
                edgecolors=np.column_stack([self.colors * 0.6, np.full(n, 0.9)]),
                linewidths=0.5 if small else 1.0,
                zorder=2,
            )
            ax.add_collection(self.cells)
        self.trails = None
        if show_trails:
            self.trails = LineCollection(
                [], colors=self.colors * 0.8, linewidths=0.45 if small else 1.2, alpha=0.6 if small else 0.8, zorder=3
            )
            ax.add_collection(self.trails)
        ms = 10 if small else 40
        ax.scatter(
            sc.starts[:, 0],
            sc.starts[:, 1],
            s=ms,
            facecolors="none",
            edgecolors=self.colors * 0.8,
            linewidths=0.8,
            marker="o",
            zorder=5,
            label="start",
        )
        ax.scatter(
            sc.goals[:, 0],
            sc.goals[:, 1],
            s=ms * 1.5,
            c=self.colors * 0.7,
            marker="x",
            linewidths=1.0 if small else 1.8,
            zorder=5,
            label="goal",
        )
        d = 2 * np.asarray(sc.robot_radii, dtype=float)  # each robot's true disc (mixed fleets differ)
        self.robots = EllipseCollection(
            d,
            d,
            np.zeros(n),
            units="xy",
            offsets=np.asarray(sc.starts),
            offset_transform=ax.transData,
            facecolors=self.colors,
            edgecolors="black",
            linewidths=0.3 if small else 0.8,
            zorder=6,
        )
        ax.add_collection(self.robots)
        self.heading_marks = None  # robots with a heading (differential drive): a radius toward it
        if getattr(result, "headings", None) is not None:
            self._mark_length = d / 2
            self.heading_marks = LineCollection([], colors="black", linewidths=0.5 if small else 1.2, zorder=7)
            ax.add_collection(self.heading_marks)
        self.title = ax.set_title("")

    def update(self, step: int, cells: Cells | None = None) -> list:
        """Show ``positions[step]`` (and trails up to it); returns the changed artists.

        Parameters
        ----------
        step : int
            0 <= step <= T.
        cells : Cells, optional
            The cells to draw; default :func:`cells_at`.
        """
        pos = np.asarray(self.result.positions)
        p = pos[step]
        self.robots.set_offsets(p)
        changed = [self.robots, self.title]
        if self.heading_marks is not None:
            th = np.asarray(self.result.headings[step], dtype=float)
            tip = p + self._mark_length[:, None] * np.column_stack([np.cos(th), np.sin(th)])
            self.heading_marks.set_segments(list(np.stack([p, tip], axis=1)))
            changed.append(self.heading_marks)
        if self.cells is not None:
            cells = cells_at(self.result, step, self.view) if cells is None else cells
            self.cells.set_verts(cells.as_list())
            changed.append(self.cells)
        if self.trails is not None:
            first = 0 if self.trail_steps is None else max(0, step - self.trail_steps)
            self.trails.set_segments(list(pos[first : step + 1].transpose(1, 0, 2)) if step > first else [])
            changed.append(self.trails)
        sc = self.result.scenario
        k = int(self.result.step_indices[step]) if hasattr(self.result, "step_indices") else step  # kept steps
        last = int(self.result.steps) if hasattr(self.result, "step_indices") else len(pos) - 1
        self.title.set_text(f"{display_name(sc.name)}: t = {k * sc.dt:.1f} s (step {k}/{last})")
        return changed
