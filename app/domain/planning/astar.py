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
:func:`check_endpoints_in_time` and :func:`successor_h` (the heuristic, lazy or eager) here;
in :mod:`~app.domain.planning.astar_successors` :class:`Arcs` and :func:`static_successors` (successor
generation, memoised by :class:`SuccessorMemo`), :func:`check_legs_in_time` (time checks) and
:class:`Expander` (all three for one node); in :mod:`~app.domain.planning.astar_graph` :class:`Nodes`
(the graph and the heap, whose entries carry a counter) and :class:`CellMerge` / :class:`RadiusMerge`
(the two merge rules).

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

import numpy as np

from app.domain.planning.astar_graph import REFUSED, START_KEY, CellMerge, Nodes, Point, RadiusMerge
from app.domain.planning.astar_successors import Arcs, Expander, Expansion
from app.domain.planning.params import PlannerParams
from app.domain.planning.route import NoRoute
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import StaticGeometry

__all__ = ["SearchProblem", "SearchResult", "check_endpoints_in_time", "search"]

_EVAL_BATCH = 6  # lower-bound nodes whose exact heuristic is computed per vectorised call

Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Heuristic: (n, 2) local metres -> (h metres (n,), first target (n, 2)); inf where unreachable."""


@dataclass
class SearchResult:
    path: np.ndarray  # (n, 2) local metres
    expanded: int


@dataclass(frozen=True)
class SearchProblem:
    """One A* query. ``consistent``: the heuristic is consistent (the visibility one): weighted f, lazy
    exact h and memoised static expansions; ``shortest_m``: the exact static shortest length (metres);
    ``deadline``: a time.thread_time() value (CPU seconds of the planning thread); ``succ_memo``:
    static expansions shared by the searches to one goal (see :class:`SuccessorMemo`)."""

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
    expand = Expander(problem.geom, problem.timing, Arcs.of(p), goal, paper, problem.succ_memo)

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
        merge.cells[START_KEY] = sid
    max_expansions = (1 << 62) if problem.max_expansions is None else problem.max_expansions
    heap = n.heap
    expanded = pops = 0
    while heap:
        pops += 1
        if expanded >= max_expansions:
            raise NoRoute(f"no route found within {max_expansions} expansions", expanded=expanded)
        if pops % 16 == 0 and time.thread_time() > problem.deadline:
            raise NoRoute(f"no route found within the time budget ({expanded} expansions)", expanded=expanded)
        nid = heapq.heappop(heap)[4]
        if not n.alive[nid] or n.closed[nid]:
            continue
        if n.g[nid] + n.h[nid] > f_limit:
            if n.w > 1.0:  # weighted order: other open paths may still be within the limit
                n.closed[nid] = True
                continue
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
