"""Pure geometric kernels: convex polygons, clipping, closest points, neighbours."""

from .neighbours import voronoi_neighbours
from .polygon import as_convex_polygon, points_in_polygon, polygon_area, polygon_halfplanes

__all__ = ["voronoi_neighbours", "as_convex_polygon", "points_in_polygon", "polygon_area", "polygon_halfplanes"]
