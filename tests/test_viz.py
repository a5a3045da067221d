"""Pictures: what is drawn matches the simulation (cells, true-radius robots, center, paths)."""

from __future__ import annotations

import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from PIL import Image
from shapely.geometry import Point, Polygon, box

from bvcnav import scenarios, simulate, viz
from bvcnav.viz.scene import SceneArtists


@pytest.fixture(scope="module")
def crossing():
    return simulate(scenarios.intersection(), record_cells=True)


@pytest.fixture(scope="module")
def ring():
    """Open plane with a center region: 8 robots on a 4 m circle."""
    return simulate(scenarios.circle(n=8, radius=4.0, seed=1, center_radius=0.8), record_cells=True)


def _without_cells(result):
    from dataclasses import replace

    return replace(result, cells=None)


def test_snapshot_draws_each_cell_robot_and_the_center_at_true_size(crossing):
    step = crossing.steps // 2
    ax = viz.plot_snapshot(crossing, step)
    assert ax.get_aspect() == 1.0
    n, rs = crossing.scenario.n_robots, crossing.scenario.safety_radius
    polys = [
        c
        for c in ax.collections
        if isinstance(c, matplotlib.collections.PolyCollection)
        and not isinstance(c, matplotlib.collections.EllipseCollection)
    ]
    (cells,) = polys
    drawn = cells.get_paths()
    assert len(drawn) == n
    for i, path in enumerate(drawn):  # the drawn polygon is the recorded cell of robot i
        np.testing.assert_allclose(path.vertices[:-1], crossing.cells[step].cell(i))  # closed path
    faces = cells.get_facecolors()
    assert len({tuple(np.round(f, 3)) for f in faces}) == n  # every cell its own colour
    assert np.all((faces[:, 3] > 0) & (faces[:, 3] < 1))  # translucent
    (robots,) = [c for c in ax.collections if isinstance(c, matplotlib.collections.EllipseCollection)]
    np.testing.assert_allclose(robots.get_offsets(), crossing.positions[step])
    np.testing.assert_allclose(robots._widths, rs)  # half-widths in data units = r_s
    assert robots._units == "xy"
    circles = [p for p in ax.patches if isinstance(p, matplotlib.patches.Circle)]
    assert len(circles) == 1 and circles[0].get_radius() == crossing.scenario.center.radius
    outline = [p for p in ax.patches if isinstance(p, matplotlib.patches.Polygon)]
    assert len(outline) == 1
    matplotlib.pyplot.close(ax.figure)


def test_recomputed_cells_equal_the_recorded_ones(crossing):
    """Without recorded cells the picture recomputes them: same polygons (workspace case)."""
    bare = _without_cells(crossing)
    for step in (0, crossing.steps // 2, crossing.steps):
        got, want = viz.cells_at(bare, step), crossing.cells[step]
        np.testing.assert_array_equal(got.offsets, want.offsets)
        np.testing.assert_allclose(got.vertices, want.vertices, atol=1e-12)


def test_open_plane_cells_are_recorded_cells_clipped_to_the_view(ring):
    """Open plane: drawn cell i == (simulated cell i) ∩ view box, and contains robot i."""
    bare = _without_cells(ring)
    view = viz.view_box(bare)
    view_poly = box(*view[0], *view[1])
    assert view_poly.contains(Polygon(np.concatenate([ring.positions.reshape(-1, 2), ring.scenario.goals])).convex_hull)
    for step in (0, ring.steps // 3, ring.steps):
        drawn = viz.cells_at(bare, step, view)
        for i in range(ring.scenario.n_robots):
            got = Polygon(drawn.cell(i))
            want = Polygon(ring.cells[step].cell(i)).intersection(view_poly)
            assert got.hausdorff_distance(want) < 1e-9 * (1.0 + np.abs(view).max())  # robust to GEOS overlay
            # in its cell, boundary included (a robot that reached a cell vertex sits on it)
            assert got.distance(Point(ring.positions[step][i])) < 1e-9


def test_snapshots_figure_has_start_middle_end_panels(crossing):
    fig = viz.snapshots_figure(crossing)
    titles = [ax.get_title() for ax in fig.axes]
    T = crossing.steps
    assert len(titles) == 3
    assert [f"step {s}/{T}" in t for t, s in zip(titles, (0, round(T / 2), T))] == [True] * 3


def test_trajectories_show_every_path_and_flag_failed_robots():
    result = simulate(scenarios.intersection(), max_steps=5)
    ax = viz.plot_trajectories(result)
    (trails,) = [c for c in ax.collections if isinstance(c, matplotlib.collections.LineCollection)]
    segments = trails.get_segments()
    assert len(segments) == 3
    for i, seg in enumerate(segments):
        np.testing.assert_allclose(seg, result.positions[:, i])
    (robots,) = [c for c in ax.collections if isinstance(c, matplotlib.collections.EllipseCollection)]
    np.testing.assert_allclose(robots.get_edgecolors()[:, :3], [[0.85, 0, 0]] * 3)  # all timed out
    matplotlib.pyplot.close(ax.figure)


def test_frame_steps_subsample_evenly_and_keep_both_ends(crossing):
    frames = viz.frame_steps(crossing, max_frames=10)
    assert frames[0] == 0 and frames[-1] == crossing.steps
    assert len(frames) == 10 and np.all(np.diff(frames) > 0)
    np.testing.assert_array_equal(viz.frame_steps(crossing, 1000), np.arange(crossing.steps + 1))
    with pytest.raises(ValueError, match="max_frames"):
        viz.frame_steps(crossing, 1)


def test_animate_writes_a_gif_whose_frames_move(ring, tmp_path):
    path = viz.animate(_without_cells(ring), tmp_path / "a.gif", max_frames=12, dpi=50, size=4)
    with Image.open(path) as im:
        assert im.n_frames == len(viz.frame_steps(ring, 12))
        assert im.size == (200, 200)
        im.seek(0)
        first = np.asarray(im.convert("RGB")).astype(int)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB")).astype(int)
    assert np.abs(first - last).sum(axis=2).astype(bool).mean() > 0.01  # robots and cells moved


def test_snapshot_rejects_a_step_outside_the_run(crossing):
    with pytest.raises(ValueError, match=r"step: expected an integer in \[0, "):
        viz.plot_snapshot(crossing, crossing.steps + 1)


def test_scene_update_moves_only_data(crossing):
    """One artist set serves every step (what the GIF relies on)."""
    fig = viz.snapshots_figure(crossing, steps=[0])
    ax = fig.axes[0]
    scene = SceneArtists(fig.add_axes([0, 0, 1, 1]), crossing)
    before = len(scene.ax.collections)
    for step in (0, 10, crossing.steps):
        scene.update(step)
        np.testing.assert_allclose(scene.robots.get_offsets(), crossing.positions[step])
        assert len(scene.trails.get_segments()) == (3 if step else 0)
    assert len(scene.ax.collections) == before
    assert ax is not scene.ax


def test_matplotlib_is_not_imported_by_the_library_or_cli():
    code = "import sys, bvcnav, bvcnav.io, bvcnav.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
