"""When a flight can be where along its route, and the time-aware check of its legs.

Frames and units: local metres, POSIX seconds, m/s. A flight departs at ``departure`` and is, at time t,
somewhere between the least progress ``s_low(t)`` and the most ``s_high(t)`` along its route, by its
:class:`~app.domain.planning.route.EtaBand` (cruise speed, speed uncertainty, schedule tolerance).

Two ways to check a leg (the part of the route from distance d0 to d1):

* **plain** (``window_s`` None): the leg is checked against the obstacles whose time range overlaps its
  ETA window, from the earliest time at d0 to the latest at d1 (the paper's section IV-C);
* **windowed** (``window_s`` = the OV window t_d): exactly the provisional corridor the flight will hold.
  The corridor has one piece per window ``k``: the time range ``[T_k - m, T_(k+1) + m]``
  (``T_k = departure + k window_s``, ``m = margin_s``, the OVs' time margin) and the part of the route
  between ``s_low(T_k - m)`` and ``s_high(T_(k+1) + m)``. The windows run on until ``arrival_tail_s``
  after the latest arrival (the fleet's last aircraft may land a little after it). A leg is valid
  when, for every window whose route part meets it, that sub-leg keeps the required distance from
  every obstacle overlapping the window's time range. So a route whose legs are all valid has a
  corridor (buffered by the required distance) that intersects no obstacle, and a contract whose OVs
  lie in that corridor cannot conflict with anything that was known when it was planned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.domain.planning.deconflict import TimeChecker
from app.domain.planning.route import EtaBand


@dataclass(frozen=True)
class FlightTiming:
    """The ETA band of one flight and the time-aware check of its legs (see the module docstring)."""

    checker: TimeChecker
    departure: float
    band: EtaBand
    window_s: float | None = None
    margin_s: float = 0.0
    goal: tuple[float, float] | None = None  # legs ending here also hold it for arrival_tail_s
    arrival_tail_s: float = 0.0

    def check_legs(
        self,
        p: np.ndarray,
        q: np.ndarray,
        d0: np.ndarray | float,
        d1: np.ndarray,
        owners: list | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(valid (n,), delta (n,)) of legs p[i] -> q[i] covering route distances [d0[i], d1[i]] metres."""
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        n = len(p)
        s0 = np.broadcast_to(np.asarray(d0, dtype=float), (n,))
        s1 = np.broadcast_to(np.asarray(d1, dtype=float), (n,))
        if self.window_s is None:
            b = self.band
            return self.checker.check(
                p, q, self.departure + b.earliest(s0), self.departure + b.latest(s1), owners=owners
            )
        pp, qq, t0, t1, leg = self._pieces(p, q, s0, s1, float(self.window_s))
        ok_piece, delta_piece = self.checker.check(pp, qq, t0, t1, owners=owners)
        valid = np.ones(n, dtype=bool)
        np.logical_and.at(valid, leg, ok_piece)
        delta = np.zeros(n)
        np.maximum.at(delta, leg, delta_piece)
        return valid, delta

    def _pieces(
        self, p: np.ndarray, q: np.ndarray, d0: np.ndarray, d1: np.ndarray, w: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sub-legs per corridor window of ``w`` s: points, time ranges and the index of the leg they
        belong to."""
        m = float(self.margin_s)
        band = self.band
        t_first, t_last = band.earliest(d0), band.latest(d1)  # s after departure
        k_lo = np.maximum(0, np.ceil((t_first - m) / w - 1.0 - 1e-9)).astype(int)
        k_hi = np.maximum(k_lo, np.floor((t_last + m) / w + 1e-9).astype(int))
        if self.goal is not None and self.arrival_tail_s > 0:  # the corridor runs on after the arrival
            ends = (q[:, 0] == self.goal[0]) & (q[:, 1] == self.goal[1])
            k_tail = np.ceil((t_last + self.arrival_tail_s) / w - 1e-9).astype(int) - 1
            k_hi = np.where(ends, np.maximum(k_hi, k_tail), k_hi)
        counts = k_hi - k_lo + 1
        leg = np.repeat(np.arange(len(p)), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)  # position of each leg's first piece
        k = np.repeat(k_lo, counts) + (np.arange(int(counts.sum())) - first)
        s_lo = np.maximum(d0[leg], band.progress_low(k * w - m))
        s_hi = np.minimum(d1[leg], band.progress_high((k + 1) * w + m))
        keep = s_hi >= s_lo - 1e-9
        leg, k, s_lo, s_hi = leg[keep], k[keep], s_lo[keep], np.maximum(s_lo[keep], s_hi[keep])
        span = d1[leg] - d0[leg]
        safe = np.where(span > 1e-12, span, 1.0)
        f0 = np.where(span > 1e-12, (s_lo - d0[leg]) / safe, 0.0)[:, None]
        f1 = np.where(span > 1e-12, (s_hi - d0[leg]) / safe, 0.0)[:, None]
        a, b = p[leg], q[leg]
        pp = a + f0 * (b - a)
        qq = a + f1 * (b - a)
        t0 = self.departure + k * w - m
        t1 = self.departure + (k + 1) * w + m
        return pp, qq, t0, t1, leg

    def occupied_at_departure(self, start: tuple[float, float], owners: list | None = None) -> bool:
        """Whether the origin is held by someone else when this flight leaves it."""
        here = np.array([start], dtype=float)
        ok, _ = self.check_legs(here, here, np.zeros(1), np.zeros(1), owners=owners)
        return not bool(ok[0])
