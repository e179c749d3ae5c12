"""A* on arcs (paper section IV-A), local metres: a small loop with its pieces injected.

A node is a position with the heading of its incoming connection. Expanding a node generates
``branches`` successors on the arc of radius r and total angle alpha centred on its heading (the start
node: ``start_headings`` successors on the full circle). Two variants share the loop
(``PlannerParams.variant``):

* ``"improved"`` (default): plus one *aimed* successor towards the heuristic's first target (goal or
  corner), clipped to r and generated only if that direction is within the turn limit. It makes the search
  any-angle: with the exact heuristic it walks the shortest path corner to corner. Successors in the same
  cell of a spatial hash (cell = merge radius) count as one node and replace it only with a lower
  f = g + h (positions differ by up to a cell, so f is the fair comparison); a closed node replaced that way
  is re-opened. With a consistent heuristic (the visibility one) exact h values are computed lazily: a new
  successor gets the lower bound max(h(parent) - |step|, |successor - goal|); the exact value is computed
  when it is popped (and it is re-queued if its f grew). The aimed successor inherits the exact
  h(parent) - |step|.
* ``"paper"``: the paper's rules as written. Arc successors only, plus the goal itself once it lies within
  r and the turn limit. "Inserted nodes within some bounded distance of nodes already explored are counted
  as the same node. If this is the case, then the g(n) values are compared, and if the inserted node has a
  lower g(n) value, then the explored value is updated and re-expanded": a successor within the merge
  radius (Euclidean) of the nearest existing node replaces it, with its own position, parent and g, only if
  its g is lower, and is (re-)opened. h is evaluated once per node, eagerly.

Successors whose connection is invalid (crosses free-space edges, or conflicts in time) are put on the
closed side at once: no node is created for them and no heuristic is evaluated (the paper caches their
heuristic; not computing it at all is cheaper still).

Pieces (the loop in :func:`search` only pops, tests and merges): :class:`SearchProblem` (the typed query),
:class:`Arcs` and :func:`static_successors` (successor generation, memoised by :class:`SuccessorMemo`),
:func:`check_legs_in_time` and :func:`check_endpoints_in_time` (time checks), :class:`Expander` (all three
for one node), :func:`successor_h` (the heuristic, lazy or eager), :class:`Nodes` (the graph and the heap,
whose entries carry a counter) and :class:`CellMerge` / :class:`RadiusMerge` (the two merge rules).

Time awareness: a connection is checked over its ETA window (see deconflict). Before searching, the
origin must be free at departure and the destination free over at least one arrival window that a path
of length L in [shortest, max_detour_ratio * shortest] could have; the smallest such L (a proven lower
bound L_arr) enters the heuristic as max(h, L_arr - dist), which stays consistent. The search stops
with NoRoute once every open path is longer than max_detour_ratio * shortest, or at the deadline.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from app.domain.planning.params import PlannerParams
from app.domain.planning.route import NoRoute
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import StaticGeometry

_SUCC_MEMO_LIMIT = 50_000  # memoised static expansions per goal before the memo starts afresh
_EVAL_BATCH = 6  # lower-bound nodes whose exact heuristic is computed per vectorised call

Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Heuristic: (n, 2) local metres -> (h metres (n,), first target (n, 2)); inf where unreachable."""

Point = tuple[float, float]
_START_KEY = ("start",)
_GOAL_KEY = ("goal",)


@dataclass
class SearchResult:
    path: np.ndarray  # (n, 2) local metres
    expanded: int


@dataclass(frozen=True)
class SearchProblem:
    """One A* query. ``consistent``: the heuristic is consistent (the visibility one): weighted f, lazy
    exact h and memoised static expansions; ``shortest_m``: the exact static shortest length (metres);
    ``deadline``: a time.perf_counter() value; ``succ_memo``: static expansions shared by the searches to
    one goal (see :class:`SuccessorMemo`)."""

    geom: StaticGeometry
    evaluate: Evaluate
    start: Point
    goal: Point
    params: PlannerParams
    deadline: float
    consistent: bool = True
    timing: FlightTiming | None = None
    shortest_m: float | None = None
    max_expansions: int | None = None
    succ_memo: dict | None = field(default=None, compare=False)


def angle_diff(a: float, b: float) -> float:
    """a - b wrapped to [-pi, pi) (radians)."""
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------- time checks
def check_endpoints_in_time(
    start: Point, goal: Point, lmin: float, ratio: float, timing: FlightTiming, samples: int = 64
) -> float:
    """Fail fast (NoRoute) when the origin is occupied at departure, or the destination at every arrival
    window that a path no longer than ``ratio * lmin`` could have; else the lower bound L_arr (metres).

    A path of length L arrives within [dep + L / v_fast, dep + L / v_slow]. The windows for L on a grid
    are shrunk by half the grid's time step, so a blocked shrunk window proves every window in between
    blocked too: the rejection is sound."""
    owners: list[str] = []
    if timing.occupied_at_departure(start, owners=owners):
        raise NoRoute(
            f"the origin is occupied at the departure time (by {', '.join(sorted(set(owners)))})",
            departure_blocked=True,
        )
    lengths = np.linspace(lmin, ratio * lmin, samples)
    band = timing.band  # earliest/latest change by at most 1 / (v - u) seconds per metre
    half = 0.5 * (lengths[1] - lengths[0]) / (band.cruise_mps - band.uncertainty_mps) if samples > 1 else 0.0
    w0 = timing.departure + band.earliest(lengths) + half
    w1 = timing.departure + band.latest(lengths) - half
    w1 = np.maximum(w0, w1)
    there = np.repeat(np.array([goal], dtype=float), samples, axis=0)
    owners = []
    ok, _ = timing.checker.check(there, there, w0, w1, owners=owners)
    if not ok.any():
        raise NoRoute(
            "the destination is occupied at every feasible arrival time "
            f"(by {', '.join(sorted(set(owners))[:5])})"
        )
    first = int(np.argmax(ok))
    return float(lmin if first == 0 else lengths[first - 1] + 0.5 * (lengths[1] - lengths[0]))


def check_legs_in_time(
    timing: FlightTiming | None, src: Point, cand: np.ndarray, ok: np.ndarray, steps: np.ndarray, dist0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Time part of an expansion: the statically clear legs src -> cand flown from distance ``dist0``
    (metres) that are also clear in time, and their delta (0 where unchecked)."""
    ok = ok.copy()
    delta = np.zeros(len(cand))
    if timing is not None and ok.any():
        idx = np.nonzero(ok)[0]
        tv_ok, dl = timing.check_legs(
            np.repeat(np.array([src]), len(idx), axis=0), cand[idx], dist0, dist0 + steps[idx]
        )
        ok[idx] = tv_ok
        delta[idx] = dl
    return ok, delta


# ---------------------------------------------------------------------------------------------- successors
@dataclass(frozen=True)
class Arcs:
    """The successor pattern: radius r (metres), the arc offsets and the start node's full circle
    (radians), and the largest turn (radians, with a 1e-9 tolerance)."""

    r: float
    arc: np.ndarray
    circle: np.ndarray
    max_turn: float

    @classmethod
    def of(cls, p: PlannerParams) -> Arcs:
        arc = np.linspace(-p.max_turn_rad, p.max_turn_rad, p.branches) if p.branches > 1 else np.zeros(1)
        circle = np.linspace(0.0, 2.0 * math.pi, p.start_headings, endpoint=False)
        return cls(p.step_m, arc, circle, p.max_turn_rad + 1e-9)

    def points(self, px: float, py: float, ph: float) -> np.ndarray:
        """Arc successors of (px, py) with incoming heading ph (NaN: the start, full circle)."""
        angles = self.circle if math.isnan(ph) else ph + self.arc
        return np.column_stack([px + self.r * np.cos(angles), py + self.r * np.sin(angles)])

    def toward(self, px: float, py: float, ph: float, tx: float, ty: float, dt: float) -> Point | None:
        """The successor aimed at (tx, ty) at distance dt, clipped to r; None beyond the turn limit."""
        if dt <= 1e-9:
            return None
        ang = math.atan2(ty - py, tx - px)
        if not (math.isnan(ph) or abs(angle_diff(ang, ph)) <= self.max_turn):
            return None
        return (tx, ty) if dt <= self.r else (px + self.r * (tx - px) / dt, py + self.r * (ty - py) / dt)


StaticExpansion = tuple[np.ndarray, np.ndarray, np.ndarray, int]
"""(candidates (n, 2), statically clear (n,), step lengths (n,), index of the aimed/goal one or -1)."""


def static_successors(
    geom: StaticGeometry, arcs: Arcs, px: float, py: float, ph: float, extra: Point | None
) -> StaticExpansion:
    """The arc successors plus ``extra`` (aimed or goal successor, last), with their static checks."""
    cand = arcs.points(px, py, ph)
    extra_idx = -1
    if extra is not None:
        cand = np.vstack([cand, extra])
        extra_idx = len(cand) - 1
    ok = geom.segments_clear(np.repeat(np.array([[px, py]]), len(cand), axis=0), cand)
    steps = np.hypot(cand[:, 0] - px, cand[:, 1] - py)
    return cand, ok, steps, extra_idx


class SuccessorMemo:
    """Memoised static expansions, keyed by node position, heading and target; starts afresh beyond
    ``_SUCC_MEMO_LIMIT`` entries. ``store`` None: no memo."""

    def __init__(self, store: dict | None) -> None:
        self.store = store

    def get(self, key: tuple) -> StaticExpansion | None:
        return None if self.store is None else self.store.get(key)

    def put(self, key: tuple, static: StaticExpansion) -> StaticExpansion:
        store = self.store
        if store is not None:
            if len(store) > _SUCC_MEMO_LIMIT:
                store.clear()
            store[key] = static
        return static


# ---------------------------------------------------------------------------------------------- nodes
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
            key: object = _GOAL_KEY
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


# ---------------------------------------------------------------------------------------------- the loop
def _refine(n: Nodes, nid: int, evaluate: Evaluate) -> None:
    """Exact h for a lower-bound node and, off the exact chain, in the same vectorised call for the next
    few lower-bound nodes at the top of the heap; re-queue them (unreachable ones are closed)."""
    heap = n.heap
    batch = [nid]
    limit = _EVAL_BATCH if not n.exact[nid] else 1  # batch only off the exact chain
    while heap and len(batch) < limit and heap[0][1]:
        nxt = heapq.heappop(heap)[4]
        if n.alive[nxt] and not n.closed[nxt] and not n.exact[nxt]:
            batch.append(nxt)
    hv, tv = evaluate(np.array([[n.x[b], n.y[b]] for b in batch]))
    for k, b in enumerate(batch):
        hval = float(hv[k])
        if not math.isfinite(hval):
            n.closed[b] = True
            continue
        n.exact[b] = True
        n.target[b] = (float(tv[k, 0]), float(tv[k, 1]))
        n.h[b] = max(hval, n.h[b]) if k else hval
        n.push(b)


class Expansion(NamedTuple):
    """The successors of one node: candidate positions (m, 2) and step lengths (m,) in metres, the
    probabilistic terms delta (m,) in [0, 1] of their connections (see deconflict), the indices ``valid``
    of the candidates whose connection is clear in space and time, and the index of the aimed (or goal)
    candidate or -1; ``reached``: that successor lands on its target ``target``."""

    points: np.ndarray
    steps: np.ndarray
    delta: np.ndarray
    valid: np.ndarray
    aimed: int
    target: Point
    reached: bool


class Expander:
    """Successor generation: the static pattern (memoised), then the time checks and the cost.

    ``improved``: the arcs plus the successor aimed at the node's heuristic target; ``paper``: the arcs
    plus the goal itself once it is within r (and the turn limit)."""

    def __init__(self, problem: SearchProblem, arcs: Arcs, goal: Point) -> None:
        self.geom, self.timing, self.arcs, self.goal = problem.geom, problem.timing, arcs, goal
        self.paper = problem.params.variant == "paper"
        self.memo = SuccessorMemo(problem.succ_memo)

    def __call__(
        self, px: float, py: float, ph: float, target: Point | None, dist0: float
    ) -> Expansion | None:
        arcs = self.arcs
        hkey = None if math.isnan(ph) else ph
        if self.paper:
            tx, ty = self.goal
            mkey: tuple = (px, py, hkey)
        else:
            tx, ty = target  # type: ignore[misc]
            mkey = (px, py, hkey, tx, ty)
        dt = math.hypot(tx - px, ty - py)
        static = self.memo.get(mkey)
        if static is None:
            extra = None if self.paper and dt > arcs.r else arcs.toward(px, py, ph, tx, ty, dt)
            static = self.memo.put(mkey, static_successors(self.geom, arcs, px, py, ph, extra))
        cand, static_ok, steps, aimed = static
        ok, delta = check_legs_in_time(self.timing, (px, py), cand, static_ok, steps, dist0)
        if not ok.any():
            return None
        return Expansion(cand, steps, delta, np.nonzero(ok)[0], aimed, (tx, ty), dt <= arcs.r)


def successor_h(
    n: Nodes, nid: int, e: Expansion, goal: Point, evaluate: Evaluate, lazy: bool
) -> tuple[np.ndarray, list[Point | None], list[bool]]:
    """Heuristic values of an expansion's successors, their first targets and whether h is exact.

    ``lazy``: lower bounds max(h(parent) - step, |successor - goal|), the aimed successor the exact
    h(parent) - step (target: the parent's, or None once reached); else one vectorised evaluation."""
    idx = e.valid
    if not lazy:
        hs, tv = evaluate(e.points[idx])
        return hs, [(float(a), float(b)) for a, b in tv], [True] * len(idx)
    hp = n.h[nid]
    hs = np.maximum(hp - e.steps[idx], np.hypot(e.points[idx, 0] - goal[0], e.points[idx, 1] - goal[1]))
    tgs: list[Point | None] = [None] * len(idx)
    exs = [False] * len(idx)
    if e.aimed >= 0 and idx[-1] == e.aimed:  # the aimed candidate is the last one
        hs[-1] = max(hp - e.steps[e.aimed], 0.0)
        tgs[-1] = None if e.reached else e.target
        exs[-1] = True
    return hs, tgs, exs


def search(problem: SearchProblem) -> SearchResult:
    """Run the A* (variant ``problem.params.variant``). Raises NoRoute when the open list empties, every
    open path exceeds the detour limit, the expansion cap is reached, or the deadline passes."""
    p = problem.params
    evaluate = problem.evaluate
    paper = p.variant == "paper"
    lazy = problem.consistent and not paper
    beta = p.beta
    start = (float(problem.start[0]), float(problem.start[1]))
    goal = gx, gy = float(problem.goal[0]), float(problem.goal[1])
    expand = Expander(problem, Arcs.of(p), goal)

    h0, t0 = evaluate(np.array([start], dtype=float))
    if not math.isfinite(h0[0]):
        raise NoRoute("the destination cannot be reached from the origin through free space")
    lmin = float(h0[0]) if problem.shortest_m is None else float(problem.shortest_m)
    f_limit = p.max_detour_ratio * lmin + 1e-6
    timing = problem.timing
    l_arr = 0.0 if timing is None else check_endpoints_in_time(start, goal, lmin, p.max_detour_ratio, timing)

    n = Nodes(p.weight if problem.consistent else 1.0, l_arr)
    merge: CellMerge | RadiusMerge = (
        RadiusMerge(n, p.merge_radius_m) if paper else CellMerge(n, p.merge_radius_m)
    )
    sid = n.add(start[0], start[1], math.nan, 0.0, 0.0, -1, float(h0[0]), True, tuple(t0[0]))
    if isinstance(merge, RadiusMerge):  # the paper's merge
        merge.seed(sid)
    else:
        merge.cells[_START_KEY] = sid
    max_expansions = (1 << 62) if problem.max_expansions is None else problem.max_expansions
    heap = n.heap
    expanded = pops = 0
    while heap:
        pops += 1
        if expanded >= max_expansions:
            raise NoRoute(f"no route found within {max_expansions} expansions", expanded=expanded)
        if pops % 16 == 0 and time.perf_counter() > problem.deadline:
            raise NoRoute(f"no route found within the time budget ({expanded} expansions)", expanded=expanded)
        nid = heapq.heappop(heap)[4]
        if not n.alive[nid] or n.closed[nid]:
            continue
        if n.g[nid] + n.h[nid] > f_limit:
            raise NoRoute(
                f"no conflict-free route shorter than {p.max_detour_ratio:g} x the shortest "
                f"({f_limit / 1000:.1f} km) at this departure ({expanded} expansions)",
                expanded=expanded,
            )
        if lazy and (not n.exact[nid] or n.target[nid] is None):
            _refine(n, nid, evaluate)
            continue
        px, py = n.x[nid], n.y[nid]
        if px == gx and py == gy:
            return SearchResult(n.path(nid), expanded)
        n.closed[nid] = True
        expanded += 1
        e = expand(px, py, n.head[nid], n.target[nid], n.dist[nid])
        if e is None:
            continue
        hs, tgs, exs = successor_h(n, nid, e, goal, evaluate, lazy)
        on_goal = e.reached and e.target == goal
        g0, d0 = n.g[nid], n.dist[nid]
        pts, steps, delta, aimed = e.points, e.steps, e.delta, e.aimed
        for k, j in enumerate(e.valid):
            hv = float(hs[k])
            if not math.isfinite(hv):
                continue
            on_target = j == aimed and e.reached
            is_goal = on_target and on_goal
            tg: Point | None
            if is_goal:
                x, y, hv, tg = gx, gy, 0.0, goal
            else:
                x, y, tg = float(pts[j, 0]), float(pts[j, 1]), tgs[k]
            gc = g0 + float(steps[j]) + beta * float(delta[j])  # the cost: length + beta * delta
            dc = d0 + float(steps[j])
            slot = merge.slot(x, y, is_goal, on_target, gc, dc, hv, exs[k])
            if slot is not REFUSED:
                merge.keep(slot, n.add(x, y, math.atan2(y - py, x - px), gc, dc, nid, hv, exs[k], tg), x, y)
    raise NoRoute(
        f"no conflict-free route: the search exhausted the reachable airspace ({expanded} expansions)",
        expanded=expanded,
    )
