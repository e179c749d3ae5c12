"""Distance-to-goal heuristics (metres) for the A*.

* :class:`VisibilityHeuristic`: the exact obstacle-aware distance to the goal among the buffered static
  NFZs. h(n) = |n - goal| when the goal is visible, else min over tangent visible corners v of
  |n - v| + D[v], D from the per-goal table. Candidates are tried in ascending order of that lower bound,
  so usually the first visibility test decides. Admissible and consistent.
* :class:`ExtremeVertexHeuristic`: the paper's equation 3: if an NFZ blocks the line n -> goal, the
  distance via that NFZ's extreme vertex (smallest absolute angle from the line), times omega.

Both return, besides h, the *first target*: the point the heuristic's path heads to first (the goal or a
corner), which the A* uses for its extra, any-angle successor.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from app.domain.planning.visibility import EPS_M, GoalTable, StaticGeometry

MEMO_LIMIT = 100_000  # memoised heuristic values per goal before the memo starts afresh


class VisibilityHeuristic:
    """Exact shortest distance to one goal among the static obstacles."""

    def __init__(
        self, geom: StaticGeometry, table: GoalTable, batch: int = 4, memo: dict | None = None
    ) -> None:
        self.geom = geom
        self.table = table
        self.goal = table.goal
        self.batch = batch
        self._targets = np.vstack([self.goal[None], geom.corner_xy])  # column 0: the goal
        self.memo = memo  # (x, y) -> (h, target x, target y), shared by the searches to this goal

    def evaluate(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h, first_target) for (m, 2) points in free space; h = inf where the goal is unreachable."""
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        memo = self.memo
        if memo is None:
            return self._evaluate(pts)
        keys = list(map(tuple, pts.tolist()))
        got = [memo.get(k) for k in keys]
        miss = [i for i, v in enumerate(got) if v is None]
        if miss:
            if len(memo) > MEMO_LIMIT:
                memo.clear()
            hm, tm = self._evaluate(pts[miss])
            for j, i in enumerate(miss):
                got[i] = memo[keys[i]] = (float(hm[j]), float(tm[j, 0]), float(tm[j, 1]))
        arr = np.array(got, dtype=float).reshape(-1, 3)
        return arr[:, 0], arr[:, 1:]

    def _evaluate(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = len(pts)
        geom = self.geom
        lb = np.empty((m, len(self._targets)))
        lb[:, 0] = np.hypot(*(pts - self.goal).T)
        if len(geom.corner_xy):
            dx = geom.corner_xy[None, :, 0] - pts[:, None, 0]
            dy = geom.corner_xy[None, :, 1] - pts[:, None, 1]
            d = np.hypot(dx, dy)
            # a corner is no target for a point on it (d == 0): its own distance comes via the next corners
            ok = geom.tangent_mask(pts, dx, dy) & (d > 1e-6)
            lb[:, 1:] = np.where(ok, d + self.table.dist[None], np.inf)
        order = np.argsort(lb, axis=1)
        h = np.full(m, np.inf)
        target = np.repeat(self.goal[None], m, axis=0)
        pending = np.arange(m)
        start = 0
        ncols = lb.shape[1]
        while len(pending) and start < ncols:
            k = min(self.batch if start == 0 else 4 * self.batch, ncols - start)
            cols = order[pending, start : start + k]  # (p, k)
            vals = lb[pending[:, None], cols]
            finite = np.isfinite(vals)
            rows = np.repeat(pending, k).reshape(-1, k)
            sel = finite.ravel()
            vis = np.zeros(vals.shape, dtype=bool)
            if sel.any():
                vis.ravel()[sel] = geom.segments_clear(
                    pts[rows.ravel()[sel]], self._targets[cols.ravel()[sel]]
                )
            found = vis.any(axis=1)
            first = np.argmax(vis, axis=1)
            done_rows = pending[found]
            h[done_rows] = vals[found, first[found]]
            target[done_rows] = self._targets[cols[found, first[found]]]
            # rows whose remaining candidates are all infinite are unreachable
            still = ~found & finite[:, -1]
            pending = pending[still]
            start += k
        return h, target


class ExtremeVertexHeuristic:
    """The paper's extreme-vertex heuristic (equation 3) over the buffered NFZs, weighted by omega."""

    def __init__(self, geom: StaticGeometry, goal_xy: Sequence[float] | np.ndarray, omega: float) -> None:
        self.goal = np.asarray(goal_xy, dtype=float)
        self.omega = float(omega)
        obs = geom.obstacles
        polys = (
            list(obs.geoms)
            if isinstance(obs, MultiPolygon)
            else ([obs] if isinstance(obs, Polygon) and not obs.is_empty else [])
        )
        self.vertices: list[np.ndarray] = []
        a_list, b_list, ids = [], [], []
        for i, poly in enumerate(polys):
            xy = np.asarray(poly.exterior.coords)[:-1]
            centre = np.asarray(poly.centroid.coords[0])
            out = xy - centre
            out = out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
            self.vertices.append(xy + out * EPS_M)
            a_list.append(xy)
            b_list.append(np.roll(xy, -1, axis=0))
            ids.append(np.full(len(xy), i))
        self.edge_a = np.concatenate(a_list) if a_list else np.zeros((0, 2))
        self.edge_b = np.concatenate(b_list) if b_list else np.zeros((0, 2))
        self.edge_id = np.concatenate(ids) if ids else np.zeros(0, dtype=int)

    def _blocking(self, p: np.ndarray) -> int | None:
        """Index of the first obstacle crossed by the line p -> goal, or None."""
        if len(self.edge_a) == 0:
            return None
        g = self.goal
        a, b = self.edge_a, self.edge_b
        dx, dy = g - p
        ex, ey = (b - a).T
        d1 = dx * (a[:, 1] - p[1]) - dy * (a[:, 0] - p[0])
        d2 = dx * (b[:, 1] - p[1]) - dy * (b[:, 0] - p[0])
        d3 = ex * (p[1] - a[:, 1]) - ey * (p[0] - a[:, 0])
        d4 = ex * (g[1] - a[:, 1]) - ey * (g[0] - a[:, 0])
        hit = (d1 * d2 < 0) & (d3 * d4 < 0)
        if not hit.any():
            return None
        t = d3[hit] / (d3[hit] - d4[hit])
        return int(self.edge_id[hit][np.argmin(t)])

    def evaluate(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        h = np.empty(len(pts))
        target = np.empty_like(pts)
        for i, p in enumerate(pts):
            j = self._blocking(p)
            if j is None:
                h[i] = self.omega * float(np.hypot(*(self.goal - p)))
                target[i] = self.goal
                continue
            verts = self.vertices[j]
            base = np.arctan2(*(self.goal - p)[::-1])
            ang = np.arctan2(verts[:, 1] - p[1], verts[:, 0] - p[0]) - base
            ang = (ang + np.pi) % (2 * np.pi) - np.pi
            lo, hi = int(np.argmin(ang)), int(np.argmax(ang))
            v = verts[lo] if abs(ang[lo]) < abs(ang[hi]) else verts[hi]
            h[i] = self.omega * float(np.hypot(*(v - p)) + np.hypot(*(self.goal - v)))
            target[i] = v
        return h, target
