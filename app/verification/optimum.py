"""An optimality reference that is not the planner: pyvisgraph's visibility graph on the same obstacles.

The planner's "exact" shortest length (``Planner.shortest_length``) is its own visibility graph; a
reference for it must come from other code. This module hands the planner's *buffered* obstacles
(``Planner.geom.obstacles``: the NFZs grown by the clearance, metres, local frame) to pyvisgraph
(Lee's rotational sweep, its own Dijkstra), a separately written shortest-path library, and returns
its lengths and paths. The operational bounds are not given to it (pyvisgraph takes obstacles only):
:meth:`ReferenceOptimum.path` reports whether its path stays in the planner's free space, so a
reference that left the bounds could not pass for a shorter optimum unnoticed.

Units: metres, local frame. pyvisgraph is pure Python: a build on the DC map's buffered NFZs (about
1,100 vertices) takes ~40 s on one core; queries then take about half a second.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import shapely
from shapely.geometry import LineString, MultiPolygon, Polygon


@dataclass(frozen=True)
class ReferencePath:
    """A reference shortest path: vertices (local metres), length (m), and whether it stays in ``free``."""

    points: tuple[tuple[float, float], ...]
    length_m: float
    inside_free: bool | None


class ReferenceOptimum:
    """pyvisgraph's shortest paths among ``obstacles`` (polygons in local metres; holes not supported)."""

    def __init__(
        self, obstacles: Polygon | MultiPolygon | Sequence[Polygon], free: object | None = None
    ) -> None:
        import pyvisgraph as vg

        if isinstance(obstacles, Polygon):
            polys = [obstacles]
        elif isinstance(obstacles, MultiPolygon):
            polys = list(obstacles.geoms)
        else:
            polys = list(obstacles)
        polys = [p for p in polys if not p.is_empty]
        if any(len(p.interiors) for p in polys):
            raise ValueError("obstacles with holes are not supported by the reference")
        self._vg = vg
        self.free = free
        self.graph = vg.VisGraph()
        rings = [[vg.Point(float(x), float(y)) for x, y in list(p.exterior.coords)[:-1]] for p in polys]
        self.graph.build(rings, workers=1, status=False)
        self._free_check = None if free is None else shapely.buffer(free, 1e-3)

    def path(self, origin_xy: Sequence[float], dest_xy: Sequence[float]) -> ReferencePath:
        vg = self._vg
        pts = self.graph.shortest_path(vg.Point(*map(float, origin_xy)), vg.Point(*map(float, dest_xy)))
        xy = tuple((p.x, p.y) for p in pts)
        length = sum(math.dist(a, b) for a, b in zip(xy, xy[1:], strict=False))
        inside = None if self._free_check is None else bool(self._free_check.contains(LineString(xy)))
        return ReferencePath(xy, float(length), inside)

    def length(self, origin_xy: Sequence[float], dest_xy: Sequence[float]) -> float:
        """The reference shortest length (m)."""
        return self.path(origin_xy, dest_xy).length_m
