"""Pure geometric kernels: convex polygons, clipping, closest points, neighbours.

``voronoi_neighbours`` (numba, Triangle / Qhull) is imported on first use, so
that polygon checks alone stay light to import.
"""

from __future__ import annotations

from typing import Any

from .polygon import as_convex_polygon, points_in_polygon, polygon_area, polygon_halfplanes

__all__ = ["voronoi_neighbours", "as_convex_polygon", "points_in_polygon", "polygon_area", "polygon_halfplanes"]


def __getattr__(name: str) -> Any:
    if name == "voronoi_neighbours":
        from .neighbours import voronoi_neighbours

        return voronoi_neighbours
    raise AttributeError(f"module 'bvcnav.geometry' has no attribute {name!r}")
