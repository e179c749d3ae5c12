"""The paper's A* on arcs (section IV-A), local metres.

A node is a position with the heading of its incoming connection. Expanding a node generates
``branches`` successors on the arc of radius r and total angle alpha centred on its heading (the start
node: ``start_headings`` successors on the full circle), plus one *aimed* successor towards the
heuristic's first target (goal or corner), clipped to r and generated only if that direction is within
the turn limit. The aimed successor makes the search any-angle: with the exact heuristic it walks the
shortest path corner to corner.

Successors whose connection is invalid (crosses free-space edges, or conflicts in time) are put on the
closed side at once: no node is created for them and no heuristic is evaluated (the paper caches their
heuristic; not computing it at all is cheaper still). Successors within the merge radius of an existing
node (same cell of a spatial hash with cell = merge radius) count as that node and replace it only with
a lower f = g + h (positions differ by up to a cell, so f, not g, is the fair comparison); a closed node
replaced that way is re-opened.

With a consistent heuristic (the visibility one) exact h values are computed lazily: a new successor gets
the lower bound max(h(parent) - |step|, |successor - goal|); the exact value is computed when it is popped
(and it is re-queued if its f grew). The aimed successor inherits the exact h(parent) - |step|.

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
from dataclasses import dataclass

import numpy as np

from app.domain.planning.params import PlannerParams
from app.domain.planning.route import NoRoute
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import StaticGeometry

_SUCC_MEMO_LIMIT = 50_000  # memoised static expansions per goal before the memo starts afresh
_EVAL_BATCH = 6  # lower-bound nodes whose exact heuristic is computed per vectorised call

Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class SearchResult:
    path: np.ndarray  # (n, 2) local metres
    expanded: int


def _angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


def _check_endpoints_in_time(
    start, goal, lmin: float, ratio: float, timing: FlightTiming, samples: int = 64
) -> None:
    """Fail fast (NoRoute) when the origin is occupied at departure, or the destination at every arrival
    window that a path no longer than ``ratio * lmin`` could have.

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


def _successors(geom, px, py, ph, tx, ty, dt, r, circle, arc, max_turn):
    """Static part of an expansion: (candidates, statically clear, step lengths, aimed index or -1)."""
    angles = circle if math.isnan(ph) else ph + arc
    cand = np.column_stack([px + r * np.cos(angles), py + r * np.sin(angles)])
    aimed = -1
    if dt > 1e-9:
        ang = math.atan2(ty - py, tx - px)
        if math.isnan(ph) or abs(_angle_diff(ang, ph)) <= max_turn:
            pt = (tx, ty) if dt <= r else (px + r * (tx - px) / dt, py + r * (ty - py) / dt)
            cand = np.vstack([cand, pt])
            aimed = len(cand) - 1
    ok = geom.segments_clear(np.repeat(np.array([[px, py]]), len(cand), axis=0), cand)
    steps = np.hypot(cand[:, 0] - px, cand[:, 1] - py)
    return cand, ok, steps, aimed


def search(
    geom: StaticGeometry,
    evaluate: Evaluate,
    start: tuple[float, float],
    goal: tuple[float, float],
    params: PlannerParams,
    deadline: float,
    consistent: bool,
    timing: FlightTiming | None = None,
    shortest_m: float | None = None,
    max_expansions: int | None = None,
    succ_memo: dict | None = None,
) -> SearchResult:
    """Run the A*. Raises NoRoute when the open list empties, every open path exceeds the detour limit,
    or the deadline (perf_counter) passes. ``shortest_m``: the exact static shortest length (metres)."""
    r = params.step_m
    max_turn = params.max_turn_rad + 1e-9
    cell = params.merge_radius_m
    beta = params.beta
    w = params.weight if consistent else 1.0
    gx, gy = float(goal[0]), float(goal[1])
    arc = (
        np.linspace(-params.max_turn_rad, params.max_turn_rad, params.branches)
        if params.branches > 1
        else np.zeros(1)
    )
    circle = np.linspace(0.0, 2.0 * math.pi, params.start_headings, endpoint=False)

    # node columns
    xs: list[float] = []
    ys: list[float] = []
    head: list[float] = []
    g: list[float] = []  # path cost (length + beta * delta), metres
    dist: list[float] = []  # geometric length from the start, metres
    parent: list[int] = []
    h: list[float] = []
    exact: list[bool] = []
    target: list[tuple[float, float] | None] = []
    alive: list[bool] = []
    closed: list[bool] = []

    cells: dict[object, int] = {}
    heap: list[tuple[float, bool, float, int, int]] = []
    counter = 0

    def add(x, y, hd, gc, dc, par, hv, ex, tg, key) -> int:
        nonlocal counter
        nid = len(xs)
        xs.append(x)
        ys.append(y)
        head.append(hd)
        g.append(gc)
        dist.append(dc)
        parent.append(par)
        h.append(hv)
        exact.append(ex)
        target.append(tg)
        alive.append(True)
        closed.append(False)
        cells[key] = nid
        counter += 1
        heapq.heappush(heap, (round(gc + w * max(hv, l_arr - dc), 4), not ex, -dc, counter, nid))
        return nid

    h0, t0 = evaluate(np.array([start], dtype=float))
    if not math.isfinite(h0[0]):
        raise NoRoute("the destination cannot be reached from the origin through free space")
    lmin = float(h0[0]) if shortest_m is None else float(shortest_m)
    f_limit = params.max_detour_ratio * lmin + 1e-6
    if timing is not None:
        l_arr = _check_endpoints_in_time(start, goal, lmin, params.max_detour_ratio, timing)
    else:
        l_arr = 0.0
    add(
        float(start[0]), float(start[1]), math.nan, 0.0, 0.0, -1, float(h0[0]), True, tuple(t0[0]), ("start",)
    )
    goal_key = ("goal",)
    if max_expansions is None:
        max_expansions = 1 << 62
    expanded = 0
    pops = 0
    while heap:
        pops += 1
        if expanded >= max_expansions:
            raise NoRoute(f"no route found within {max_expansions} expansions", expanded=expanded)
        if pops % 16 == 0 and time.perf_counter() > deadline:
            raise NoRoute(
                f"no route found within the time budget ({expanded} expansions)",
                expanded=expanded,
            )
        f, _, _, _, nid = heapq.heappop(heap)
        if not alive[nid] or closed[nid]:
            continue
        if g[nid] + h[nid] > f_limit:
            raise NoRoute(
                f"no conflict-free route shorter than {params.max_detour_ratio:g} x the shortest "
                f"({f_limit / 1000:.1f} km) at this departure ({expanded} expansions)",
                expanded=expanded,
            )
        if not exact[nid] or target[nid] is None:
            # exact h for this node and, when it is a lower-bound node (the search is off the exact chain),
            # in the same vectorised call for the next few lower-bound nodes at the top of the heap
            batch = [nid]
            limit = _EVAL_BATCH if not exact[nid] else 1  # batch only off the exact chain
            while heap and len(batch) < limit and heap[0][1]:
                nxt = heapq.heappop(heap)[4]
                if alive[nxt] and not closed[nxt] and not exact[nxt]:
                    batch.append(nxt)
            hv, tv = evaluate(np.array([[xs[b], ys[b]] for b in batch]))
            for k, b in enumerate(batch):
                hval = float(hv[k])
                if not math.isfinite(hval):
                    closed[b] = True
                    continue
                exact[b] = True
                target[b] = (float(tv[k, 0]), float(tv[k, 1]))
                h[b] = max(hval, h[b]) if k else hval
                counter += 1
                heapq.heappush(
                    heap, (round(g[b] + w * max(h[b], l_arr - dist[b]), 4), False, -dist[b], counter, b)
                )
            continue
        if xs[nid] == gx and ys[nid] == gy:
            path = []
            cur = nid
            while cur >= 0:
                path.append((xs[cur], ys[cur]))
                cur = parent[cur]
            return SearchResult(np.array(path[::-1]), expanded)
        closed[nid] = True
        expanded += 1

        px, py, ph = xs[nid], ys[nid], head[nid]
        tx, ty = target[nid]
        dt = math.hypot(tx - px, ty - py)
        mkey = (px, py, None if math.isnan(ph) else ph, tx, ty)
        static = succ_memo.get(mkey) if succ_memo is not None else None
        if static is None:
            static = _successors(geom, px, py, ph, tx, ty, dt, r, circle, arc, max_turn)
            if succ_memo is not None:
                if len(succ_memo) > _SUCC_MEMO_LIMIT:
                    succ_memo.clear()
                succ_memo[mkey] = static
        cand, static_ok, steps, aimed = static
        ok = static_ok.copy()
        src = np.array([[px, py]])
        delta = np.zeros(len(cand))
        if timing is not None and ok.any():
            idx = np.nonzero(ok)[0]
            tv_ok, dl = timing.check_legs(
                np.repeat(src, len(idx), axis=0), cand[idx], dist[nid], dist[nid] + steps[idx]
            )
            ok[idx] = tv_ok
            delta[idx] = dl
        if not ok.any():
            continue
        idx = np.nonzero(ok)[0]
        if consistent:
            lb = np.maximum(h[nid] - steps[idx], np.hypot(cand[idx, 0] - gx, cand[idx, 1] - gy))
            hs = lb
            tgs: list[tuple[float, float] | None] = [None] * len(idx)
            exs = [False] * len(idx)
            for k, j in enumerate(idx):
                if j == aimed:
                    hs[k] = max(h[nid] - steps[j], 0.0)
                    reached = dt <= r
                    tgs[k] = None if reached else (tx, ty)
                    exs[k] = True
        else:
            hs, tv = evaluate(cand[idx])
            tgs = [(float(a), float(b)) for a, b in tv]
            exs = [True] * len(idx)
        for k, j in enumerate(idx):
            hv = float(hs[k])
            if not math.isfinite(hv):
                continue
            x, y = float(cand[j, 0]), float(cand[j, 1])
            is_goal = j == aimed and dt <= r and tx == gx and ty == gy
            if is_goal:
                x, y = gx, gy
                hv = 0.0
                tgs[k] = (gx, gy)
            if is_goal:
                key: object = goal_key
            elif j == aimed and dt <= r:
                key = ("corner", x, y)  # corners are discrete points: merge only with themselves
            else:
                key = (math.floor(x / cell), math.floor(y / cell))
            gc = g[nid] + float(steps[j]) + beta * float(delta[j])
            dc = dist[nid] + float(steps[j])
            hd = math.atan2(y - py, x - px)
            fnew = gc + max(hv, l_arr - dc)
            old = cells.get(key)
            if old is not None:
                fold = g[old] + max(h[old], l_arr - dist[old])
                better = fnew < fold - 1e-6 or (exs[k] and not exact[old] and fnew <= fold + 1e-6)
                if not better:
                    continue
                alive[old] = False
            add(x, y, hd, gc, dc, nid, hv, exs[k], tgs[k], key)
    raise NoRoute(
        f"no conflict-free route: the search exhausted the reachable airspace ({expanded} expansions)",
        expanded=expanded,
    )
