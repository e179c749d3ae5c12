"""Line-of-sight shortcutting ("rope pull") that keeps clearance, time windows and the turn limit.

From each kept waypoint the farthest later waypoint is taken that is statically visible, within the turn
limit at both ends (against the incoming heading here and the next original leg there), and, when time
matters, conflict-free in its new ETA window together with the rest of the path (whose ETAs move
earlier as the path shortens). Local metres throughout.
"""

from __future__ import annotations

import math

import numpy as np

from app.domain.planning.astar_successors import angle_diff
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import StaticGeometry


def legs_ok(pts: np.ndarray, start_dist: float, timing: FlightTiming) -> bool:
    """All legs of the polyline pts conflict-free when flown from ``start_dist`` metres into the route."""
    if len(pts) < 2:
        return True
    steps = np.hypot(*np.diff(pts, axis=0).T)
    cum = start_dist + np.concatenate([[0.0], np.cumsum(steps)])
    ok, _ = timing.check_legs(pts[:-1], pts[1:], cum[:-1], cum[1:])
    return bool(ok.all())


def _leg_costs(pts: np.ndarray, timing: FlightTiming, beta: float) -> np.ndarray:
    """beta * delta of each leg of pts flown from the start (metres)."""
    steps = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(steps)])
    _, delta = timing.check_legs(pts[:-1], pts[1:], cum[:-1], cum[1:])
    return beta * delta


def _remainders_ok(
    pts: np.ndarray, i: int, cands: list[int], dist_i: float, timing: FlightTiming
) -> np.ndarray:
    """For each candidate j: the legs j -> j+1 -> ... -> end conflict-free when flown after the shortcut
    i -> j (from ``dist_i`` + |i j| metres into the route). One batched check for all candidates."""
    steps = np.hypot(*np.diff(pts, axis=0).T)
    p_rows: list[np.ndarray] = []
    q_rows: list[np.ndarray] = []
    d0_rows: list[np.ndarray] = []
    d1_rows: list[np.ndarray] = []
    first: list[int] = []  # each candidate's first row in the batch
    rows = 0
    for j in cands:
        start = dist_i + float(np.hypot(*(pts[j] - pts[i])))
        cum = start + np.concatenate([[0.0], np.cumsum(steps[j:])])
        first.append(rows)
        rows += len(pts) - 1 - j
        p_rows.append(pts[j:-1])
        q_rows.append(pts[j + 1 :])
        d0_rows.append(cum[:-1])
        d1_rows.append(cum[1:])
    counts = np.array([len(r) for r in p_rows])
    out = np.ones(len(cands), dtype=bool)
    if not counts.sum():
        return out
    ok, _ = timing.check_legs(
        np.vstack(p_rows), np.vstack(q_rows), np.concatenate(d0_rows), np.concatenate(d1_rows)
    )
    for k, (f, c) in enumerate(zip(first, counts, strict=True)):
        out[k] = bool(ok[f : f + c].all())
    return out


def rope_pull(
    path: np.ndarray,
    geom: StaticGeometry,
    max_turn_rad: float,
    timing: FlightTiming | None = None,
    passes: int = 2,
    beta: float = 0.0,
) -> np.ndarray:
    """Shortened copy of ``path`` (n, 2); the first and last points are kept.

    With ``beta`` > 0 a shortcut is taken only if its cost (length + beta * delta, delta in its own ETA
    window) does not exceed the cost of the legs it replaces, so the probabilistic term's detours
    survive. The time checks of all candidate shortcuts from a waypoint run batched (the farthest
    first alone, as it usually wins, then the rest in one call); the choice is the sequential one."""
    pts = np.asarray(path, dtype=float)
    tol = max_turn_rad + 1e-9
    for _ in range(passes):
        n = len(pts)
        if n <= 2:
            return pts
        keep = [0]
        i = 0
        dist_i = 0.0
        heading_in: float | None = None
        weighted = timing if beta > 0 else None  # the timing, when leg costs are weighted by beta * delta
        if weighted is not None:
            legs = np.hypot(*np.diff(pts, axis=0).T) + _leg_costs(pts, weighted, beta)
            cum_cost = np.concatenate([[0.0], np.cumsum(legs)])
        while i < n - 1:
            chosen = i + 1
            js = np.arange(n - 1, i + 1, -1)
            if len(js):
                vis = geom.segments_clear(np.repeat(pts[i : i + 1], len(js), axis=0), pts[js])
                turning = [int(j) for j in js[vis] if _turns_ok(pts, i, int(j), heading_in, tol)]
                chosen = (
                    _first_shortcut(
                        pts, i, turning, dist_i, timing, weighted, beta, cum_cost if weighted else None
                    )
                    or chosen
                )
            dist_i += float(np.hypot(*(pts[chosen] - pts[i])))
            heading_in = math.atan2(pts[chosen, 1] - pts[i, 1], pts[chosen, 0] - pts[i, 0])
            keep.append(chosen)
            i = chosen
        new = pts[keep]
        if len(new) == len(pts):
            return new
        pts = new
    return pts


def _turns_ok(pts: np.ndarray, i: int, j: int, heading_in: float | None, tol: float) -> bool:
    """The shortcut i -> j within the turn limit against the incoming heading and the next leg."""
    n = len(pts)
    ang = math.atan2(pts[j, 1] - pts[i, 1], pts[j, 0] - pts[i, 0])
    if heading_in is not None and abs(angle_diff(ang, heading_in)) > tol:
        return False
    if j < n - 1:
        nxt = math.atan2(pts[j + 1, 1] - pts[j, 1], pts[j + 1, 0] - pts[j, 0])
        if abs(angle_diff(nxt, ang)) > tol:
            return False
    return True


def _first_shortcut(
    pts: np.ndarray,
    i: int,
    cands: list[int],
    dist_i: float,
    timing: FlightTiming | None,
    weighted: FlightTiming | None,
    beta: float,
    cum_cost: np.ndarray | None,
) -> int | None:
    """The first of ``cands`` (farthest first) whose shortcut from i is conflict-free with the rest of
    the path in time and, weighted, no costlier than the legs it replaces; None if none is."""
    if not cands:
        return None
    if timing is None:
        return cands[0]
    arr = np.array(cands)
    reach = dist_i + np.hypot(pts[arr, 0] - pts[i, 0], pts[arr, 1] - pts[i, 1])
    src = np.repeat(pts[i : i + 1], len(arr), axis=0)
    ok, delta = timing.check_legs(src, pts[arr], np.full(len(arr), dist_i), reach)
    alone = [k for k in range(len(cands)) if ok[k]]  # the shortcut leg alone first: cheap, and necessary
    for chunk in (alone[:1], alone[1:]):
        if not chunk:
            continue
        rest_ok = _remainders_ok(pts, i, [cands[k] for k in chunk], dist_i, timing)
        for k, good in zip(chunk, rest_ok, strict=True):
            if not good:
                continue
            j = cands[k]
            if weighted is not None and cum_cost is not None:
                cost = float(np.hypot(*(pts[j] - pts[i]))) + beta * float(delta[k])
                if cost > cum_cost[j] - cum_cost[i] + 1e-6:
                    continue
            return j
    return None


def turn_angles(pts: np.ndarray) -> np.ndarray:
    """Absolute heading change (radians) at each interior waypoint."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 3:
        return np.zeros(0)
    d = np.diff(pts, axis=0)
    a = np.arctan2(d[:, 1], d[:, 0])
    return np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
