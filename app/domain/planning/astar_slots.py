"""One A* for all the departure slots of a scheduler call (paper sections IV-A and VI-C), local metres.

The scheduler shifts the departure in time, not the route in space: a route's legs, their static checks
and the heuristic are the same at every slot, only the time checks differ. So instead of one search
per slot, one search carries, with each node, the set of slots (a bit mask) at which the path to it is
conflict-free: a successor keeps the slots at which its leg is clear too (:class:`ShiftedTiming` checks
a leg at all slots at once) and is dropped when none is left.

The open list is ordered by a node's earliest slot first, then by f = g + max(h, L_arr(slot) - dist)
(g: length plus beta * delta of each leg at the node's earliest slot then; L_arr: that slot's lower
bound on a length arriving while the destination is free). So the search is the paper's scheduler (the
earliest slot that has a route, then the shortest route there) with the work shared: the nodes
expanded while searching slot k already carry the later slots their paths are clear at, and when slot
k is given up (the open paths beyond the detour limit, or ``max_expansions`` spent on it), the search
for slot k + 1 goes on from them rather than from the start.

Node merging (:class:`MaskMerge`) keeps, per spatial-hash cell (as :class:`CellMerge`), the nodes that
no other node there dominates: one dominates another when it has every slot the other has and a g + h
no higher. Each goal found is offered to the caller (:meth:`SlotSearch.goals`), which checks it slot by
slot and may close slots (:attr:`SlotSearch.open_mask`); the search then goes on with the rest.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from app.domain.planning.astar import Evaluate, _refine, successor_h
from app.domain.planning.astar_graph import GOAL_KEY, REFUSED, START_KEY, Nodes, Point
from app.domain.planning.astar_successors import Arcs, Expander, Expansion
from app.domain.planning.params import PlannerParams
from app.domain.planning.route import NoRoute
from app.domain.planning.shifts import ShiftedTiming
from app.domain.planning.visibility import StaticGeometry

MAX_SLOTS = 62  # slots per search (the masks are int64 sums in the vectorised step)
BATCH = 1  # nodes expanded together: their legs checked in one vectorised call


def low_slot(mask: int) -> int:
    """The lowest slot in a non-empty mask."""
    return (mask & -mask).bit_length() - 1


def slots_of(mask: int) -> list[int]:
    """The slots of a mask, ascending."""
    out = []
    while mask:
        k = low_slot(mask)
        out.append(k)
        mask &= mask - 1
    return out


class SlotNodes(Nodes):
    """:class:`Nodes` with a slot mask per node; a node's heap key is its earliest open slot's
    ``slot_key`` (far apart: slots first) plus its f at that slot (``l_arr`` by slot)."""

    def __init__(self, w: float, l_arr: list[float], slot_key: list[float]) -> None:
        super().__init__(w, 0.0)
        self.masks: list[int] = []
        self.larr, self.slot_key = l_arr, slot_key

    def key(self, nid: int) -> float:
        k = low_slot(self.masks[nid])
        d = self.dist[nid]
        return round(self.slot_key[k] + self.g[nid] + self.w * max(self.h[nid], self.larr[k] - d), 4)

    def add_masked(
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
        mask: int,
    ) -> int:
        """:meth:`Nodes.add` with the node's slot mask."""
        self.masks.append(mask)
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
        self.push(nid)
        return nid

    def push(self, nid: int) -> None:
        self.counter += 1
        heapq.heappush(self.heap, (self.key(nid), not self.exact[nid], -self.dist[nid], self.counter, nid))


class MaskMerge:
    """Per cell (merge radius, metres; corners and the goal each their own), the nodes no other there
    dominates (every slot of the other, g + h no higher): a newcomer is refused if one dominates it,
    and kills those it dominates (an exact h beats a lower bound at equal g + h, as in
    :class:`CellMerge`)."""

    def __init__(self, nodes: SlotNodes, cell: float) -> None:
        self.nodes, self.cell = nodes, cell
        self.cells: dict[object, list[int]] = {}

    def slot(
        self,
        x: float,
        y: float,
        is_goal: bool,
        is_corner: bool,
        gc: float,
        hv: float,
        ex: bool,
        mask: int,
    ) -> object:
        if is_goal:
            key: object = GOAL_KEY
        elif is_corner:
            key = ("corner", x, y)
        else:
            key = (math.floor(x / self.cell), math.floor(y / self.cell))
        here = self.cells.get(key)
        if not here:
            return key
        n = self.nodes
        fnew = gc + hv
        alive = []
        for old in here:
            if not n.alive[old]:
                continue
            fold = n.g[old] + n.h[old]
            better = fnew < fold - 1e-6 or (ex and not n.exact[old] and fnew <= fold + 1e-6)
            mo = n.masks[old]
            if not better and mo | mask == mo:
                return REFUSED
            if mo | mask == mask and (better or (fnew <= fold + 1e-6 and mo != mask)):
                n.alive[old] = False
                continue
            alive.append(old)
        self.cells[key] = alive
        return key

    def keep(self, slot: object, nid: int) -> None:
        self.cells.setdefault(slot, []).append(nid)


@dataclass
class SlotSearch:
    """One A* over the slots of ``shifts`` (at most :data:`MAX_SLOTS`). ``open_mask``: the slots still
    open (the caller closes those it refuses); ``l_arr``: per slot, a lower bound (metres) on the length
    of a route arriving while the destination is free; ``shortest_m``: the static shortest length;
    ``max_expansions``: per slot (None: no cap); ``deadline``: a ``clock()`` value (CPU seconds of
    this thread by default). g excludes the slot order: the costs are metres."""

    geom: StaticGeometry
    evaluate: Evaluate
    start: Point
    goal: Point
    params: PlannerParams
    shifts: ShiftedTiming
    open_mask: int
    l_arr: list[float]
    shortest_m: float
    deadline: float
    max_expansions: int | None = None
    succ_memo: dict | None = None
    clock: Callable[[], float] = time.thread_time
    expanded: int = field(default=0, init=False)

    def _close(self, k: int) -> None:
        self.open_mask &= ~(1 << k)

    def goals(self) -> Iterator[tuple[np.ndarray, int]]:
        """The paths (n, 2) to the goal, earliest slot first, then shortest, each with the open slots it
        is clear at. Raises NoRoute when the search ends (no open slot left: each given up at the
        detour limit or its expansion cap, the reachable airspace exhausted, or the deadline)."""
        p = self.params
        s = len(self.shifts.departures)
        if s > MAX_SLOTS or len(self.l_arr) != s:
            raise ValueError(f"at most {MAX_SLOTS} slots per search, with an l_arr each")
        evaluate, goal = self.evaluate, self.goal
        gx, gy = goal
        expand = Expander(self.geom, None, Arcs.of(p), goal, False, self.succ_memo)
        weights = np.left_shift(np.int64(1), np.arange(s, dtype=np.int64))
        h0, t0 = evaluate(np.array([self.start], dtype=float))
        if not math.isfinite(h0[0]) or not self.open_mask:
            raise NoRoute("the destination cannot be reached from the origin through free space")
        f_limit = p.max_detour_ratio * self.shortest_m + 1e-6
        order = 8.0 * (f_limit + 1e6)  # a slot's key offset: beyond any f at the slots before it
        n = SlotNodes(p.weight, self.l_arr, [order * k for k in range(s)])
        merge = MaskMerge(n, p.merge_radius_m)
        sid = n.add_masked(
            *self.start, math.nan, 0.0, 0.0, -1, float(h0[0]), True, tuple(t0[0]), self.open_mask
        )
        merge.cells[START_KEY] = [sid]
        cap = (1 << 62) if self.max_expansions is None else self.max_expansions
        spent = [0] * s
        heap = n.heap
        pops = 0
        pending: list[tuple[int, int]] = []  # (node, mask) closed, to expand together
        while (heap or pending) and self.open_mask:
            if pending and (len(pending) >= BATCH or not heap):
                self._expand(n, merge, expand, weights, pending)
                pending = []
                continue
            pops += 1
            if pops % 16 == 0 and self.clock() > self.deadline:
                raise NoRoute(
                    f"no route found within the time budget ({self.expanded} expansions)",
                    expanded=self.expanded,
                )
            f_top, _, _, _, nid = heapq.heappop(heap)
            if not n.alive[nid] or n.closed[nid]:
                continue
            mask = n.masks[nid] & self.open_mask
            if not mask:
                continue
            if mask != n.masks[nid]:  # slots closed since it was queued: queue it at its next slot
                n.masks[nid] = mask
                n.push(nid)
                continue
            k = low_slot(mask)
            if f_top - order * k > f_limit or spent[k] >= cap:
                self._close(k)  # every path open at slot k is beyond the limit, or its cap is spent
                n.push(nid)
                continue
            if not n.exact[nid] or n.target[nid] is None:
                _refine(n, nid, evaluate)
                continue
            n.closed[nid] = True
            if n.x[nid] == gx and n.y[nid] == gy:
                yield n.path(nid), mask
                continue
            self.expanded += 1
            spent[k] += 1
            pending.append((nid, mask))
        raise NoRoute(
            f"no conflict-free route shorter than {p.max_detour_ratio:g} x the shortest "
            f"({f_limit / 1000:.1f} km) at any open departure slot ({self.expanded} expansions)",
            expanded=self.expanded,
        )

    def _expand(
        self,
        n: SlotNodes,
        merge: MaskMerge,
        expand: Expander,
        weights: np.ndarray,
        batch: list[tuple[int, int]],
    ) -> None:
        """Expand the nodes of ``batch`` (node, slot mask): their static successors, the time checks of
        all their legs at every slot in one call, and the successors that keep a slot."""
        sets, found = [], []
        for nid, mask in batch:
            px, py = n.x[nid], n.y[nid]
            static, target, reached, mkey = expand.static(px, py, n.head[nid], n.target[nid])
            idx = np.nonzero(static[1])[0]
            if not len(idx):
                continue
            d0 = n.dist[nid]
            src = np.repeat(np.array([[px, py]]), len(idx), axis=0)
            sets.append(((mkey, d0), src, static[0][idx], d0, d0 + static[2][idx]))
            found.append((nid, mask, static, target, reached, idx))
        if not sets:
            return
        goal, beta = self.goal, self.params.beta
        for (nid, mask, (cand, _, steps, aimed), target, reached, idx), (valid, delta) in zip(
            found, self.shifts.legs_many(sets), strict=True
        ):
            child = (valid.astype(np.int64) * weights[:, None]).sum(axis=0).tolist()
            keep = [i for i, c in enumerate(child) if c & mask]
            if not keep:
                continue
            e = Expansion(cand, steps, np.zeros(len(cand)), idx[keep], aimed, target, reached)
            hs, tgs, exs = successor_h(n, nid, e, goal, self.evaluate, True)
            on_goal = reached and target == goal
            px, py, g0, d0 = n.x[nid], n.y[nid], n.g[nid], n.dist[nid]
            for r, i in enumerate(keep):
                hv = float(hs[r])
                if not math.isfinite(hv):
                    continue
                j = int(idx[i])
                cmask = child[i] & mask
                on_target = j == aimed and reached
                is_goal = on_target and on_goal
                tg: Point | None
                if is_goal:
                    x, y, hv, tg = goal[0], goal[1], 0.0, goal
                else:
                    x, y, tg = float(cand[j, 0]), float(cand[j, 1]), tgs[r]
                gc = g0 + float(steps[j]) + beta * float(delta[low_slot(cmask), i])
                slot = merge.slot(x, y, is_goal, on_target, gc, hv, exs[r], cmask)
                if slot is not REFUSED:
                    hd = math.atan2(y - py, x - px)
                    new = n.add_masked(x, y, hd, gc, d0 + float(steps[j]), nid, hv, exs[r], tg, cmask)
                    merge.keep(slot, new)
