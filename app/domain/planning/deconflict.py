"""Time-aware connection checks against 4D obstacles (paper section IV-C), local metres, POSIX seconds.

A connection p -> q flown during its ETA window [w0, w1] (earliest departure from p at cruise + u,
latest arrival at q at cruise - u) is *invalid* when it intersects, or passes closer than the required
distance to, the footprint of an obstacle whose time range overlaps [w0, w1] and whose altitude band
overlaps ours. The required distance is ``separation_m`` for other aircraft's volumes and the clearance
for temporary NFZs.

The probabilistic term (equations 4-5): delta(p, q) = max over the time-overlapping obstacles that carry
a Gaussian (mean m, covariance S) of exp(-0.5 * min_t d_M(p + t (q - p), m)^2), the density along the
connection normalised by its peak value. So delta is in [0, 1] (1 when the connection passes through
the mean) and beta * delta is in metres. Normalising by the peak (instead of using the raw pdf, whose
scale depends on the covariance's determinant) makes beta independent of the volume size.

With altitude layers (``layers``, :mod:`app.domain.layers`) each connection has its own band: the
vicinity band when it passes within vicinity + slack + separation of the flight's origin or destination
(so the zero-length checks at the endpoints, origin occupied at departure and the destination's arrival
windows, use it too), else the cruise layer; these bands compare with the obstacles' as open intervals
(adjacent layers touch and do not overlap).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import shapely

from app.domain.airspace import NoFlyZone
from app.domain.layers import FlightBands
from app.domain.occupancy import Obstacle4D, ObstacleArrays, OccupancyIndex
from app.domain.occupancy_grid import SpaceTimeGrid


class TimeChecker:
    """Checks batches of connections against an occupancy index and time-windowed NFZs."""

    def __init__(
        self,
        occupancy: OccupancyIndex | None,
        nfz_obstacles: Sequence[Obstacle4D],
        separation_m: float,
        clearance_m: float,
        altitude_band: tuple[float, float] | None,
        with_delta: bool,
        layers: FlightBands | None = None,
    ) -> None:
        self.occupancy = occupancy if occupancy is not None and len(occupancy) else None
        self.sep = float(separation_m)
        self.clear = float(clearance_m)
        self.layers = layers  # per connection: the vicinity band near the endpoints, else the cruise one
        self.alt = layers.envelope if layers is not None else altitude_band
        self.with_delta = with_delta
        fixed: list[tuple[ObstacleArrays, float]] = []
        if nfz_obstacles:
            fixed.append((ObstacleArrays.build(nfz_obstacles), self.clear))
        if self.occupancy is not None and self.occupancy.long_obstacles():
            fixed.append((ObstacleArrays.build(self.occupancy.long_obstacles()), self.sep))
        self._fixed = []  # (columns, required distance, owners by row)
        for arr, d in fixed:
            kept = arr.take(np.nonzero(self._alt_ok(arr))[0])
            self._fixed.append((kept, d, np.array([o.owner for o in kept.obstacles], dtype=object)))

    @property
    def empty(self) -> bool:
        return self.occupancy is None and not self._fixed

    def _alt_ok(self, arr: ObstacleArrays) -> np.ndarray:
        if self.alt is None:
            return np.ones(len(arr), dtype=bool)
        return (arr.alt_lo <= self.alt[1]) & (self.alt[0] <= arr.alt_hi)

    def check(
        self, p: np.ndarray, q: np.ndarray, w0: np.ndarray, w1: np.ndarray, owners: list | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(valid (m,), delta (m,)) for connections p[i] -> q[i] flown within [w0[i], w1[i]].

        With ``owners`` a list, the owners of blocking obstacles are appended to it. The few fixed
        obstacles (time-windowed NFZs, unbinned ones) are screened against every connection; the binned
        occupancy only in the pairs its space-time grid returns (the same screens, fewer candidates).
        """
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        m = len(p)
        w0 = np.broadcast_to(np.asarray(w0, dtype=float), (m,))
        w1 = np.broadcast_to(np.asarray(w1, dtype=float), (m,))
        valid = np.ones(m, dtype=bool)
        delta = np.zeros(m)
        if m == 0:
            return valid, delta
        lo = np.minimum(p, q)
        hi = np.maximum(p, q)
        bands: tuple[np.ndarray, np.ndarray] | None = None  # computed when first needed
        for arr, req, who in self._fixed:
            if not len(arr):
                continue
            ii, jj = np.nonzero((arr.t0[None] <= w1[:, None]) & (w0[:, None] <= arr.t1[None]))
            if self.layers is not None and len(ii):
                bands = self._bands(p, q) if bands is None else bands
                ii, jj = _in_bands(ii, jj, arr.alt_lo, arr.alt_hi, bands)
            _screen(p, q, lo, hi, ii, jj, arr, who, req, valid, delta, owners, self.with_delta)
        if self.occupancy is not None and len(self.occupancy.grid):
            grid = self.occupancy.grid
            ii, rr = grid.pairs(lo, hi, w0, w1, self.sep)
            keep = (grid.t0[rr] <= w1[ii]) & (w0[ii] <= grid.t1[rr])
            if self.alt is not None:
                keep &= (grid.alt_lo[rr] <= self.alt[1]) & (self.alt[0] <= grid.alt_hi[rr])
            ii, rr = ii[keep], rr[keep]
            if self.layers is not None and len(ii):
                bands = self._bands(p, q) if bands is None else bands
                ii, rr = _in_bands(ii, rr, grid.alt_lo, grid.alt_hi, bands)
            sep = self.sep
            wd = self.with_delta
            _screen(p, q, lo, hi, ii, rr, grid, grid.owners, sep, valid, delta, owners, wd)
        return valid, delta

    def _bands(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower (m,), upper (m,)) altitude band of each connection by the layers' vicinity rule
        (a connection within vicinity + slack + separation of an endpoint: the vicinity band)."""
        assert self.layers is not None
        near = self.layers.segments_near(p, q, pad_m=self.sep)
        (vlo, vhi), (clo, chi) = self.layers.vicinity, self.layers.cruise
        return np.where(near, vlo, clo), np.where(near, vhi, chi)


def _in_bands(
    ii: np.ndarray,
    jj: np.ndarray,
    alt_lo: np.ndarray,
    alt_hi: np.ndarray,
    bands: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The (connection ii[k], obstacle jj[k]) pairs whose altitude bands overlap as open intervals
    (adjacent layers touch and do not overlap)."""
    keep = (alt_lo[jj] < bands[1][ii]) & (bands[0][ii] < alt_hi[jj])
    return ii[keep], jj[keep]


def _screen(
    p: np.ndarray,
    q: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    ii: np.ndarray,
    jj: np.ndarray,
    cols: ObstacleArrays | SpaceTimeGrid,
    who: np.ndarray,
    req: float,
    valid: np.ndarray,
    delta: np.ndarray,
    owners: list | None,
    with_delta: bool,
) -> None:
    """Screen the (connection ii[k], obstacle jj[k]) pairs that overlap in time and altitude: a
    connection is invalid when it passes within ``req`` metres of the footprint (bounding boxes first,
    then the exact distance); ``delta`` is raised to the peak-normalised density of the Gaussians within
    their 6-sigma reach. ``cols``: the obstacles' columns, ``who`` their owners (by row)."""
    if not len(ii):
        return
    b = cols.bounds[jj]
    near = (
        (lo[ii, 0] - req <= b[:, 2])
        & (hi[ii, 0] + req >= b[:, 0])
        & (lo[ii, 1] - req <= b[:, 3])
        & (hi[ii, 1] + req >= b[:, 1])
    )
    ni, nj = ii[near], jj[near]
    if len(ni):
        d = shapely.distance(shapely.linestrings(np.stack([p[ni], q[ni]], axis=1)), cols.geoms[nj])
        bad = (d < req) | (d <= 0.0)
        if bad.any():
            valid[ni[bad]] = False
            if owners is not None:
                owners.extend(who[nj[bad]].tolist())
    if with_delta:
        g = cols.gauss[jj]
        if g.any():
            gi, gj = ii[g], jj[g]
            r, mu = cols.reach[gj], cols.mean[gj]
            g2 = (
                (lo[gi, 0] - r <= mu[:, 0])
                & (hi[gi, 0] + r >= mu[:, 0])
                & (lo[gi, 1] - r <= mu[:, 1])
                & (hi[gi, 1] + r >= mu[:, 1])
            )
            gi, gj = gi[g2], gj[g2]
            if len(gi):
                dens = peak_normalised_density(p[gi], q[gi], cols.mean[gj], cols.icov[gj])
                np.maximum.at(delta, gi, dens)


def peak_normalised_density(p: np.ndarray, q: np.ndarray, mean: np.ndarray, icov: np.ndarray) -> np.ndarray:
    """max over t in [0, 1] of exp(-0.5 * Mahalanobis^2(p + t (q - p))) for rows of segments/Gaussians."""
    a = p - mean  # (k, 2)
    d = q - p
    sd = np.einsum("kij,kj->ki", icov, d)
    dsd = np.einsum("ki,ki->k", d, sd)
    asd = np.einsum("ki,ki->k", a, sd)
    t = np.where(dsd > 0, -asd / np.where(dsd > 0, dsd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    x = a + t[:, None] * d
    m2 = np.einsum("ki,kij,kj->k", x, icov, x)
    return np.exp(-0.5 * np.maximum(m2, 0.0))


def is_full_static(zone: NoFlyZone) -> bool:
    """A static NFZ without altitude band: part of the planner's static geometry."""
    return zone.is_static and zone.altitude_lower_m is None and zone.altitude_upper_m is None


def nfz_obstacles(nfzs: Iterable[NoFlyZone], time_from: float = -math.inf) -> list[Obstacle4D]:
    """NFZs with a time window or an altitude band as 4D obstacles; missing bounds mean unbounded."""
    out = []
    for z in nfzs:
        if is_full_static(z):
            continue
        t1 = math.inf if z.time_end is None else z.time_end
        if t1 < time_from:
            continue
        out.append(
            Obstacle4D(
                owner=f"nfz:{z.id}",
                footprint=z.polygon,
                time_start=-math.inf if z.time_start is None else z.time_start,
                time_end=t1,
                altitude_lower_m=-math.inf if z.altitude_lower_m is None else z.altitude_lower_m,
                altitude_upper_m=math.inf if z.altitude_upper_m is None else z.altitude_upper_m,
            )
        )
    return out
