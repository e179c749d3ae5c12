"""Time checks shared by the scheduler's departure slots (paper section VI-C shifts time, not space).

Frames and units: local metres, POSIX seconds. A flight's legs, and the corridor pieces they are split
into, are the same relative to its departure whatever the departure is (:meth:`FlightTiming.pieces`):
only the pieces' time ranges move with it. So the space part of a leg's check (which obstacles a piece
comes within the required distance of, and the densities of the Gaussians near it) is found once for
every slot of one :func:`~app.domain.planning.schedule.schedule` call, against the obstacles that
overlap the union of the slots' time ranges, and each slot then keeps the pairs whose time ranges
overlap its own: the same closed-interval test, on the same floating-point times, as the per-slot check
(:meth:`FlightTiming.check_legs`), so the answers are the same.

:class:`ShiftedTiming` holds these checks, memoised by the caller's key (one A* expansion: node,
heading, target and distance flown), for the search over all slots at once
(:mod:`app.domain.planning.astar_slots`); the endpoint tests, the rope pull and the final validation
of a route use the per-departure timing (:meth:`ShiftedTiming.at`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.domain.planning.timing import FlightTiming

MEMO_LIMIT = 40_000  # memoised leg sets per scheduler call before the memo starts afresh

LegSet = tuple[object, np.ndarray, np.ndarray, "np.ndarray | float", np.ndarray]
"""(key, p (n, 2), q (n, 2), d0, d1): legs p[i] -> q[i] over route distances [d0[i], d1[i]] metres."""


class ShiftedTiming:
    """Leg checks of one flight at every departure in ``departures`` (POSIX s, ascending) at once.

    ``base``: the flight's timing (its departure is ignored: each slot's is one of ``departures``)."""

    def __init__(self, base: FlightTiming, departures: Sequence[float]) -> None:
        self.base = base
        self.departures = np.asarray(departures, dtype=float).reshape(-1)
        if not len(self.departures) or np.any(np.diff(self.departures) < 0):
            raise ValueError("departures must be a non-empty ascending sequence of POSIX times")
        self._memo: dict[object, tuple[np.ndarray, np.ndarray]] = {}

    def at(self, departure: float) -> FlightTiming:
        """The flight's own timing at ``departure`` (POSIX s): the per-departure checks."""
        b = self.base
        return FlightTiming(
            b.checker, float(departure), b.band, b.window_s, b.margin_s, b.goal, b.arrival_tail_s
        )

    def _times(
        self, p: np.ndarray, q: np.ndarray, d0: np.ndarray, d1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The pieces (points, leg index) and their time ranges (S, P) at every slot, computed with the
        per-slot check's own expressions."""
        b = self.base
        dep = self.departures[:, None]
        if b.window_s is None:
            band = b.band
            return p, q, dep + band.earliest(d0)[None], dep + band.latest(d1)[None], np.arange(len(p))
        w, m = float(b.window_s), float(b.margin_s)
        pp, qq, k, leg = b.pieces(p, q, d0, d1)
        return pp, qq, dep + (k * w)[None] - m, dep + ((k + 1) * w)[None] + m, leg

    def legs(
        self, key: object, p: np.ndarray, q: np.ndarray, d0: np.ndarray | float, d1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(valid (S, n), delta (S, n)) of legs p[i] -> q[i] over route distances [d0[i], d1[i]] metres
        at every slot; memoised under ``key`` (which must name exactly these legs)."""
        return self.legs_many([(key, p, q, d0, d1)])[0]

    def legs_many(self, sets: Sequence[LegSet]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`legs` of several leg sets, the ones not memoised checked in one vectorised call."""
        out: list[tuple[np.ndarray, np.ndarray] | None] = [self._memo.get(ls[0]) for ls in sets]
        miss = [i for i, got in enumerate(out) if got is None]
        if miss:
            ps, qs, a0, a1 = [], [], [], []
            for i in miss:
                _, p, q, d0, d1 = sets[i]
                p = np.asarray(p, dtype=float).reshape(-1, 2)
                ps.append(p)
                qs.append(np.asarray(q, dtype=float).reshape(-1, 2))
                a0.append(np.broadcast_to(np.asarray(d0, dtype=float), (len(p),)))
                a1.append(np.broadcast_to(np.asarray(d1, dtype=float), (len(p),)))
            valid, delta = self._check(
                np.concatenate(ps), np.concatenate(qs), np.concatenate(a0), np.concatenate(a1)
            )
            if len(self._memo) + len(miss) > MEMO_LIMIT:
                self._memo.clear()
            at = 0
            for i, p in zip(miss, ps, strict=True):
                got = (valid[:, at : at + len(p)], delta[:, at : at + len(p)])
                at += len(p)
                self._memo[sets[i][0]] = got
                out[i] = got
        return out  # type: ignore[return-value]

    def _check(
        self, p: np.ndarray, q: np.ndarray, s0: np.ndarray, s1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n, s = len(p), len(self.departures)
        valid = np.ones((s, n), dtype=bool)
        delta = np.zeros((s, n))
        pp, qq, t0, t1, leg = self._times(p, q, s0, s1)
        if len(pp):
            for c in self.base.checker.conflicts(pp, qq, t0.min(axis=0), t1.max(axis=0)):
                if len(c.bad_i):
                    over = (c.cols.t0[c.bad_j][None] <= t1[:, c.bad_i]) & (
                        t0[:, c.bad_i] <= c.cols.t1[c.bad_j][None]
                    )
                    si, bi = np.nonzero(over)
                    valid[si, leg[c.bad_i[bi]]] = False
                if len(c.gauss_i):
                    over = (c.cols.t0[c.gauss_j][None] <= t1[:, c.gauss_i]) & (
                        t0[:, c.gauss_i] <= c.cols.t1[c.gauss_j][None]
                    )
                    si, gi = np.nonzero(over)
                    np.maximum.at(delta, (si, leg[c.gauss_i[gi]]), c.density[gi])
        return valid, delta
