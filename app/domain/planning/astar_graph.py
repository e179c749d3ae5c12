"""The A*'s graph (paper section IV-A), local metres: node columns with the open heap, and the two
node merge rules (see :mod:`app.domain.planning.astar`)."""

from __future__ import annotations

import heapq
import math

import numpy as np

Point = tuple[float, float]
GOAL_KEY = ("goal",)
START_KEY = ("start",)


class Nodes:
    """The search graph as columns (metres), and the open heap. A heap entry is
    (rounded f, lower-bound h?, -dist, counter, node id): the counter breaks ties in insertion order."""

    def __init__(self, w: float, l_arr: float) -> None:
        self.w, self.l_arr = w, l_arr
        self.x: list[float] = []
        self.y: list[float] = []
        self.head: list[float] = []  # incoming heading, radians (NaN at the start)
        self.g: list[float] = []  # path cost (length + beta * delta), metres
        self.dist: list[float] = []  # geometric length from the start, metres
        self.parent: list[int] = []
        self.h: list[float] = []
        self.exact: list[bool] = []
        self.target: list[Point | None] = []
        self.alive: list[bool] = []
        self.closed: list[bool] = []
        self.heap: list[tuple[float, bool, float, int, int]] = []
        self.counter = 0

    def add(
        self,
        x: float,
        y: float,
        hd: float,
        gc: float,
        dc: float,
        par: int,
        hv: float,
        ex: bool,
        tg: Point | None,
    ) -> int:
        """Append a node (position, heading, cost, length, parent, h, h exact?, first target) and push it."""
        nid = len(self.x)
        self.x.append(x)
        self.y.append(y)
        self.head.append(hd)
        self.g.append(gc)
        self.dist.append(dc)
        self.parent.append(par)
        self.h.append(hv)
        self.exact.append(ex)
        self.target.append(tg)
        self.alive.append(True)
        self.closed.append(False)
        self.counter += 1  # push(nid), inlined: this is the hot path
        f = round(gc + self.w * max(hv, self.l_arr - dc), 4)
        heapq.heappush(self.heap, (f, not ex, -dc, self.counter, nid))
        return nid

    def push(self, nid: int) -> None:
        self.counter += 1
        d = self.dist[nid]
        f = round(self.g[nid] + self.w * max(self.h[nid], self.l_arr - d), 4)
        heapq.heappush(self.heap, (f, not self.exact[nid], -d, self.counter, nid))

    def path(self, nid: int) -> np.ndarray:
        out = []
        while nid >= 0:
            out.append((self.x[nid], self.y[nid]))
            nid = self.parent[nid]
        return np.array(out[::-1])


REFUSED = object()  # a merge's answer when a successor is no better than the node it would replace


class Merge:
    """Where a successor goes (the node merge rules below): ``slot`` is the place it takes, killing the
    node there if the newcomer is better, or :data:`REFUSED`; ``keep`` records the node added there."""

    def slot(
        self, x: float, y: float, is_goal: bool, is_corner: bool, gc: float, dc: float, hv: float, ex: bool
    ) -> object:
        """The slot of a successor at (x, y) with path cost ``gc``, length ``dc``, h ``hv`` (exact?)."""
        raise NotImplementedError

    def keep(self, slot: object, nid: int, x: float, y: float) -> None:
        """Node ``nid`` at (x, y) now holds ``slot``."""
        raise NotImplementedError


class CellMerge(Merge):
    """The improved merge rule: one node per spatial-hash cell (cell = merge radius, metres); corners and
    the goal merge only with themselves. A newcomer replaces the cell's node if its f is lower (or equal
    with an exact h against a lower bound); the old node dies, so a closed one is in effect re-opened."""

    def __init__(self, nodes: Nodes, cell: float) -> None:
        self.nodes, self.cell = nodes, cell
        self.cells: dict[object, int] = {}

    def slot(
        self, x: float, y: float, is_goal: bool, is_corner: bool, gc: float, dc: float, hv: float, ex: bool
    ) -> object:
        if is_goal:
            key: object = GOAL_KEY
        elif is_corner:
            key = ("corner", x, y)  # corners are discrete points: merge only with themselves
        else:
            key = (math.floor(x / self.cell), math.floor(y / self.cell))
        n = self.nodes
        old = self.cells.get(key)
        if old is not None:
            fnew = gc + max(hv, n.l_arr - dc)
            fold = n.g[old] + max(n.h[old], n.l_arr - n.dist[old])
            if not (fnew < fold - 1e-6 or (ex and not n.exact[old] and fnew <= fold + 1e-6)):
                return REFUSED
            n.alive[old] = False
        return key

    def keep(self, slot: object, nid: int, x: float, y: float) -> None:
        self.cells[slot] = nid


class RadiusMerge(Merge):
    """The paper's merge rule: a newcomer within ``radius`` metres (Euclidean) of the nearest existing node
    is that node; it replaces it (position, parent, g) only with a lower g, and is (re-)opened. The goal
    merges only with itself (``is_corner`` does not occur: the paper has no aimed successor)."""

    def __init__(self, nodes: Nodes, radius: float) -> None:
        self.nodes, self.radius = nodes, radius
        self.grid: dict[tuple[int, int], list[int]] = {}
        self.goal: int | None = None

    def _cell(self, x: float, y: float) -> tuple[int, int]:
        return math.floor(x / self.radius), math.floor(y / self.radius)

    def _nearest(self, x: float, y: float) -> int | None:
        n, r = self.nodes, self.radius
        cx, cy = self._cell(x, y)
        best, best_d = None, r
        for i in (cx - 1, cx, cx + 1):
            for j in (cy - 1, cy, cy + 1):
                for nid in self.grid.get((i, j), ()):
                    d = math.hypot(n.x[nid] - x, n.y[nid] - y)
                    if d <= best_d:
                        best, best_d = nid, d
        return best

    def slot(
        self, x: float, y: float, is_goal: bool, is_corner: bool, gc: float, dc: float, hv: float, ex: bool
    ) -> object:
        n = self.nodes
        old = self.goal if is_goal else self._nearest(x, y)
        if old is not None:
            if not gc < n.g[old] - 1e-6:
                return REFUSED
            n.alive[old] = False
            if not is_goal:
                self.grid[self._cell(n.x[old], n.y[old])].remove(old)
        return is_goal

    def keep(self, slot: object, nid: int, x: float, y: float) -> None:
        if slot:  # the goal
            self.goal = nid
        else:
            self.grid.setdefault(self._cell(x, y), []).append(nid)

    def seed(self, nid: int) -> None:
        """Register the start node."""
        n = self.nodes
        self.grid.setdefault(self._cell(n.x[nid], n.y[nid]), []).append(nid)
