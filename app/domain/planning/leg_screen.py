"""The compiled screen of (connection, obstacle) pairs: the planner's hot loop (local metres, POSIX s).

:meth:`~app.domain.planning.deconflict.TimeChecker.check` finds candidate pairs (connection i, obstacle
row r) in its space-time grid; :func:`screen_pairs` decides them in one compiled pass, with no
per-pair Python or NumPy call. For each pair, in order:

1. the time ranges overlap (closed intervals), and, when ``use_env``, the obstacle's altitude band
   meets the flight's envelope (closed); with ``layered`` the connection's own band (the vicinity band
   when it passes within ``sqrt(near_r2)`` of the flight's origin or destination, else the cruise band)
   overlaps the obstacle's as open intervals;
2. the connection is *invalid* when it passes within ``req`` metres of the obstacle's footprint
   (bounding boxes first, then the exact distance from the segment to the footprint's edges, zero when
   it starts inside); ``bad[k]`` marks such pairs;
3. with ``with_delta``, ``delta[i]`` is raised to the peak-normalised density of the obstacle's
   Gaussian along the connection when its mean lies within ``reach`` of the connection's box
   (:func:`~app.domain.planning.deconflict.peak_normalised_density`).

The distance follows GEOS's line-to-polygon distance (containment of the line's first point, then the
least segment-to-segment distance, with its point-to-segment formula), so its results agree with
``shapely.distance``; ``tests/unit/test_leg_screen.py`` compares them, and the whole check with the
NumPy/shapely screen it replaces, on random and real airspace.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _point_segment(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Distance from (px, py) to segment a-b (GEOS's formula)."""
    if ax == bx and ay == by:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    len2 = (bx - ax) * (bx - ax) + (by - ay) * (by - ay)
    r = ((px - ax) * (bx - ax) + (py - ay) * (by - ay)) / len2
    if r <= 0.0:
        return math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    if r >= 1.0:
        return math.sqrt((px - bx) * (px - bx) + (py - by) * (py - by))
    s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / len2
    return abs(s) * math.sqrt(len2)


@njit(cache=True, nogil=True)
def _segment_segment(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> float:
    """Distance between segments a-b and c-d (GEOS's formula: zero when they intersect)."""
    if ax == bx and ay == by:
        return _point_segment(ax, ay, cx, cy, dx, dy)
    if cx == dx and cy == dy:
        return _point_segment(dx, dy, ax, ay, bx, by)
    crossing = False
    if not (
        max(ax, bx) < min(cx, dx)
        or min(ax, bx) > max(cx, dx)
        or max(ay, by) < min(cy, dy)
        or min(ay, by) > max(cy, dy)
    ):
        denom = (bx - ax) * (dy - cy) - (by - ay) * (dx - cx)
        if denom != 0.0:
            r = ((ay - cy) * (dx - cx) - (ax - cx) * (dy - cy)) / denom
            s = ((ay - cy) * (bx - ax) - (ax - cx) * (by - ay)) / denom
            crossing = 0.0 <= r <= 1.0 and 0.0 <= s <= 1.0
    if crossing:
        return 0.0
    return min(
        _point_segment(ax, ay, cx, cy, dx, dy),
        _point_segment(bx, by, cx, cy, dx, dy),
        _point_segment(cx, cy, ax, ay, bx, by),
        _point_segment(dx, dy, ax, ay, bx, by),
    )


@njit(cache=True, nogil=True)
def segment_footprint_distance(
    ax: float, ay: float, bx: float, by: float, edges: np.ndarray, e0: int, n: int
) -> float:
    """Distance (metres) from segment a-b to the footprint with edges ``edges[e0:e0 + n]``: 0 when a
    lies inside (even-odd rule) or the segment meets an edge, else the least edge distance."""
    inside = False
    for e in range(e0, e0 + n):
        x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        if (y0 > ay) != (y1 > ay) and ax < x0 + (ay - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    if inside:
        return 0.0
    best = math.inf
    for e in range(e0, e0 + n):
        d = _segment_segment(ax, ay, bx, by, edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3])
        if d < best:
            best = d
            if best <= 0.0:
                return 0.0
    return best


@njit(cache=True, nogil=True)
def _near_end(px: float, py: float, qx: float, qy: float, ends: np.ndarray, near_r2: float) -> bool:
    """Whether segment p-q passes closer than sqrt(near_r2) to ends[0] or ends[1] (the layers' rule)."""
    d0, d1 = qx - px, qy - py
    dd = d0 * d0 + d1 * d1
    for k in range(2):
        a0, a1 = ends[k, 0] - px, ends[k, 1] - py
        t = (a0 * d0 + a1 * d1) / (dd if dd > 0 else 1.0)
        t = min(max(t, 0.0), 1.0)
        o0, o1 = a0 - t * d0, a1 - t * d1
        if o0 * o0 + o1 * o1 < near_r2:
            return True
    return False


@njit(cache=True, nogil=True)
def _density(px: float, py: float, qx: float, qy: float, mx: float, my: float, ic: np.ndarray) -> float:
    """Peak-normalised density of the Gaussian (mean m, inverse covariance ic) along segment p-q."""
    a0, a1 = px - mx, py - my
    d0, d1 = qx - px, qy - py
    s0 = ic[0, 0] * d0 + ic[0, 1] * d1
    s1 = ic[1, 0] * d0 + ic[1, 1] * d1
    dsd = d0 * s0 + d1 * s1
    asd = a0 * s0 + a1 * s1
    t = -asd / dsd if dsd > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    x0, x1 = a0 + t * d0, a1 + t * d1
    m2 = x0 * (ic[0, 0] * x0 + ic[0, 1] * x1) + x1 * (ic[1, 0] * x0 + ic[1, 1] * x1)
    return math.exp(-0.5 * max(m2, 0.0))


@njit(cache=True, nogil=True)
def screen_pairs(
    p: np.ndarray,
    q: np.ndarray,
    w0: np.ndarray,
    w1: np.ndarray,
    ii: np.ndarray,
    rr: np.ndarray,
    t0: np.ndarray,
    t1: np.ndarray,
    alt_lo: np.ndarray,
    alt_hi: np.ndarray,
    bounds: np.ndarray,
    e_start: np.ndarray,
    e_count: np.ndarray,
    edges: np.ndarray,
    gauss: np.ndarray,
    mean: np.ndarray,
    icov: np.ndarray,
    reach: np.ndarray,
    req: float,
    env: np.ndarray,
    use_env: bool,
    layered: bool,
    near: np.ndarray,
    ends: np.ndarray,
    near_r2: float,
    bands: np.ndarray,
    with_delta: bool,
    valid: np.ndarray,
    delta: np.ndarray,
    bad: np.ndarray,
) -> int:
    """Screen the pairs (connection ii[k], obstacle row rr[k]) (see the module docstring).

    ``near`` (m,) int8 caches the layers' rule per connection (-1: not yet known); ``bands`` is
    (vicinity lo, vicinity hi, cruise lo, cruise hi). Writes ``valid``, ``delta`` and ``bad``; returns
    the number of bad pairs."""
    n_bad = 0
    for k in range(len(ii)):
        i, r = ii[k], rr[k]
        if not (t0[r] <= w1[i] and w0[i] <= t1[r]):
            continue
        if use_env and not (alt_lo[r] <= env[1] and env[0] <= alt_hi[r]):
            continue
        px, py, qx, qy = p[i, 0], p[i, 1], q[i, 0], q[i, 1]
        if layered:
            if near[i] < 0:
                near[i] = 1 if _near_end(px, py, qx, qy, ends, near_r2) else 0
            lo_b, hi_b = (bands[0], bands[1]) if near[i] == 1 else (bands[2], bands[3])
            if not (alt_lo[r] < hi_b and lo_b < alt_hi[r]):
                continue
        lox, hix = min(px, qx), max(px, qx)
        loy, hiy = min(py, qy), max(py, qy)
        if (
            lox - req <= bounds[r, 2]
            and hix + req >= bounds[r, 0]
            and loy - req <= bounds[r, 3]
            and hiy + req >= bounds[r, 1]
        ):
            d = segment_footprint_distance(px, py, qx, qy, edges, e_start[r], e_count[r])
            if d < req or d <= 0.0:
                valid[i] = False
                bad[k] = True
                n_bad += 1
        if with_delta and gauss[r]:
            g = reach[r]
            mx, my = mean[r, 0], mean[r, 1]
            if lox - g <= mx and hix + g >= mx and loy - g <= my and hiy + g >= my:
                dens = _density(px, py, qx, qy, mx, my, icov[r])
                if dens > delta[i]:
                    delta[i] = dens
    return n_bad
