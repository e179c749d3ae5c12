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


def rope_pull(
    path: np.ndarray,
    geom: StaticGeometry,
    max_turn_rad: float,
    timing: FlightTiming | None = None,
    passes: int = 2,
    beta: float = 0.0,
) -> np.ndarray:
    """Shortened copy of ``path`` (n, 2); the first and last points are kept.

    With ``beta`` > 0 a shortcut is taken only if its cost (length + beta * delta) does not exceed the
    cost of the legs it replaces, so the probabilistic term's detours survive."""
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
                first_ok = None  # the shortcut legs i -> j alone, all checked in one call
                if timing is not None and vis.any():
                    cand = js[vis]
                    reach = dist_i + np.hypot(pts[cand, 0] - pts[i, 0], pts[cand, 1] - pts[i, 1])
                    src = np.repeat(pts[i : i + 1], len(cand), axis=0)
                    ok, _ = timing.check_legs(src, pts[cand], np.full(len(cand), dist_i), reach)
                    first_ok = dict(zip(cand.tolist(), ok.tolist(), strict=True))
                for j in js[vis]:
                    ang = math.atan2(pts[j, 1] - pts[i, 1], pts[j, 0] - pts[i, 0])
                    if heading_in is not None and abs(angle_diff(ang, heading_in)) > tol:
                        continue
                    if j < n - 1:
                        nxt = math.atan2(pts[j + 1, 1] - pts[j, 1], pts[j + 1, 0] - pts[j, 0])
                        if abs(angle_diff(nxt, ang)) > tol:
                            continue
                    if (
                        timing is not None
                        and not (
                            first_ok is not None
                            and first_ok[int(j)]  # the shortcut leg alone first: cheap, and necessary
                            and legs_ok(np.vstack([pts[i : i + 1], pts[j:]]), dist_i, timing)
                        )
                    ):
                        continue
                    if weighted is not None:
                        short = np.vstack([pts[i], pts[j]])
                        cost = float(np.hypot(*(pts[j] - pts[i]))) + float(
                            _leg_costs(short, weighted, beta)[0]
                        )
                        if cost > cum_cost[j] - cum_cost[i] + 1e-6:
                            continue
                    chosen = int(j)
                    break
            dist_i += float(np.hypot(*(pts[chosen] - pts[i])))
            heading_in = math.atan2(pts[chosen, 1] - pts[i, 1], pts[chosen, 0] - pts[i, 0])
            keep.append(chosen)
            i = chosen
        new = pts[keep]
        if len(new) == len(pts):
            return new
        pts = new
    return pts


def turn_angles(pts: np.ndarray) -> np.ndarray:
    """Absolute heading change (radians) at each interior waypoint."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 3:
        return np.zeros(0)
    d = np.diff(pts, axis=0)
    a = np.arctan2(d[:, 1], d[:, 0])
    return np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
