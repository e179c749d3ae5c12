"""The compiled split of legs into corridor pieces gives the NumPy statement's pieces, float for float."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.planning.deconflict import TimeChecker
from app.domain.planning.route import EtaBand
from app.domain.planning.timing import FlightTiming


def reference_pieces(
    self: FlightTiming, p: np.ndarray, q: np.ndarray, d0: np.ndarray, d1: np.ndarray, w: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The NumPy statement of the windowed split (what the compiled pass must reproduce)."""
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


@pytest.mark.parametrize("tolerance", [math.inf, 150.0, 0.0])
@pytest.mark.parametrize("uncertainty", [0.0, 1.5])
def test_compiled_pieces_are_the_reference_pieces(tolerance, uncertainty):
    rng = np.random.default_rng(11)
    goal = (5000.0, 1200.0)
    timing = FlightTiming(
        checker=TimeChecker(None, [], 54.0, 50.0, None, with_delta=False),
        departure=1_000_000.0 + float(rng.uniform(0, 100)),
        band=EtaBand(22.0, uncertainty, tolerance),
        window_s=10.0,
        margin_s=3.0,
        goal=goal,
        arrival_tail_s=25.0,
    )
    n = 300
    p = rng.uniform(-6000, 6000, size=(n, 2))
    q = p + rng.uniform(-400, 400, size=(n, 2))
    q[:30] = goal  # legs ending on the goal hold it for the tail
    q[30:50] = p[30:50]  # zero-length (the endpoint checks)
    d0 = rng.uniform(0, 20_000, size=n)
    d1 = d0 + np.hypot(*(q - p).T)
    got = timing._pieces(p, q, d0, d1, 10.0)
    ref = reference_pieces(timing, p, q, d0, d1, 10.0)
    assert len(ref[4]) > 3 * n  # legs span several windows
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)
