"""Fast GIF frames: blit the moving artists over a cached background, quantize to one palette,
and render chunks of frames in worker processes.

Re-rendering the whole figure (axes, ticks, labels) for every frame and letting
Pillow build a new dithered palette per frame costs ~0.3 s and ~80 KB per frame
for 100 robots. :class:`FrameRenderer` instead

* renders the static part of the figure once and, per frame, restores that
  background and draws only the animated artists (matplotlib blitting);
* maps every frame onto one fixed palette without dithering, which is fast and
  lets the GIF's LZW compression and frame differencing work well.

:class:`AnimationJob` splits the frames into contiguous chunks, renders them in
forked worker processes (each with its own figure: the same palette, since it
is computed from the same two sample frames) while the caller does other work,
and writes the GIF with Pillow when :meth:`AnimationJob.finish` is called.
"""

from __future__ import annotations

import io
import multiprocessing
import os
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import cast

import numpy as np
from PIL import Image

__all__ = ["FrameRenderer", "AnimationJob"]


class FrameRenderer:
    """One Agg figure of ``result`` that renders single frames as palette images.

    Parameters
    ----------
    result : SimulationResult
    palette_steps : (int, int)
        The steps whose frames define the 256-colour palette (the last step,
        with all trails, and the first); they also fix the layout.
    dpi : int
    size : float, inches
    trail_steps : int, optional
        Length of the drawn trails in steps (default: the whole path).
    """

    def __init__(self, result, palette_steps, *, dpi: int, size: float, trail_steps: int | None):
        from . import _agg_figure
        from .scene import SceneArtists

        self.fig = _agg_figure((size, size), dpi)
        self.scene = SceneArtists(self.fig.add_subplot(), result, trail_steps=trail_steps)
        samples = [self._draw_all(int(step)) for step in palette_steps]
        self.palette = Image.fromarray(np.concatenate(samples, axis=0)).quantize(
            colors=256, method=Image.Quantize.MEDIANCUT
        )
        self.fig.set_layout_engine("none")
        scene = self.scene
        self.moving = [a for a in (scene.cells, scene.trails, scene.robots, scene.title) if a is not None]
        for artist in self.moving:
            artist.set_animated(True)
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def _draw_all(self, step: int) -> np.ndarray:
        self.scene.update(step)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def frame(self, step: int) -> Image.Image:
        """The frame of ``step`` as a palette ("P") image."""
        canvas = self.fig.canvas
        self.scene.update(step)
        canvas.restore_region(self._background)
        for artist in self.moving:
            self.fig.draw_artist(artist)
        rgb = np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3])
        return Image.fromarray(rgb).quantize(palette=self.palette, dither=Image.Dither.NONE)


def _encode(image: Image.Image) -> bytes:
    """A palette image as PNG bytes (lossless, small to send between processes)."""
    buf = io.BytesIO()
    image.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _chunk_worker(conn, result, steps, palette_steps, options) -> None:
    """Render ``steps`` in a worker: sends ("frame", None) per frame, then ("done", [png bytes])."""
    try:
        renderer = FrameRenderer(result, palette_steps, **options)
        frames = []
        for step in steps:
            frames.append(_encode(renderer.frame(int(step))))
            conn.send(("frame", None))
        conn.send(("done", frames))
    except BaseException as exc:  # reported to the parent, which raises
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _fork_context():
    """The fork start method, or None where it is unavailable (then frames render in-process)."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return None
    return multiprocessing.get_context("fork")


class AnimationJob:
    """Render the frames of an animated GIF, in worker processes when ``workers > 1``.

    The workers start at construction; :meth:`finish` collects the frames and
    writes the file. Use :func:`bvcnav.viz.animate` for the one-call form.

    Parameters
    ----------
    result : SimulationResult
    path : str or Path
    steps : (F,) int array
        The steps shown, in order.
    fps : float
    workers : int
        Processes rendering frames (1: in this process, during :meth:`finish`).
    dpi, size, trail_steps
        As for :class:`FrameRenderer`.
    """

    def __init__(self, result, path, steps, *, fps: float, workers: int, dpi: int, size: float, trail_steps):
        self.result = result
        self.path = Path(path)
        self.steps = np.asarray(steps, dtype=int)
        self.fps = fps
        self.options = {"dpi": dpi, "size": size, "trail_steps": trail_steps}
        self.palette_steps = (int(self.steps[-1]), int(self.steps[0]))
        self._workers: list = []
        context = _fork_context()
        workers = min(workers, len(self.steps) // 8) if context is not None else 1
        if workers > 1:
            assert context is not None
            for chunk in np.array_split(self.steps, workers):
                parent, child = context.Pipe(duplex=False)
                process = context.Process(
                    target=_chunk_worker, args=(child, result, chunk, self.palette_steps, self.options), daemon=True
                )
                process.start()
                child.close()
                self._workers.append((process, parent))

    def _frames_in_workers(self, progress: Callable[[int, int], None] | None) -> list[Image.Image]:
        chunks: dict[int, list[bytes]] = {}
        done, total = 0, len(self.steps)
        conns: dict[Connection, int] = {conn: k for k, (_, conn) in enumerate(self._workers)}
        try:
            while conns:
                for ready in wait(list(conns)):
                    conn = cast(Connection, ready)
                    try:
                        kind, payload = conn.recv()
                    except EOFError:
                        raise RuntimeError("a frame-rendering worker process died") from None
                    if kind == "frame":
                        done += 1
                        if progress is not None:
                            progress(done, total)
                    elif kind == "done":
                        chunks[conns.pop(conn)] = payload
                    else:
                        raise RuntimeError(f"rendering the animation failed in a worker: {payload}")
        finally:
            self._stop()
        return [Image.open(io.BytesIO(data)) for k in sorted(chunks) for data in chunks[k]]

    def _frames_here(self, progress: Callable[[int, int], None] | None) -> list[Image.Image]:
        renderer = FrameRenderer(self.result, self.palette_steps, **self.options)
        frames = []
        for k, step in enumerate(self.steps):
            frames.append(renderer.frame(int(step)))
            if progress is not None:
                progress(k + 1, len(self.steps))
        return frames

    def _stop(self) -> None:
        for process, conn in self._workers:
            conn.close()
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join()
        self._workers = []

    def finish(self, progress: Callable[[int, int], None] | None = None) -> Path:
        """Collect every frame and write the GIF; ``progress(done, total)`` after each frame."""
        frames = self._frames_in_workers(progress) if self._workers else self._frames_here(progress)
        frames[0].save(
            self.path,
            format="GIF",
            save_all=True,
            append_images=frames[1:],
            duration=int(1000 / self.fps),
            loop=0,
        )
        return self.path

    def cancel(self) -> None:
        """Stop the workers without writing anything."""
        for process, _ in self._workers:
            if process.is_alive():
                process.kill()
        self._stop()


def default_workers() -> int:
    """Processes for frame rendering: the CPUs this process may use, at most 4."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, 4))
