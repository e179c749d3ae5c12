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

import math
from dataclasses import dataclass

import numpy as np

from app.domain.planning.deconflict import TimeChecker
from app.domain.planning.leg_pieces import leg_pieces, legs_from_pieces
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
        return legs_from_pieces(n, leg, ok_piece, delta_piece)

    def _pieces(
        self, p: np.ndarray, q: np.ndarray, d0: np.ndarray, d1: np.ndarray, w: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sub-legs per corridor window of ``w`` s: points, time ranges and the index of the leg they
        belong to (:func:`~app.domain.planning.leg_pieces.leg_pieces`)."""
        band = self.band
        gx, gy = self.goal if self.goal is not None else (math.nan, math.nan)
        c = np.ascontiguousarray
        return leg_pieces(
            c(p), c(q), c(d0), c(d1),
            w, float(self.margin_s), float(self.departure),
            float(band.cruise_mps), float(band.uncertainty_mps), float(band.tolerance_m),
            self.goal is not None, float(gx), float(gy), float(self.arrival_tail_s),
        )  # fmt: skip

    def occupied_at_departure(self, start: tuple[float, float], owners: list | None = None) -> bool:
        """Whether the origin is held by someone else when this flight leaves it."""
        here = np.array([start], dtype=float)
        ok, _ = self.check_legs(here, here, np.zeros(1), np.zeros(1), owners=owners)
        return not bool(ok[0])
