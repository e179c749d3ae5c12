"""Footprints as flat edge arrays, for the compiled leg screen (:mod:`app.domain.planning.leg_screen`).

Frames and units: local metres. A footprint (Polygon or MultiPolygon, holes allowed) becomes the edges
of all its rings, ``(x0, y0, x1, y1)`` rows, consecutive in one array: footprint ``k`` owns the rows
``start[k] : start[k] + count[k]``. The even-odd rule over those edges tells inside from outside (holes
and the parts of a MultiPolygon included), and the distance to the footprint's boundary is the least
distance to one of them.
"""

from __future__ import annotations

import numpy as np
import shapely


def ring_edges(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start (k,) int64, count (k,) int64, edges (E, 4) float) of the footprints ``geoms`` (k,)."""
    geoms = np.asarray(geoms, dtype=object).reshape(-1)
    k = len(geoms)
    if k == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 4))
    parts, part_of = shapely.get_parts(geoms, return_index=True)
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    same = coord_ring[1:] == coord_ring[:-1]  # consecutive vertices of one ring
    edges = np.concatenate([coords[:-1][same], coords[1:][same]], axis=1)
    owner = part_of[ring_part[coord_ring[:-1][same]]]
    count = np.bincount(owner, minlength=k).astype(np.int64)
    start = (np.cumsum(count) - count).astype(np.int64)
    return start, count, np.ascontiguousarray(edges, dtype=float)


class EdgeStore:
    """Edge arrays of rows that come and go (the space-time grid's): one growing buffer, rows own
    ranges of it, freed ranges are reclaimed by compaction when they are most of it. Not thread-safe."""

    def __init__(self, capacity_rows: int = 1024) -> None:
        self.start = np.zeros(capacity_rows, dtype=np.int64)
        self.count = np.zeros(capacity_rows, dtype=np.int64)
        self.edges = np.zeros((4096, 4))
        self._used = 0  # buffer rows written
        self._dead = 0  # of them, belonging to deleted rows

    def grow_rows(self, capacity_rows: int) -> None:
        """Room for row indices below ``capacity_rows``."""
        extra = capacity_rows - len(self.start)
        if extra > 0:
            self.start = np.concatenate([self.start, np.zeros(extra, dtype=np.int64)])
            self.count = np.concatenate([self.count, np.zeros(extra, dtype=np.int64)])

    def put(self, rows: np.ndarray, geoms: np.ndarray) -> None:
        """Store the edges of ``geoms`` for ``rows`` (row indices already inside the capacity)."""
        start, count, edges = ring_edges(geoms)
        need = self._used + len(edges)
        if need > len(self.edges):
            extra = max(need, 2 * len(self.edges)) - len(self.edges)
            self.edges = np.concatenate([self.edges, np.zeros((extra, 4))])
        self.edges[self._used : need] = edges
        self.start[rows] = start + self._used
        self.count[rows] = count
        self._used = need

    def drop(self, rows: list[int]) -> None:
        """Forget ``rows`` (their count becomes 0: every footprint in use has edges)."""
        idx = np.asarray(rows, dtype=np.int64)
        self._dead += int(self.count[idx].sum())
        self.count[idx] = 0
        if self._dead > 65536 and 2 * self._dead > self._used:
            self._compact(np.nonzero(self.count)[0])

    def _compact(self, live_rows: np.ndarray) -> None:
        count = self.count[live_rows]
        total = int(count.sum())
        first = np.cumsum(count) - count
        src = np.repeat(self.start[live_rows] - first, count) + np.arange(total)
        self.edges = np.concatenate([self.edges[src], np.zeros((max(4096, total), 4))])
        self.start[live_rows] = first
        self._used, self._dead = total, 0
