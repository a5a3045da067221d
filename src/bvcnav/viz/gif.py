"""Fast GIF frames: blit the moving artists over a cached background, quantize to one palette.

``PillowWriter.grab_frame`` re-renders the whole figure (axes, ticks, labels)
for every frame and lets Pillow build a new dithered palette per frame; for
100 robots that is ~0.3 s and ~80 KB per frame. :class:`BlitGifWriter` keeps
``PillowWriter``'s setup / finish (Pillow writes the file) but

* renders the static part of the figure once and, per frame, restores that
  background and draws only the animated artists (matplotlib blitting);
* maps every frame onto one fixed palette without dithering, which is fast and
  lets the GIF's LZW compression and frame differencing work well.
"""

from __future__ import annotations

import numpy as np
from matplotlib.animation import PillowWriter
from PIL import Image

__all__ = ["BlitGifWriter"]


class BlitGifWriter(PillowWriter):
    """A ``PillowWriter`` whose frames are blitted and share one palette.

    Parameters
    ----------
    artists : list of Artist
        The artists that change between frames (marked animated, so they are
        left out of the cached background).
    palette_from : list of (H, W, 3) uint8 arrays
        Sample frames whose colours define the 256-colour palette.
    fps : float
    """

    def __init__(self, artists, palette_from, fps: float = 12.0):
        super().__init__(fps=fps)
        self.artists = list(artists)
        mosaic = Image.fromarray(np.concatenate(palette_from, axis=0))
        self._palette = mosaic.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
        self._background = None

    def setup(self, fig, outfile, dpi=None):
        super().setup(fig, outfile, dpi=dpi)
        for artist in self.artists:
            artist.set_animated(True)
        canvas = fig.canvas
        canvas.draw()
        self._background = canvas.copy_from_bbox(fig.bbox)

    def grab_frame(self, **savefig_kwargs):
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for artist in self.artists:
            artist.axes.draw_artist(artist)
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        frame = Image.fromarray(np.ascontiguousarray(rgb))
        self._frames.append(frame.quantize(palette=self._palette, dither=Image.Dither.NONE))

    def finish(self):
        try:
            super().finish()
        finally:
            for artist in self.artists:
                artist.set_animated(False)
