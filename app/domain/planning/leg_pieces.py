"""The corridor pieces of legs, compiled (local metres, POSIX s): the windowed check's split of each leg.

:func:`leg_pieces` is :meth:`~app.domain.planning.timing.FlightTiming._pieces_reference` (the NumPy
statement of the split, kept for the tests) in one compiled pass: for leg i (p[i] -> q[i], route
distances d0[i]..d1[i] metres) and each corridor window k it meets (``T_k = departure + k w``, margin
``m``), the sub-leg between the least progress at ``T_k - m`` and the most at ``T_(k+1) + m``, by the
ETA band (cruise ``v``, uncertainty ``u``, tolerance ``tol`` metres, inf for none). Legs ending on the
goal run on ``tail`` s after their latest arrival. The arithmetic is the reference's, operation for
operation, so the pieces are the same floats.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _earliest(s: float, v: float, u: float, tol: float) -> float:
    knee = math.inf if u == 0 else tol / u
    if math.isinf(knee):
        return s / (v + u)
    return s / (v + u) if s <= (v + u) * knee else (s - tol) / v


@njit(cache=True, nogil=True, inline="always")
def _latest(s: float, v: float, u: float, tol: float) -> float:
    knee = math.inf if u == 0 else tol / u
    if math.isinf(knee):
        return s / (v - u)
    return s / (v - u) if s <= (v - u) * knee else (s + tol) / v


@njit(cache=True, nogil=True, inline="always")
def _progress(t: float, v: float, u: float, tol: float, sign: float) -> float:
    drift = min(u * max(t, 0.0), tol)
    return max(v * t + sign * drift, 0.0)


@njit(cache=True, nogil=True, inline="always")
def _window_range(
    d0: float, d1: float, end_on_goal: bool, w: float, m: float, v: float, u: float, tol: float, tail: float
) -> tuple[int, int]:
    t_first, t_last = _earliest(d0, v, u, tol), _latest(d1, v, u, tol)
    k_lo = max(0, int(math.ceil((t_first - m) / w - 1.0 - 1e-9)))
    k_hi = max(k_lo, int(math.floor((t_last + m) / w + 1e-9)))
    if end_on_goal:
        k_tail = int(math.ceil((t_last + tail) / w - 1e-9)) - 1
        k_hi = max(k_hi, k_tail)
    return k_lo, k_hi


@njit(cache=True, nogil=True)
def leg_pieces(
    p: np.ndarray,
    q: np.ndarray,
    d0: np.ndarray,
    d1: np.ndarray,
    w: float,
    m: float,
    departure: float,
    v: float,
    u: float,
    tol: float,
    has_goal: bool,
    gx: float,
    gy: float,
    tail: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(pp, qq, t0, t1, leg): the pieces' end points (k, 2), time ranges (k,) and leg indices (k,)."""
    n = len(p)
    use_tail = has_goal and tail > 0
    total = 0
    for i in range(n):
        goal_end = use_tail and q[i, 0] == gx and q[i, 1] == gy
        k_lo, k_hi = _window_range(d0[i], d1[i], goal_end, w, m, v, u, tol, tail)
        total += k_hi - k_lo + 1
    pp = np.empty((total, 2))
    qq = np.empty((total, 2))
    t0 = np.empty(total)
    t1 = np.empty(total)
    leg = np.empty(total, dtype=np.int64)
    j = 0
    for i in range(n):
        goal_end = use_tail and q[i, 0] == gx and q[i, 1] == gy
        k_lo, k_hi = _window_range(d0[i], d1[i], goal_end, w, m, v, u, tol, tail)
        span = d1[i] - d0[i]
        ax, ay, bx, by = p[i, 0], p[i, 1], q[i, 0], q[i, 1]
        for k in range(k_lo, k_hi + 1):
            s_lo = max(d0[i], _progress(k * w - m, v, u, tol, -1.0))
            s_hi = min(d1[i], _progress((k + 1) * w + m, v, u, tol, 1.0))
            if not s_hi >= s_lo - 1e-9:
                continue
            s_hi = max(s_lo, s_hi)
            f0 = (s_lo - d0[i]) / span if span > 1e-12 else 0.0
            f1 = (s_hi - d0[i]) / span if span > 1e-12 else 0.0
            pp[j, 0], pp[j, 1] = ax + f0 * (bx - ax), ay + f0 * (by - ay)
            qq[j, 0], qq[j, 1] = ax + f1 * (bx - ax), ay + f1 * (by - ay)
            t0[j] = departure + k * w - m
            t1[j] = departure + (k + 1) * w + m
            leg[j] = i
            j += 1
    return pp[:j], qq[:j], t0[:j], t1[:j], leg[:j]


@njit(cache=True, nogil=True)
def legs_from_pieces(
    n: int, leg: np.ndarray, ok_piece: np.ndarray, delta_piece: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(valid (n,), delta (n,)): a leg is valid when all its pieces are; its delta is their largest."""
    valid = np.ones(n, dtype=np.bool_)
    delta = np.zeros(n)
    for j in range(len(leg)):
        i = leg[j]
        if not ok_piece[j]:
            valid[i] = False
        if delta_piece[j] > delta[i]:
            delta[i] = delta_piece[j]
    return valid, delta
