"""Static free space and its reduced visibility graph (local metres).

Obstacles are the static NFZs buffered so that every edge of the buffer polygon keeps at least the
clearance (start at ``clearance / cos(pi / (4 * quad_segs))``, enlarged by the measured shortfall where
GEOS spaces arc vertices wider), then unioned. The bounds are shrunk the same way. Free space is the
shrunk bounds minus the obstacles, a (multi)polygon whose rings are the only edges a segment may not
cross.

Segment tests are one vectorised GEOS call against the prepared free-space boundary. Corners (reflex
vertices of free space, i.e. convex corners of obstacles) are pushed ``EPS_M`` into free space so that
segments between them never touch an edge. Shortest paths among obstacles bend only at such corners,
along segments tangent to the obstacles there, so the graph over mutually visible tangent corner pairs
gives exact shortest distances (all pairs precomputed once with Dijkstra).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient

EPS_M = 0.01  # corners pushed this far into free space


def _cross(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
    return ax * by - ay * bx


def _ring_segments(geom: BaseGeometry) -> np.ndarray:
    """All edges of all rings of a (multi)polygon as an array of 2-point linestrings."""
    out = []
    for part in shapely.get_parts(geom):
        for ring in [part.exterior, *part.interiors]:
            xy = np.asarray(ring.coords)
            out.append(np.stack([xy[:-1], xy[1:]], axis=1))
    return shapely.linestrings(np.concatenate(out)) if out else np.zeros(0, dtype=object)


def _safe_buffer(poly: Polygon, clearance: float, quad_segs: int, inward: bool) -> tuple[Polygon, float]:
    """Buffer ``poly`` out (or in) so that every edge of the result keeps at least ``clearance`` metres
    from the polygon's boundary. Start at clearance / cos(pi / (4 quad_segs)) and enlarge by the measured
    shortfall (GEOS spaces some arc vertices wider than pi / (2 quad_segs))."""
    if clearance <= 0:
        return poly, 0.0
    b = clearance / math.cos(math.pi / (4 * quad_segs))
    ref = poly.boundary
    g = poly
    for _ in range(4):
        g = poly.buffer(-b if inward else b, quad_segs=quad_segs)
        if g.is_empty:
            return g, b
        dmin = float(shapely.distance(ref, _ring_segments(g)).min())
        if dmin >= clearance + 1e-6:
            return g, b
        b = b * clearance / max(dmin, 1e-9) + 1e-4
    return g, b


@dataclass(frozen=True)
class Corner:
    """A corner of free space: ``xy`` pushed into free space, ``prev``/``next`` its ring neighbours."""

    xy: tuple[float, float]
    prev: tuple[float, float]
    next: tuple[float, float]


class StaticGeometry:
    """Free space for one clearance; segment visibility; exact shortest distances among static NFZs."""

    def __init__(self, bounds: Polygon, nfz_polygons: list[Polygon], clearance_m: float, quad_segs: int = 8):
        self.clearance_m = float(clearance_m)
        self.quad_segs = int(quad_segs)
        buffered = [_safe_buffer(p, self.clearance_m, self.quad_segs, inward=False) for p in nfz_polygons]
        inner, inner_b = _safe_buffer(bounds, self.clearance_m, self.quad_segs, inward=True)
        self.buffer_m = max([b for _, b in buffered] + [inner_b])
        self.obstacles = shapely.union_all([g for g, _ in buffered]) if buffered else Polygon()
        free = inner.difference(self.obstacles) if not self.obstacles.is_empty else inner
        parts = list(free.geoms) if isinstance(free, MultiPolygon) else ([free] if not free.is_empty else [])
        parts = [orient(p, 1.0) for p in parts if isinstance(p, Polygon) and p.area > 0]
        self.components: list[Polygon] = parts
        self.free = MultiPolygon(parts) if len(parts) != 1 else parts[0]
        shapely.prepare(self.free)
        self.boundary = self.free.boundary
        shapely.prepare(self.boundary)
        for p in parts:
            shapely.prepare(p)

        a_list, corners = [], []
        for poly in parts:
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords)[:-1]
                if len(xy) < 3:
                    continue
                nxt = np.roll(xy, -1, axis=0)
                prv = np.roll(xy, 1, axis=0)
                a_list.append(xy)
                # free space on the left of every ring (orient): a right turn is a reflex free-space vertex
                turn = _cross(
                    xy[:, 0] - prv[:, 0], xy[:, 1] - prv[:, 1], nxt[:, 0] - xy[:, 0], nxt[:, 1] - xy[:, 1]
                )
                for i in np.nonzero(turn < -1e-9)[0]:
                    u1 = prv[i] - xy[i]
                    u2 = nxt[i] - xy[i]
                    bis = u1 / np.linalg.norm(u1) + u2 / np.linalg.norm(u2)
                    n = np.linalg.norm(bis)
                    if n < 1e-12:
                        continue
                    pushed = xy[i] - bis / n * EPS_M
                    corners.append(Corner(tuple(pushed), tuple(prv[i]), tuple(nxt[i])))
        self.edge_count = sum(len(a) for a in a_list)
        self.corners = corners
        self.corner_xy = np.array([c.xy for c in corners], dtype=float).reshape(-1, 2)
        self.corner_prev = np.array([c.prev for c in corners], dtype=float).reshape(-1, 2)
        self.corner_next = np.array([c.next for c in corners], dtype=float).reshape(-1, 2)
        self._to_prev = self.corner_prev - self.corner_xy
        self._to_next = self.corner_next - self.corner_xy
        self._build_graph()

    # ------------------------------------------------------------------ point and segment tests
    def contains(self, xy: Sequence[float] | np.ndarray) -> bool:
        """True when the point (local metres) lies in free space."""
        return bool(self.free.contains(Point(float(xy[0]), float(xy[1]))))

    def component_of(self, xy: Sequence[float] | np.ndarray) -> int | None:
        """Index of the free-space component containing the point, or None."""
        pt = Point(float(xy[0]), float(xy[1]))
        for i, comp in enumerate(self.components):
            if comp.contains(pt):
                return i
        return None

    def segments_clear(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Boolean (m,): segment p[i]->q[i] crosses or touches no free-space edge.

        With p[i] in free space this means the whole segment lies in free space. One vectorised GEOS
        call against the prepared free-space boundary (measured 3-8x faster than a numpy edge test).
        """
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        if len(p) == 0 or self.boundary.is_empty:
            return np.ones(len(p), dtype=bool)
        lines = shapely.linestrings(np.stack([p, q], axis=1))
        return ~shapely.intersects(self.boundary, lines)

    def segment_clear(self, p: Sequence[float] | np.ndarray, q: Sequence[float] | np.ndarray) -> bool:
        return bool(self.segments_clear(np.asarray(p)[None], np.asarray(q)[None])[0])

    def tangent_mask(
        self, pts: np.ndarray, dx: np.ndarray | None = None, dy: np.ndarray | None = None
    ) -> np.ndarray:
        """(m, V) boolean: the line from pts[i] to corner v is tangent to the obstacle at v.

        ``dx``, ``dy`` (m, V): corner minus point, if already computed."""
        if dx is None or dy is None:
            pts = np.asarray(pts, dtype=float).reshape(-1, 2)
            dx = self.corner_xy[None, :, 0] - pts[:, None, 0]
            dy = self.corner_xy[None, :, 1] - pts[:, None, 1]
        s1 = dx * self._to_prev[:, 1] - dy * self._to_prev[:, 0]
        s2 = dx * self._to_next[:, 1] - dy * self._to_next[:, 0]
        return s1 * s2 >= 0

    # ------------------------------------------------------------------ visibility graph
    def _build_graph(self) -> None:
        v = len(self.corner_xy)
        self.dist = np.zeros((v, v))
        self.pred = np.full((v, v), -9999, dtype=np.int32)
        if v == 0:
            return
        tan = self.tangent_mask(self.corner_xy)
        iu, ju = np.nonzero(np.triu(tan & tan.T, k=1))
        ok = self.segments_clear(self.corner_xy[iu], self.corner_xy[ju])
        iu, ju = iu[ok], ju[ok]
        w = np.hypot(*(self.corner_xy[iu] - self.corner_xy[ju]).T)
        graph = csr_matrix(
            (np.concatenate([w, w]), (np.concatenate([iu, ju]), np.concatenate([ju, iu]))), shape=(v, v)
        )
        self.graph_edges = len(iu)
        self.dist, self.pred = shortest_path(graph, method="D", directed=False, return_predecessors=True)

    def visible_corners(self, xy: Sequence[float] | np.ndarray) -> np.ndarray:
        """Indices of corners visible from xy along a line tangent at the corner."""
        pt = np.asarray(xy, dtype=float).reshape(1, 2)
        cand = np.nonzero(self.tangent_mask(pt)[0])[0]
        if len(cand) == 0:
            return cand
        ok = self.segments_clear(np.repeat(pt, len(cand), axis=0), self.corner_xy[cand])
        return cand[ok]

    def goal_table(self, goal_xy: Sequence[float] | np.ndarray) -> GoalTable:
        """Exact obstacle-aware distances from every corner to the goal (metres), and the next hop."""
        g = np.asarray(goal_xy, dtype=float)
        v = len(self.corner_xy)
        dist_to_goal = np.full(v, np.inf)
        via = np.full(v, -1, dtype=np.int64)
        vis = self.visible_corners(g)
        if len(vis) and v:
            legs = np.hypot(*(self.corner_xy[vis] - g).T)
            total = self.dist[vis] + legs[:, None]  # (k, V): corner -> vis[k] -> goal
            best = np.argmin(total, axis=0)
            dist_to_goal = total[best, np.arange(v)]
            via = vis[best]
        return GoalTable(g, dist_to_goal, via)


@dataclass(frozen=True)
class GoalTable:
    """Per-goal table: ``dist[v]`` exact shortest distance (m) from corner v to the goal, ``via[v]`` the
    last corner before the goal on that path (-1: unreachable)."""

    goal: np.ndarray
    dist: np.ndarray
    via: np.ndarray
