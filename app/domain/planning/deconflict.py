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

from app.domain.airspace import NoFlyZone
from app.domain.footprint_edges import ring_edges
from app.domain.layers import FlightBands
from app.domain.occupancy import Obstacle4D, ObstacleArrays, OccupancyIndex
from app.domain.occupancy_grid import SpaceTimeGrid
from app.domain.planning.leg_screen import screen_pairs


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
        self._fixed = []  # (columns, required distance, owners by row, edges)
        for arr, d in fixed:
            kept = arr.take(np.nonzero(self._alt_ok(arr))[0])
            who = np.array([o.owner for o in kept.obstacles], dtype=object)
            self._fixed.append((kept, d, who, ring_edges(kept.geoms)))
        # the compiled screen's arguments: envelope, the layers' rule (endpoints, squared reach, bands)
        self._env = np.array(self.alt if self.alt is not None else (-math.inf, math.inf), dtype=float)
        if layers is not None:
            self._ends = np.array([layers.origin, layers.destination], dtype=float)
            reach = float(layers.vicinity_m + layers.slack_m + self.sep)
            self._near_r2 = reach * reach
            self._band_table = np.array([*layers.vicinity, *layers.cruise], dtype=float)
        else:
            self._ends, self._near_r2, self._band_table = np.zeros((2, 2)), 0.0, np.zeros(4)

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
        occupancy only in the pairs its space-time grid returns. Both screens are one compiled pass
        over the pairs (:func:`~app.domain.planning.leg_screen.screen_pairs`).
        """
        p = np.ascontiguousarray(np.asarray(p, dtype=float).reshape(-1, 2))
        q = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(-1, 2))
        m = len(p)
        w0 = np.ascontiguousarray(np.broadcast_to(np.asarray(w0, dtype=float), (m,)))
        w1 = np.ascontiguousarray(np.broadcast_to(np.asarray(w1, dtype=float), (m,)))
        valid = np.ones(m, dtype=bool)
        delta = np.zeros(m)
        if m == 0:
            return valid, delta
        near = np.full(m, -1, dtype=np.int8)  # the layers' rule per connection, once known
        for arr, req, who, edges in self._fixed:
            if not len(arr):
                continue
            ii = np.repeat(np.arange(m, dtype=np.int64), len(arr))
            jj = np.tile(np.arange(len(arr), dtype=np.int64), m)
            self._screen(p, q, w0, w1, ii, jj, arr, edges, req, False, near, valid, delta, who, owners)
        if self.occupancy is not None and len(self.occupancy.grid):
            grid = self.occupancy.grid
            ii, rr = grid.pairs(np.minimum(p, q), np.maximum(p, q), w0, w1, self.sep)
            if len(ii):
                e = grid.edge_store
                self._screen(
                    p, q, w0, w1, ii, rr, grid, (e.start, e.count, e.edges), self.sep,
                    self.alt is not None, near, valid, delta, grid.owners, owners,
                )  # fmt: skip
        return valid, delta

    def _screen(
        self,
        p: np.ndarray,
        q: np.ndarray,
        w0: np.ndarray,
        w1: np.ndarray,
        ii: np.ndarray,
        jj: np.ndarray,
        cols: ObstacleArrays | SpaceTimeGrid,
        edges: tuple[np.ndarray, np.ndarray, np.ndarray],
        req: float,
        use_env: bool,
        near: np.ndarray,
        valid: np.ndarray,
        delta: np.ndarray,
        who: np.ndarray,
        owners: list | None,
    ) -> None:
        """The pairs (connection ii[k], obstacle jj[k] of ``cols``) through the compiled screen."""
        bad = np.zeros(len(ii), dtype=bool)
        n_bad = screen_pairs(
            p, q, w0, w1, ii, jj,
            cols.t0, cols.t1, cols.alt_lo, cols.alt_hi, cols.bounds, edges[0], edges[1], edges[2],
            cols.gauss, cols.mean, cols.icov, cols.reach,
            float(req), self._env, use_env, self.layers is not None, near, self._ends, self._near_r2,
            self._band_table, self.with_delta, valid, delta, bad,
        )  # fmt: skip
        if n_bad and owners is not None:
            owners.extend(who[jj[bad]].tolist())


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
