"""The planner's view of everyone else: a time-binned index of 4D obstacles (local metres, POSIX s).

An :class:`Obstacle4D` is a footprint polygon with a time range and an altitude band, optionally with the
Gaussian of the aircraft position (for the probabilistic term of the paper's equations 4-5). Sources:
committed contracts (one obstacle per OV), provisional reservations of planned routes, temporary
constraints and foreign intents. The :class:`OccupancyIndex` files each obstacle under every time bin
of length ``bin_s`` (the paper's t_d) its time range touches (with an STRtree per bin, built lazily, for
:meth:`OccupancyIndex.query_geometry`), and in a :class:`~app.domain.occupancy_grid.SpaceTimeGrid` of
column arrays (bounds, times, altitudes, Gaussians), which the planner's time checks query: their cost
follows the obstacles near a leg, not the size of the index.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import substring

from app.domain.occupancy_grid import SpaceTimeGrid
from app.domain.volumes import Contract

if TYPE_CHECKING:  # (the planner imports this module: no import at run time)
    from app.domain.layers import FlightBands
    from app.domain.planning.route import Route

MAX_BINS_PER_OBSTACLE = 10_000  # longer (or unbounded) obstacles are kept in an always-checked list


@dataclass(frozen=True)
class Obstacle4D:
    """A footprint (local metres) occupied from ``time_start`` to ``time_end`` (POSIX s) between two
    altitudes (metres). ``mean`` / ``cov`` (metres, m^2): the Gaussian of the aircraft position, if known."""

    owner: str
    footprint: Polygon
    time_start: float
    time_end: float
    altitude_lower_m: float = -math.inf
    altitude_upper_m: float = math.inf
    mean: tuple[float, float] | None = None
    cov: tuple[tuple[float, float], tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if not self.time_end >= self.time_start:
            raise ValueError(f"obstacle of {self.owner!r}: time_end before time_start")
        if not self.altitude_upper_m >= self.altitude_lower_m:
            raise ValueError(f"obstacle of {self.owner!r}: altitude_upper_m below altitude_lower_m")
        if self.footprint.is_empty:
            raise ValueError(f"obstacle of {self.owner!r}: empty footprint")

    def overlaps(self, t0: float, t1: float, altitude_band: tuple[float, float] | None = None) -> bool:
        """Time ranges overlap (closed intervals) and, if given, the altitude bands overlap."""
        if not (self.time_start <= t1 and t0 <= self.time_end):
            return False
        if altitude_band is None:
            return True
        return self.altitude_lower_m <= altitude_band[1] and altitude_band[0] <= self.altitude_upper_m


@dataclass(frozen=True, eq=False)
class ObstacleArrays:
    """Column arrays over a set of obstacles, for vectorised screening.

    ``bounds`` (k, 4) minx, miny, maxx, maxy; ``gauss`` (k,) whether a Gaussian is known; ``mean`` (k, 2);
    ``icov`` (k, 2, 2) inverse covariance (zeros without Gaussian); ``reach`` (k,) 6-sigma radius (m).
    """

    obstacles: tuple[Obstacle4D, ...]
    geoms: np.ndarray
    bounds: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    alt_lo: np.ndarray
    alt_hi: np.ndarray
    gauss: np.ndarray
    mean: np.ndarray
    icov: np.ndarray
    reach: np.ndarray

    def __len__(self) -> int:
        return len(self.obstacles)

    def take(self, idx: np.ndarray) -> ObstacleArrays:
        """The rows ``idx`` (integer array) as a new column set."""
        idx = np.asarray(idx, dtype=np.int64)
        columns = {name: getattr(self, name)[idx] for name in _ARRAY_COLUMNS}
        return ObstacleArrays(obstacles=tuple(self.obstacles[i] for i in idx), **columns)

    @staticmethod
    def concat(parts: Sequence[ObstacleArrays]) -> ObstacleArrays:
        """Rows of all ``parts`` in order (no de-duplication)."""
        if len(parts) == 1:
            return parts[0]
        if not parts:
            return ObstacleArrays.build([])
        columns = {name: np.concatenate([getattr(p, name) for p in parts]) for name in _ARRAY_COLUMNS}
        return ObstacleArrays(obstacles=tuple(o for p in parts for o in p.obstacles), **columns)

    @staticmethod
    def build(obstacles: Sequence[Obstacle4D]) -> ObstacleArrays:
        obs = tuple(obstacles)
        k = len(obs)
        geoms = np.array([o.footprint for o in obs], dtype=object) if k else np.zeros(0, dtype=object)
        bounds = shapely.bounds(geoms).reshape(-1, 4) if k else np.zeros((0, 4))
        mean = np.zeros((k, 2))
        icov = np.zeros((k, 2, 2))
        reach = np.zeros(k)
        gauss = np.zeros(k, dtype=bool)
        for i, o in enumerate(obs):
            if o.mean is not None and o.cov is not None:
                cov = np.asarray(o.cov, dtype=float)
                try:
                    inv = np.linalg.inv(cov)
                except np.linalg.LinAlgError:
                    continue
                gauss[i] = True
                mean[i] = o.mean
                icov[i] = inv
                reach[i] = 6.0 * math.sqrt(max(float(np.linalg.eigvalsh(cov).max()), 0.0))
        return ObstacleArrays(
            obstacles=obs,
            geoms=geoms,
            bounds=bounds,
            t0=np.array([o.time_start for o in obs], dtype=float),
            t1=np.array([o.time_end for o in obs], dtype=float),
            alt_lo=np.array([o.altitude_lower_m for o in obs], dtype=float),
            alt_hi=np.array([o.altitude_upper_m for o in obs], dtype=float),
            gauss=gauss,
            mean=mean,
            icov=icov,
            reach=reach,
        )


#: The per-row array columns of :class:`ObstacleArrays` (all its fields but ``obstacles``).
_ARRAY_COLUMNS = tuple(f.name for f in fields(ObstacleArrays) if f.name != "obstacles")


class OccupancyIndex:
    """Time-binned index of :class:`Obstacle4D` grouped by owner. Not thread-safe."""

    def __init__(self, bin_s: float = 60.0, cell_m: float = 500.0) -> None:
        if not bin_s > 0:
            raise ValueError("bin_s must be > 0")
        self.bin_s = float(bin_s)
        self._obs: dict[int, Obstacle4D] = {}
        self._by_owner: dict[str, list[int]] = {}
        self._bins: dict[int, set[int]] = {}
        self._long: set[int] = set()
        self._next = 0
        self._trees: dict[int, tuple[list[int], shapely.STRtree]] = {}
        self.grid = SpaceTimeGrid(self.bin_s, cell_m)  # the binned obstacles, for the planner's checks
        self._rows: dict[str, list[int]] = {}  # owner -> its rows in the grid
        self.version = 0

    # ------------------------------------------------------------------ mutation
    def _bin_range(self, t0: float, t1: float) -> range | None:
        if not (math.isfinite(t0) and math.isfinite(t1)):
            return None
        b0, b1 = math.floor(t0 / self.bin_s), math.floor(t1 / self.bin_s)
        if b1 - b0 + 1 > MAX_BINS_PER_OBSTACLE:
            return None
        return range(b0, b1 + 1)

    def add(self, owner: str, obstacles: Iterable[Obstacle4D]) -> None:
        """Set the obstacles of ``owner`` (replacing any it had)."""
        new = list(obstacles)
        self.remove(owner)
        ids = []
        binned = []
        for o in new:
            oid = self._next
            self._next += 1
            self._obs[oid] = o
            ids.append(oid)
            rng = self._bin_range(o.time_start, o.time_end)
            if rng is None:
                self._long.add(oid)
                self._trees.clear()
                continue
            binned.append(o)
            for b in rng:
                self._bins.setdefault(b, set()).add(oid)
                self._trees.pop(b, None)
        if ids:
            self._by_owner[owner] = ids
        if binned:
            self._rows[owner] = self.grid.insert(ObstacleArrays.build(binned))
        self.version += 1

    def remove(self, owner: str) -> None:
        """Drop every obstacle of ``owner`` (no error if it has none)."""
        ids = self._by_owner.pop(owner, None)
        if not ids:
            return
        self.grid.delete(self._rows.pop(owner, []))
        for oid in ids:
            o = self._obs.pop(oid)
            if oid in self._long:
                self._long.discard(oid)
                self._trees.clear()
                continue
            for b in self._bin_range(o.time_start, o.time_end) or ():
                members = self._bins.get(b)
                if members is not None:
                    members.discard(oid)
                    if not members:
                        del self._bins[b]
                self._trees.pop(b, None)
        self.version += 1

    def clear(self) -> None:
        for owner in list(self._by_owner):
            self.remove(owner)

    # ------------------------------------------------------------------ inspection
    def owners(self) -> set[str]:
        return set(self._by_owner)

    def __len__(self) -> int:
        return len(self._obs)

    def obstacles(self, owner: str | None = None) -> list[Obstacle4D]:
        if owner is None:
            return list(self._obs.values())
        return [self._obs[i] for i in self._by_owner.get(owner, ())]

    # ------------------------------------------------------------------ queries
    def _ids_in(self, t0: float, t1: float) -> set[int]:
        if math.isfinite(t0) and math.isfinite(t1) and (t1 - t0) / self.bin_s < 4 * len(self._bins) + 8:
            ids: set[int] = set(self._long)
            for b in range(math.floor(t0 / self.bin_s), math.floor(t1 / self.bin_s) + 1):
                ids |= self._bins.get(b, set())
            return ids
        return set(self._obs)

    def query(
        self, t0: float, t1: float, altitude_band: tuple[float, float] | None = None
    ) -> list[Obstacle4D]:
        """Obstacles whose time range overlaps [t0, t1] and whose altitude band overlaps ``altitude_band``."""
        return [
            self._obs[i] for i in sorted(self._ids_in(t0, t1)) if self._obs[i].overlaps(t0, t1, altitude_band)
        ]

    def query_geometry(
        self,
        geom: BaseGeometry,
        t0: float,
        t1: float,
        distance_m: float = 0.0,
        altitude_band: tuple[float, float] | None = None,
    ) -> list[Obstacle4D]:
        """Obstacles overlapping [t0, t1] (and the altitude band) whose footprint lies within
        ``distance_m`` of ``geom`` (intersecting when 0). Uses one STRtree per time bin."""
        found: set[int] = set()
        bins: Iterable[int]
        if math.isfinite(t0) and math.isfinite(t1):
            bins = range(math.floor(t0 / self.bin_s), math.floor(t1 / self.bin_s) + 1)
            if len(bins) > 4 * len(self._bins) + 8:
                bins = sorted(self._bins)
        else:
            bins = sorted(self._bins)
        for b in bins:
            if b not in self._bins:
                continue
            ids, tree = self._tree(b)
            hits = (
                tree.query(geom, predicate="dwithin", distance=distance_m)
                if distance_m > 0
                else tree.query(geom, predicate="intersects")
            )
            found.update(ids[int(i)] for i in hits)
        for oid in self._long:
            o = self._obs[oid]
            if (
                shapely.dwithin(o.footprint, geom, distance_m)
                if distance_m > 0
                else o.footprint.intersects(geom)
            ):
                found.add(oid)
        return [self._obs[i] for i in sorted(found) if self._obs[i].overlaps(t0, t1, altitude_band)]

    def _tree(self, b: int) -> tuple[list[int], shapely.STRtree]:
        cached = self._trees.get(b)
        if cached is None:
            ids = sorted(self._bins[b])
            cached = (ids, shapely.STRtree([self._obs[i].footprint for i in ids]))
            self._trees[b] = cached
        return cached

    def bins_of(self, t0: float, t1: float) -> list[int]:
        """The non-empty bins touched by [t0, t1] (finite times)."""
        return [
            b for b in range(math.floor(t0 / self.bin_s), math.floor(t1 / self.bin_s) + 1) if b in self._bins
        ]

    def long_obstacles(self) -> list[Obstacle4D]:
        """Obstacles too long (or unbounded) to bin; always checked."""
        return [self._obs[i] for i in sorted(self._long)]


# ---------------------------------------------------------------------- converters
def obstacles_from_contract(owner: str, contract: Contract) -> list[Obstacle4D]:
    """One obstacle per OV: its footprint, time range, altitude band and the Gaussian (mean, covariance) of
    the ellipse sampled nearest the middle of the OV's window (none if the OV has no ellipses)."""
    out = []
    for ov in contract.ovs:
        mean = cov = None
        if ov.ellipses:
            mid = 0.5 * (ov.time_start + ov.time_end)
            e = min(ov.ellipses, key=lambda el: abs(el.t - mid))
            mean = (float(e.mean[0]), float(e.mean[1]))
            c = np.asarray(e.cov, dtype=float)
            cov = ((float(c[0, 0]), float(c[0, 1])), (float(c[1, 0]), float(c[1, 1])))
        out.append(
            Obstacle4D(
                owner=owner,
                footprint=ov.footprint,
                time_start=float(ov.time_start),
                time_end=float(ov.time_end),
                altitude_lower_m=float(ov.altitude_lower_m),
                altitude_upper_m=float(ov.altitude_upper_m),
                mean=mean,
                cov=cov,
            )
        )
    return out


def reservation_obstacles(
    owner: str,
    route: Route,
    width_m: float,
    altitude_band: tuple[float, float] | None,
    window_s: float = 60.0,
    margin_s: float = 0.0,
    arrival_tail_s: float = 0.0,
    layers: FlightBands | None = None,
) -> list[Obstacle4D]:
    """The provisional corridor of a planned route (a :class:`~app.domain.planning.Route`).

    For each window [T_k, T_(k+1)] (T_k = departure + k window_s, the last one ending at the latest
    arrival), widened by ``margin_s`` on both sides: the part of the route the aircraft can be on during
    the widened window (between the least progress at its start and the most at its end,
    :meth:`Route.progress_bounds`), buffered by ``width_m`` metres. The windows run on until
    ``arrival_tail_s`` after the latest arrival. ``altitude_band`` None means all altitudes.
    This is the corridor the planner's windowed check (:mod:`app.domain.planning.timing`) keeps clear
    of other volumes.

    With ``layers`` (:mod:`app.domain.layers`) a window's route part is cut at the waypoints into the
    sub-legs the windowed check checked one by one, and each run of consecutive sub-legs of one kind
    (vicinity or cruise, by :meth:`FlightBands.segments_near` with ``width_m``) is one piece in its
    band: exactly the band each sub-leg was kept clear in.
    """
    if not width_m > 0 or not window_s > 0:
        raise ValueError("width_m and window_s must be > 0")
    if not (margin_s >= 0 and arrival_tail_s >= 0):
        raise ValueError("margin_s and arrival_tail_s must be >= 0")
    wp = np.asarray(route.waypoints, dtype=float)
    line = LineString(wp) if len(wp) >= 2 else LineString([wp[0], wp[0]])
    total = float(route.length_m)
    dep = float(route.departure)
    end = float(route.eta_late[-1])
    lo_alt, hi_alt = altitude_band if altitude_band is not None else (-math.inf, math.inf)

    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))]) if len(wp) > 1 else None

    def one(t0: float, t1: float, s_min: float, s_max: float, band: tuple[float, float]) -> Obstacle4D:
        geom = substring(line, s_min, s_max) if s_max > s_min else line.interpolate(s_min)
        return Obstacle4D(
            owner=owner,
            footprint=geom.buffer(width_m),
            time_start=t0,
            time_end=t1,
            altitude_lower_m=band[0],
            altitude_upper_m=band[1],
        )

    def piece(t0: float, t1: float, s_min: float, s_max: float) -> list[Obstacle4D]:
        s_min, s_max = max(0.0, min(s_min, total)), max(0.0, min(s_max, total))
        if layers is None:
            return [one(t0, t1, s_min, s_max, (lo_alt, hi_alt))]
        runs = _layer_runs(line, cum, s_min, s_max, layers, width_m)
        return [one(t0, t1, a, b, layers.band_for(near)) for a, b, near in runs]

    out: list[Obstacle4D] = []
    t = dep
    stop = end + arrival_tail_s
    while t < stop or not out:
        t_end = min(t + window_s, stop) if stop > dep else dep + window_s
        s_min = float(route.progress_bounds(t - margin_s)[0]) if len(wp) > 1 else 0.0  # least, at the start
        s_max = float(route.progress_bounds(t_end + margin_s)[1]) if len(wp) > 1 else 0.0  # most, at the end
        out.extend(piece(t - margin_s, t_end + margin_s, s_min, s_max))
        t += window_s
        if t >= stop:
            break
    return out


def _layer_runs(
    line: LineString,
    cum: np.ndarray | None,
    s_min: float,
    s_max: float,
    layers: FlightBands,
    width_m: float,
) -> list[tuple[float, float, bool]]:
    """(start, end, vicinity?) route distances (metres) of the runs of consecutive sub-legs of one kind
    in [s_min, s_max]; the sub-legs are the legs' parts in that range (the windowed check's pieces)."""
    if cum is None or s_max <= s_min:
        pt = np.array(line.interpolate(s_min).coords[0], dtype=float)[None]
        return [(s_min, s_max, bool(layers.segments_near(pt, pt, width_m)[0]))]
    cuts = [s_min, *[float(c) for c in cum[1:-1] if s_min < c < s_max], s_max]
    a = np.array([line.interpolate(c).coords[0] for c in cuts], dtype=float)
    near = layers.segments_near(a[:-1], a[1:], width_m)
    runs: list[tuple[float, float, bool]] = []
    for i, n in enumerate(near.tolist()):
        if runs and runs[-1][2] == n:
            runs[-1] = (runs[-1][0], cuts[i + 1], n)
        else:
            runs.append((cuts[i], cuts[i + 1], n))
    return runs
