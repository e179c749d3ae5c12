"""The baselines of the paper's Table II: reachtube OVs from the same Monte-Carlo traces.

Two variants: the *additive* reachtube below (the project's earlier baseline, not DryVR), and
:func:`dryvr_contract`, DryVR as published (Fan et al., CAV 2017: a global discrepancy learnt from the
traces, piecewise exponential, per dimension; see :func:`dryvr_segment`), which is what the paper used.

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

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import shapely

from app.domain.contracts.fitting import altitude_band
from app.domain.contracts.simulation import Traces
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
    ovs = []
    for lo, hi, sel in _windows(traces.t, window_s):
        if len(sel):
            b = boxes[sel]
            if len(sel) > 1:
                b = _consecutive_hulls(b)
            ovs.append(_box_volume(b, traces.alt[sel], departure, lo, hi, altitude_margin_m))
    return Contract(tuple(ovs)), disc


def _windows(t: np.ndarray, window_s: float) -> Iterator[tuple[float, float, np.ndarray]]:
    """The OV windows ``[k window_s, (k+1) window_s]`` (seconds after departure, the last cut at the
    final sample ``t[-1]``), each with the indices of the samples ``t`` inside it (both ends included)."""
    end = float(t[-1])
    k = 0
    while True:
        lo, hi = k * window_s, min((k + 1) * window_s, end)
        yield lo, hi, np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
        k += 1
        if hi >= end:
            return


def _consecutive_hulls(b: np.ndarray) -> np.ndarray:
    """(n-1, 4) boxes, each bounding boxes ``i`` and ``i+1`` of the (n, 4) ``b`` (xmin, ymin, xmax, ymax)."""
    return np.column_stack([np.minimum(b[:-1, :2], b[1:, :2]), np.maximum(b[:-1, 2:], b[1:, 2:])])


def _box_volume(
    boxes: np.ndarray, alt: np.ndarray, departure: float, lo: float, hi: float, altitude_margin_m: float
) -> OperationalVolume:
    """The OV of the window [lo, hi] s after ``departure``: the union of the (n, 4) local-metre ``boxes``
    (its convex hull if they fall apart), over the altitude band of the samples ``alt`` (metres)."""
    geom = shapely.union_all(shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]))
    if geom.geom_type != "Polygon":
        geom = shapely.convex_hull(geom)
    lo_alt, hi_alt = altitude_band(alt, altitude_margin_m)
    return OperationalVolume(departure + lo, departure + hi, shapely.Polygon(geom.exterior), lo_alt, hi_alt)


# --- DryVR as published (Fan et al., CAV 2017): a global discrepancy learnt from the traces ----------

DRYVR_EPS = 1e-10  # floor of the sensitivities before the logarithm (and of initial distances)


@dataclass(frozen=True, eq=False)
class DryVRSegment:
    """The reachtube of one initial set (one Monte-Carlo chunk).

    ``center`` (T, 3): the centre trace's (x m, y m, speed m/s) at the chunk's samples; ``radii`` (3,):
    the initial set's radii per dimension (largest distance of an initial state from the centre
    trace's); ``log_env`` (T, 3): the learnt piecewise-linear upper envelope of the log sensitivities
    (so the discrepancy is ``beta_d(t) = radii[d] exp(log_env[t, d])``, piecewise exponential);
    ``df`` (T, 3): ``beta`` itself, the half-widths of the tube around the centre trace.
    """

    rows: np.ndarray
    center: np.ndarray
    radii: np.ndarray
    log_env: np.ndarray
    df: np.ndarray


def _upper_envelope(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The upper convex hull of the points (t, y), evaluated at ``t`` (t sorted, strictly increasing).

    Piecewise linear and concave, on or above every point: DryVR's piecewise-exponential global
    discrepancy in log space ("PWGlobal").
    """
    hull: list[int] = []
    for i in range(len(t)):
        while len(hull) >= 2:
            a, b = hull[-2], hull[-1]
            # drop b if it lies on or below the chord a -> i
            if (y[b] - y[a]) * (t[i] - t[a]) <= (y[i] - y[a]) * (t[b] - t[a]):
                hull.pop()
            else:
                break
        hull.append(i)
    return np.interp(t, t[hull], y[hull])


def dryvr_segment(rows: np.ndarray, states: np.ndarray, tau: np.ndarray) -> DryVRSegment:
    """Learn the global discrepancy of one initial set and bloat its centre trace (DryVR, per dimension).

    ``states`` (T, n, 3): the n traces (x, y, speed) sampled at ``tau`` (s since the chunk's start).
    The initial set is the box of the traces' initial states; the centre trace is the one whose initial
    state is nearest (normalised Chebyshev distance) to the box centre. For every pair of traces (i, j)
    and dimension d the sensitivity is ``|x_i(t)[d] - x_j(t)[d]| / r_d`` over their normalised initial
    (Chebyshev) distance ``max_e |x_i(0)[e] - x_j(0)[e]| / r_e``; its maximum over pairs at each sample
    is enveloped, in log space, by the upper convex hull (with the point (0, 0): the tube starts as the
    initial set), and the tube's half-width is ``beta_d(t) = r_d exp(env_d(t))``. Every training trace
    starts within normalised distance 1 of the centre's, so the tube contains every training trace.
    """
    x0 = states[0]
    lo, hi = x0.min(axis=0), x0.max(axis=0)
    mid = (lo + hi) / 2.0
    half = np.where(hi - lo > 0, (hi - lo) / 2.0, 1.0)
    c = int(np.argmin(np.abs((x0 - mid) / half).max(axis=1)))
    radii = np.abs(x0 - x0[c]).max(axis=0)
    norm = np.where(radii > 0, radii, 1.0)
    n = states.shape[1]
    i, j = np.triu_indices(n, 1)
    d0 = np.maximum(np.abs((x0[i] - x0[j]) / norm).max(axis=1), DRYVR_EPS)  # (pairs,)
    sens = np.abs(states[:, i, :] - states[:, j, :]) / norm / d0[None, :, None]  # (T, pairs, 3)
    y = np.log(np.maximum(sens.max(axis=1), DRYVR_EPS))  # (T, 3)
    y[0] = np.maximum(y[0], 0.0)  # the tube holds the initial set at t = 0
    env = np.column_stack([_upper_envelope(tau, y[:, d]) for d in range(y.shape[1])])
    df = radii[None, :] * np.exp(env)
    return DryVRSegment(rows, states[:, c, :], radii, env, df)


def dryvr_segments(traces: Traces) -> list[DryVRSegment]:
    """One :class:`DryVRSegment` per chunk: the initial set is the chunk's first sample.

    The chunk's first sample (1 s after its re-injection) is the initial set; the teleport at the
    boundary is no motion and is not swept. Traces are the aircraft flying then (x, y, true
    airspeed); an aircraft that
    arrives during the chunk stays on its parked position (a real end state). A chunk with fewer than
    two such aircraft falls back to the bounding box of its positions (zero-width tube).
    """
    out = []
    for c in np.unique(traces.chunk):
        rows = np.flatnonzero(traces.chunk == c)  # the boundary sample closes the previous chunk
        start = traces.flying[rows[0]]
        who = np.flatnonzero(start)
        if len(who) < 2:
            continue
        states = np.stack([traces.x[rows][:, who], traces.y[rows][:, who], traces.tas[rows][:, who]], axis=-1)
        out.append(dryvr_segment(rows, states, traces.t[rows] - traces.t[rows[0]]))
    return out


def dryvr_contract(
    traces: Traces, departure: float, window_s: float = 60.0, altitude_margin_m: float = 5.0
) -> tuple[Contract, list[DryVRSegment]]:
    """DryVR reachtube OVs with the ellipse OVs' windows: per interval between consecutive samples the
    box ``[min, max]`` of ``centre +- beta`` at both ends (x, y), per window the union of its boxes."""
    segs = dryvr_segments(traces)
    boxes: dict[int, list[np.ndarray]] = {}
    for s in segs:
        ends = np.column_stack([s.center[:, :2] - s.df[:, :2], s.center[:, :2] + s.df[:, :2]])
        boxes.setdefault(int(s.rows[0]), []).append(ends[0])
        for r, box in zip(s.rows[1:], _consecutive_hulls(ends), strict=True):
            boxes.setdefault(int(r), []).append(box)
    ovs = []
    for lo, hi, sel in _windows(traces.t, window_s):
        mine = [b for r in sel for b in boxes.get(int(r), [])]
        if len(sel) and mine:
            ovs.append(_box_volume(np.array(mine), traces.alt[sel], departure, lo, hi, altitude_margin_m))
    return Contract(tuple(ovs)), segs
