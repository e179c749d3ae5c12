"""The baseline of the paper's Table II: DryVR-style reachtube OVs from the same Monte-Carlo traces.

Frames and units: local metres, seconds after departure (``tau``: seconds since the first sample of a
chunk), POSIX seconds for the published OVs.

DryVR (Fan et al.) learns a *global discrepancy function* from simulated traces, a bound on how far
traces starting in an initial set can drift from a reference trace, and bloats the reference trace by
it into a reachtube of boxes per time interval. Every chunk of the Monte-Carlo run is one initial set
(its first sample); the reference trace is the aircraft nearest the initial centroid, ``d_i(tau)`` the
distance of trace ``i`` from it and ``delta_0 = max_i d_i(0)`` the initial-set radius.

DryVR's multiplicative form ``d_i(tau) <= K exp(gamma tau) d_i(0)`` does not suit these traces: most of
the drift comes from the speed parameter, not from the initial state, so ratios to near-zero initial
distances explode (we measured K = 20-50 and boxes kilometres wide), and normalising by ``delta_0``
instead still fails when a chunk's initial set straddles a turn (``delta_0`` > 100 m, boxes of several
km). We therefore learn the *additive* global discrepancy ``D(tau) = max over chunks and traces of
(d_i(tau) - d_i(0))``, on the 1-s grid (a piecewise-linear, monotone envelope), which gives the bound
``d_i(tau) <= delta_0 + D(tau)`` for every trace it was learnt from. The box of a sample is the
axis-aligned box of half-width ``delta_0 + D(tau)`` around the reference, extended to the bounding box
of the sample's traces; the box of an interval between two samples is the bounding box of both, and an
OV's footprint is the union of the interval boxes of its window, with the same windows and altitude
bands as the ellipse OVs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from app.domain.fitting import altitude_band
from app.domain.simulation import Traces
from app.domain.volumes import Contract, OperationalVolume


@dataclass(frozen=True, eq=False)
class Discrepancy:
    """Additive drift bound ``D(tau)`` in metres on knots ``tau`` (seconds), monotone non-decreasing."""

    tau: np.ndarray
    drift_m: np.ndarray

    def __call__(self, tau: np.ndarray | float) -> np.ndarray:
        t = np.asarray(tau, dtype=float)
        d = np.interp(t, self.tau, self.drift_m)
        if len(self.tau) > 1:  # beyond the last knot: continue the last slope
            slope = (self.drift_m[-1] - self.drift_m[-2]) / (self.tau[-1] - self.tau[-2])
            d = np.where(t > self.tau[-1], self.drift_m[-1] + max(slope, 0.0) * (t - self.tau[-1]), d)
        return d


@dataclass(frozen=True, eq=False)
class _Chunk:
    rows: np.ndarray  # sample indices of the chunk
    tau: np.ndarray  # seconds since the chunk's first sample
    ref: int  # reference aircraft
    delta0: float  # initial-set radius around the reference (m)
    drift: np.ndarray  # (len(rows),) worst d_i(tau) - d_i(0) per sample (nan where undefined)


def _chunks(traces: Traces) -> list[_Chunk]:
    out = []
    for c in np.unique(traces.chunk):
        rows = np.flatnonzero(traces.chunk == c)
        fly = traces.flying[rows]
        start = fly[0]
        if not start.any():
            continue
        x, y = traces.x[rows], traces.y[rows]
        cand = np.flatnonzero(start)
        cx, cy = x[0, cand].mean(), y[0, cand].mean()
        ref = int(cand[np.argmin(np.hypot(x[0, cand] - cx, y[0, cand] - cy))])
        d = np.hypot(x - x[:, ref : ref + 1], y - y[:, ref : ref + 1])
        delta0 = float(d[0, start].max())
        ok = fly & start[None, :] & fly[:, ref : ref + 1]
        drift = np.where(ok, d - d[0][None, :], np.nan)
        worst = np.full(len(rows), np.nan)
        has = ok.any(axis=1)
        worst[has] = np.nanmax(drift[has], axis=1)
        out.append(_Chunk(rows, traces.t[rows] - traces.t[rows[0]], ref, delta0, worst))
    return out


def fit_discrepancy(traces: Traces) -> Discrepancy:
    """The global (additive) discrepancy function of the traces (see the module docstring)."""
    chunks = _chunks(traces)
    if not chunks:
        return Discrepancy(np.array([0.0]), np.array([0.0]))
    taus = np.round(np.concatenate([c.tau for c in chunks]), 6)
    drift = np.concatenate([c.drift for c in chunks])
    good = np.isfinite(drift)
    if not good.any():
        return Discrepancy(np.array([0.0]), np.array([0.0]))
    taus, drift = taus[good], np.maximum(drift[good], 0.0)
    knots = np.unique(taus)
    env = np.array([drift[taus == u].max() for u in knots])
    return Discrepancy(knots, np.maximum.accumulate(env))


def reachtube_boxes(traces: Traces, disc: Discrepancy) -> np.ndarray:
    """(T, 4) boxes (xmin, ymin, xmax, ymax) in local metres, one per sample."""
    own = np.column_stack([traces.x.min(1), traces.y.min(1), traces.x.max(1), traces.y.max(1)])
    boxes = own.copy()
    for c in _chunks(traces):
        half = c.delta0 + disc(c.tau)
        cx, cy = traces.x[c.rows, c.ref], traces.y[c.rows, c.ref]
        boxes[c.rows, 0] = np.minimum(cx - half, own[c.rows, 0])
        boxes[c.rows, 1] = np.minimum(cy - half, own[c.rows, 1])
        boxes[c.rows, 2] = np.maximum(cx + half, own[c.rows, 2])
        boxes[c.rows, 3] = np.maximum(cy + half, own[c.rows, 3])
    return boxes


def reachtube_contract(
    traces: Traces, departure: float, window_s: float = 60.0, altitude_margin_m: float = 5.0
) -> tuple[Contract, Discrepancy]:
    """Reachtube OVs with the ellipse OVs' windows; returns the contract and the fitted discrepancy."""
    disc = fit_discrepancy(traces)
    boxes = reachtube_boxes(traces, disc)
    t = traces.t
    end = float(t[-1])
    ovs = []
    k = 0
    while True:
        lo, hi = k * window_s, min((k + 1) * window_s, end)
        sel = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
        k += 1
        if len(sel):
            b = boxes[sel]
            if len(sel) > 1:
                b = np.column_stack(
                    [
                        np.minimum(b[:-1, 0], b[1:, 0]),
                        np.minimum(b[:-1, 1], b[1:, 1]),
                        np.maximum(b[:-1, 2], b[1:, 2]),
                        np.maximum(b[:-1, 3], b[1:, 3]),
                    ]
                )
            geom = shapely.union_all(shapely.box(b[:, 0], b[:, 1], b[:, 2], b[:, 3]))
            if geom.geom_type != "Polygon":
                geom = shapely.convex_hull(geom)
            lo_alt, hi_alt = altitude_band(traces.alt[sel], altitude_margin_m)
            ovs.append(
                OperationalVolume(
                    departure + lo, departure + hi, shapely.Polygon(geom.exterior), lo_alt, hi_alt
                )
            )
        if hi >= end:
            break
    return Contract(tuple(ovs)), disc
