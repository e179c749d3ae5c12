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
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence

import numpy as np
import shapely

from app.domain.airspace import NoFlyZone
from app.domain.occupancy import Obstacle4D, ObstacleArrays, OccupancyIndex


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
    ) -> None:
        self.occupancy = occupancy if occupancy is not None and len(occupancy) else None
        self.sep = float(separation_m)
        self.clear = float(clearance_m)
        self.alt = altitude_band
        self.with_delta = with_delta
        fixed: list[tuple[ObstacleArrays, float]] = []
        if nfz_obstacles:
            fixed.append((ObstacleArrays.build(nfz_obstacles), self.clear))
        if self.occupancy is not None and self.occupancy.long_obstacles():
            fixed.append((ObstacleArrays.build(self.occupancy.long_obstacles()), self.sep))
        self._fixed = [(arr.take(np.nonzero(self._alt_ok(arr))[0]), d) for arr, d in fixed]
        self._windows: dict[tuple[int, ...], ObstacleArrays] = {}

    @property
    def empty(self) -> bool:
        return self.occupancy is None and not self._fixed

    def _sets(self, t0: float, t1: float) -> Iterator[tuple[ObstacleArrays, float]]:
        yield from self._fixed
        if self.occupancy is not None:
            bins = tuple(self.occupancy.bins_of(t0, t1))
            if not bins:
                return
            arr = self._windows.get(bins)
            if arr is None:  # the bins' obstacles, de-duplicated and altitude-filtered, once per bin range
                entries = [self.occupancy.bin_entries(b) for b in bins]
                ids = np.concatenate([np.asarray(e[0], dtype=np.int64) for e in entries])
                both = ObstacleArrays.concat([e[1] for e in entries])
                _, first = np.unique(ids, return_index=True)
                keep = np.sort(first)
                keep = keep[self._alt_ok(both)[keep]]
                arr = both.take(keep)
                self._windows[bins] = arr
            yield arr, self.sep

    def _alt_ok(self, arr: ObstacleArrays) -> np.ndarray:
        if self.alt is None:
            return np.ones(len(arr), dtype=bool)
        return (arr.alt_lo <= self.alt[1]) & (self.alt[0] <= arr.alt_hi)

    def check(
        self, p: np.ndarray, q: np.ndarray, w0: np.ndarray, w1: np.ndarray, owners: list | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(valid (m,), delta (m,)) for connections p[i] -> q[i] flown within [w0[i], w1[i]].

        With ``owners`` a list, the owners of blocking obstacles are appended to it.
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
        lines = None
        for arr, req in self._sets(float(w0.min()), float(w1.max())):
            if not len(arr):
                continue
            timeok = (arr.t0[None] <= w1[:, None]) & (w0[:, None] <= arr.t1[None])
            if not timeok.any():
                continue
            b = arr.bounds
            near = (
                timeok
                & (lo[:, None, 0] - req <= b[None, :, 2])
                & (hi[:, None, 0] + req >= b[None, :, 0])
                & (lo[:, None, 1] - req <= b[None, :, 3])
                & (hi[:, None, 1] + req >= b[None, :, 1])
            )
            ii, jj = np.nonzero(near)
            if len(ii):
                if lines is None:
                    lines = shapely.linestrings(np.stack([p, q], axis=1))
                d = shapely.distance(lines[ii], arr.geoms[jj])
                bad = (d < req) | (d <= 0.0)
                if bad.any():
                    valid[ii[bad]] = False
                    if owners is not None:
                        owners.extend(arr.obstacles[j].owner for j in jj[bad])
            if self.with_delta and arr.gauss.any():
                g = timeok & arr.gauss[None]
                r = arr.reach
                g &= (
                    (lo[:, None, 0] - r[None] <= arr.mean[None, :, 0])
                    & (hi[:, None, 0] + r[None] >= arr.mean[None, :, 0])
                    & (lo[:, None, 1] - r[None] <= arr.mean[None, :, 1])
                    & (hi[:, None, 1] + r[None] >= arr.mean[None, :, 1])
                )
                ii, jj = np.nonzero(g)
                if len(ii):
                    dens = peak_normalised_density(p[ii], q[ii], arr.mean[jj], arr.icov[jj])
                    np.maximum.at(delta, ii, dens)
        return valid, delta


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
