"""The Monte-Carlo plan of section V-A and the :class:`Simulator` port.

This module holds the plan's data (settings, jobs, fleet states, traces) and the port; the functions
named below (:func:`reinject`, :func:`resample`, :func:`draw_speeds`, :func:`schedule_speeds`, the
initial fleet) are in :mod:`app.domain.contracts.reinjection`.

Frames and units: positions are in the airspace's local frame (metres, x east, y north); times are
seconds since the route's departure; speeds are true airspeeds in m/s; altitudes in metres.

Run structure (the paper's section V-A)
---------------------------------------
``N`` aircraft start uniformly in a disc of radius ``initial_radius_m`` around the first waypoint,
heading for waypoint 1, each with its own speed (``speed_mode="paper"``: uniform 13-17 m/s;
``"cruise"``: uniform in cruise +- ``speed_spread_mps``). The fleet flies for ``chunk_s`` (t_d); the
state is sampled every ``sample_s``. At each chunk end new uncertainty is injected: the fleet is
replaced by a fresh one, **spawned in proportion to the active-waypoint distribution** (the paper's
(25, 71, 4) example) by :func:`reinject`, and the simulation continues until every aircraft has passed
the last waypoint.

Re-injection rule (exact)
~~~~~~~~~~~~~~~~~~~~~~~~~
Let ``c_w`` be the number of flying aircraft whose active waypoint is ``w`` (and ``c_arr`` those that
have arrived). For ``n_new`` new aircraft the counts are allocated by largest remainder,
``m_w = floor(n_new c_w / N) (+1 for the largest fractional parts)``; with ``n_new == N`` (the
default) ``m_w == c_w`` exactly. The ``m_w`` new aircraft of group ``w`` are spawned uniformly in a disc
of radius ``reinjection_radius_m`` (default 15 m) around the centroid of group ``w`` and fly towards
``w``. **Schedule anchor** (``schedule_anchor``; None, the default, means on in ``cruise`` speed mode
and off in ``paper`` mode, which keeps the paper's rule): at the chunk boundary ``t_k`` (seconds
since departure) every spawn is moved along its leg by ``delta = s_nom(t_k) - mean_i s_i`` metres,
where ``s_nom(t) = cruise_speed_mps * t`` is the planner's nominal schedule (its ETA profile: constant
cruise speed along the polyline) and ``s_i = D_{w-1} + (p_i - P_{w-1}) . u_w`` is the along-route
progress of aircraft ``i`` before re-injection (``D_{w-1}`` the route distance of waypoint ``w-1``,
``u_w`` the unit vector of leg ``w-1 -> w``, not clipped). So the new fleet's mean progress equals the
schedule (to within the clipping below) and the fleet represents a 4D-conformant operator: its
along-track bias cannot accumulate from chunk to chunk (BlueSky integrates positions on a 6371-km
sphere: at 39 deg N an aircraft covers 0.24 % more true distance than its airspeed says eastbound and
0.16 % less northbound, up to ~2 m per minute at 15 m/s; re-centring on the drifting centroid carried
that, and the random walk of the centroid, along). The anchor is skipped (``delta = 0``) once an
aircraft has arrived or when ``s_nom(t_k)`` is past the route's end. Then each spawn's along-track
coordinate on the leg ``w-1 -> w`` is clipped to ``[0, L_w - 1 m]`` so that no one starts beyond its
waypoint. Each gets a fresh speed
draw. Arrived aircraft stay arrived (parked on the last waypoint). Speeds (:func:`draw_speeds`) and
disc positions (``_disc``) are drawn by stratified sampling, so the centroid follows the mean speed
and small groups cover their disc. With ``schedule_anchor=False`` the groups are re-centred on their
own centroids only (the paper's rule).

Why: the re-injected disc is the position uncertainty (navigation and flight-technical error) at each
chunk boundary, and the anchor is the schedule re-synchronisation. Speed uncertainty
spreads the fleet *along track* by up to (v_max - v_min) t_d = 240 m within a 60-s chunk, which gives
the ellipses their length; without re-centring that spread would grow with flight time (4 m/s x 800 s
= 3.2 km) and no 60-s volume could be tight. *Cross-track* BlueSky's direct-to guidance makes the
spread shrink towards each waypoint, so the width of the volumes is set by the re-injected disc: its
radius is the main width (and area) knob. The departure disc (``initial_radius_m`` = 30 m, the
paper's) only shapes the first chunk.

The fleet flies the planned polyline itself (:meth:`SimulationJob.from_route` drops only repeated and
collinear points, within 0.5 m): the operator flies the published route, corner arcs of ~10-m legs
included, and merging those legs into their midpoints moved the long legs' end points by up to 12 m
sideways, which left aircraft flying the published route at the edge of the volumes.

Turns (``turn_radius_m``): the planner's corner arcs around no-fly zones have the airspace's clearance
radius (50 m on the DC map: 10-m legs turning 11 degrees each). BlueSky banks 25 degrees by default, a
turn radius of v^2 / (g tan 25 deg): 49 m at 15 m/s, 197 m at 30 m/s. At 30 m/s its fly-by guidance
cut those arcs by up to 100 m cross-track and the fleet itself left the 54-m reservation corridor by
up to 46 m (no fit could have kept its contract inside). With ``turn_radius_m`` set, the fleet banks
as much as a turn of that radius needs at its fastest speed (64 degrees at 30 m/s for 45 m), so it
flies the published route's arcs as the route says; a real aircraft would slow down for such a turn
instead, which the along-track tolerance and the schedule anchor absorb.

Other re-injection rules (``reinjection``): ``"resample"`` (:func:`resample`) keeps the fleet's own
distribution: every aircraft keeps its state and its speed, jittered in the re-injection disc, so the
fleet spreads along track as a freely flying one does (the sound contract mode); ``"none"`` is
continuous flight: no re-injection and no teleport. A continuous fleet may keep its schedule
(``schedule_keeping_tau_s``, :func:`schedule_speeds`): every sample its speed command is its own speed
plus the along-track error against cruise x t over tau. The contract's accuracy fleet is such a
continuous fleet of the contract's flight model (``app.domain.contracts.accuracy.continuous_settings``).
:meth:`MonteCarloSettings.for_accuracy` (same rules, another seed, added noise) is the earlier,
weaker test and is no longer what contracts report. A run ends at the sample where its last aircraft
passes the last waypoint.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from app.domain.bounds import above, at_least
from app.domain.geo import LocalFrame

SPEED_MODES = ("paper", "cruise")
REINJECTION_MODES = ("groups", "resample", "none")
PAPER_SPEED_RANGE_MPS = (13.0, 17.0)
DEFAULT_BANK_RAD = float(np.radians(25.0))  # BlueSky's default bank angle
G0_MPS2 = 9.80665
ARRIVED = -1  # active-waypoint marker of an aircraft that has passed the last waypoint


class SimulationError(ValueError):
    """Invalid Monte-Carlo input (route, settings)."""


@dataclass(frozen=True)
class Wind:
    """A uniform wind: the direction it blows *from* (degrees true) and its speed (m/s)."""

    from_deg: float
    speed_mps: float

    def vector(self) -> tuple[float, float]:
        """(east, north) wind velocity in m/s (the air moves *towards* from_deg + 180)."""
        th = np.radians(self.from_deg)
        return float(-self.speed_mps * np.sin(th)), float(-self.speed_mps * np.cos(th))


@dataclass(frozen=True)
class MonteCarloSettings:
    """Parameters of one Monte-Carlo contract simulation (metres, seconds, m/s)."""

    aircraft: int = 100
    aircraft_type: str = "AMZN"
    initial_radius_m: float = 30.0
    speed_mode: str = "paper"  # "paper": uniform 13-17 m/s; "cruise": cruise +- speed_spread_mps
    speed_spread_mps: float = 1.0
    altitude_m: float = 120.0
    chunk_s: float = 60.0  # t_d
    sample_s: float = 1.0
    simdt_s: float = 0.5
    seed: int = 0
    wind: Wind | None = None
    turbulence: bool = False
    position_noise_m: float = 0.0  # added Gaussian noise on spawn positions (accuracy fleet)
    speed_noise_mps: float = 0.0  # added Gaussian noise on spawn speeds (accuracy fleet)
    max_duration_s: float | None = None  # default: long enough for the slowest aircraft plus 3 chunks
    reinjection_radius_m: float = 15.0  # position-uncertainty disc at each chunk boundary
    schedule_anchor: bool | None = None  # mean progress = cruise x t; None: in cruise mode (docstring)
    # "groups": the paper's rule (group centroids); "resample": every aircraft keeps its own state and
    # speed, jittered in the re-injection disc; "none": continuous flight (no re-injection, no teleport).
    reinjection: str = "groups"
    speed_range_mps: tuple[float, float] | None = None  # overrides speed_mode's range when given
    stratified: bool = True  # stratified speed and disc draws; False: plain iid draws
    # Continuous flight with schedule keeping: every sample the speed command is the aircraft's own
    # speed + clip((cruise x t - progress) / tau, +-schedule_max_mps). None: free flight.
    schedule_keeping_tau_s: float | None = None
    schedule_max_mps: float = 2.0
    # Turns no wider than this (m): every aircraft banks max(BlueSky's 25 deg, atan(v^2 / (g r))) at the
    # job's fastest speed v, so the fleet follows the route's corner arcs at any cruise speed (the
    # module docstring: turns). None: BlueSky's 25-deg default (the paper's fleets).
    turn_radius_m: float | None = None

    @property
    def anchored(self) -> bool:
        """Whether re-injections are anchored on the schedule (see ``schedule_anchor``)."""
        return self.speed_mode == "cruise" if self.schedule_anchor is None else bool(self.schedule_anchor)

    def __post_init__(self) -> None:
        problems = at_least(self, 2, "aircraft")
        if self.speed_mode not in SPEED_MODES:
            problems.append(f"speed_mode must be one of {SPEED_MODES}")
        if self.reinjection not in REINJECTION_MODES:
            problems.append(f"reinjection must be one of {REINJECTION_MODES}")
        if self.speed_range_mps is not None:
            lo, hi = self.speed_range_mps
            if not (np.isfinite(lo) and np.isfinite(hi) and 0.5 <= lo <= hi):
                problems.append("speed_range_mps must be (lo, hi) with 0.5 <= lo <= hi")
        if self.turn_radius_m is not None and not (
            np.isfinite(self.turn_radius_m) and self.turn_radius_m > 0
        ):
            problems.append("turn_radius_m must be > 0")
        if self.schedule_keeping_tau_s is not None and not self.schedule_keeping_tau_s > 0:
            problems.append("schedule_keeping_tau_s must be > 0")
        problems += at_least(
            self,
            0,
            "schedule_max_mps",
            "initial_radius_m",
            "reinjection_radius_m",
            "speed_spread_mps",
            "position_noise_m",
            "speed_noise_mps",
        )
        problems += above(self, 0, "chunk_s", "sample_s", "simdt_s")
        if (
            self.sample_s < self.simdt_s
            or abs(self.sample_s / self.simdt_s - round(self.sample_s / self.simdt_s)) > 1e-9
        ):
            problems.append("sample_s must be a whole multiple of simdt_s")
        if abs(self.chunk_s / self.sample_s - round(self.chunk_s / self.sample_s)) > 1e-9:
            problems.append("chunk_s must be a whole multiple of sample_s")
        if not np.isfinite(self.altitude_m):
            problems.append("altitude_m must be finite")
        if problems:
            raise SimulationError("; ".join(problems))

    def speed_bounds(self, cruise_speed_mps: float) -> tuple[float, float]:
        """(low, high) of the uniform speed distribution in m/s."""
        if self.speed_range_mps is not None:
            return float(self.speed_range_mps[0]), float(self.speed_range_mps[1])
        if self.speed_mode == "paper":
            return PAPER_SPEED_RANGE_MPS
        return max(0.5, cruise_speed_mps - self.speed_spread_mps), cruise_speed_mps + self.speed_spread_mps

    def for_accuracy(self, position_noise_m: float = 1.0, speed_noise_mps: float = 0.2) -> MonteCarloSettings:
        """The settings of the accuracy fleet: an independent seed and added uncertainty."""
        return replace(
            self,
            seed=(self.seed * 7919 + 104_729) % (2**63),
            position_noise_m=self.position_noise_m + position_noise_m,
            speed_noise_mps=self.speed_noise_mps + speed_noise_mps,
        )


class RouteLike(Protocol):
    """What the Monte-Carlo needs of a route: local-metre waypoints, departure (POSIX s), cruise speed."""

    @property
    def waypoints(self) -> np.ndarray: ...

    @property
    def departure(self) -> float: ...

    @property
    def cruise_speed_mps(self) -> float: ...


def clean_waypoints(xy: np.ndarray, tol_m: float = 0.5, min_leg_m: float = 20.0) -> np.ndarray:
    """A local (n, 2) polyline made fit for BlueSky's fly-by guidance.

    Drops repeated points and interior points collinear within ``tol_m``, and merges legs shorter than
    ``min_leg_m`` (planner artefacts around obstacle corners): two interior end points become their
    midpoint (a shift of at most ``min_leg_m / 2``); a short first or last leg loses its interior end.
    Such legs are shorter than a turn and make BlueSky aircraft swerve by tens of metres.
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        raise SimulationError("route waypoints must be finite")
    keep = [pts[0]]
    for p in pts[1:]:
        if np.hypot(*(p - keep[-1])) > 1e-6:
            keep.append(p)
    pts = np.array(keep)
    if len(pts) < 2:
        raise SimulationError("a route needs at least two distinct waypoints")
    pts = _merge_short_legs(pts, min_leg_m)
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, b, c = out[-1], pts[i], pts[i + 1]
        ac = c - a
        lac = np.hypot(*ac)
        off = abs(ac[0] * (b - a)[1] - ac[1] * (b - a)[0]) / lac if lac > 0 else np.hypot(*(b - a))
        # Keep b unless it lies on the segment a-c within tolerance.
        proj = float(np.dot(b - a, ac) / lac) if lac > 0 else -1.0
        if off > tol_m or not (0.0 <= proj <= lac):
            out.append(b)
    out.append(pts[-1])
    return np.array(out)


def _merge_short_legs(xy: np.ndarray, min_leg_m: float) -> np.ndarray:
    pts = [np.asarray(p, dtype=float) for p in xy]
    changed = True
    while changed and len(pts) > 2:
        changed = False
        for i in range(len(pts) - 1):
            if np.hypot(*(pts[i + 1] - pts[i])) >= min_leg_m:
                continue
            if i == 0:
                del pts[1]
            elif i + 1 == len(pts) - 1:
                del pts[i]
            else:
                pts[i : i + 2] = [(pts[i] + pts[i + 1]) / 2.0]
            changed = True
            break
    return np.array(pts)


@dataclass(frozen=True, eq=False)
class SimulationJob:
    """One Monte-Carlo fleet to fly: a polyline in local metres (and WGS84 for the simulator)."""

    waypoints_xy: np.ndarray  # (n, 2) local metres, cleaned
    waypoints_lonlat: np.ndarray  # (n, 2) WGS84 degrees
    frame: LocalFrame
    settings: MonteCarloSettings
    cruise_speed_mps: float
    leg_u: np.ndarray = field(init=False, repr=False)  # (n-1, 2) unit vectors of legs w-1 -> w
    leg_len: np.ndarray = field(init=False, repr=False)  # (n-1,) metres
    wp_dist: np.ndarray = field(init=False, repr=False)  # (n,) route distance of each waypoint, metres

    def __post_init__(self) -> None:
        d = np.diff(self.waypoints_xy, axis=0)
        length = np.hypot(d[:, 0], d[:, 1])
        object.__setattr__(self, "leg_len", length)
        object.__setattr__(self, "leg_u", d / length[:, None])
        object.__setattr__(self, "wp_dist", np.concatenate([[0.0], np.cumsum(length)]))

    @classmethod
    def from_route(cls, route: RouteLike, frame: LocalFrame, settings: MonteCarloSettings) -> SimulationJob:
        # The published polyline as flown (no short-leg merging: see the module docstring).
        xy = clean_waypoints(np.asarray(route.waypoints, dtype=float), min_leg_m=0.0)
        cruise = float(route.cruise_speed_mps)
        if not (np.isfinite(cruise) and cruise > 0):
            raise SimulationError("cruise_speed_mps must be > 0")
        lon, lat = frame.to_wgs84(xy[:, 0], xy[:, 1])
        return cls(xy, np.column_stack([lon, lat]), frame, settings, cruise)

    @property
    def n_waypoints(self) -> int:
        return len(self.waypoints_xy)

    @property
    def length_m(self) -> float:
        return float(self.leg_len.sum())

    def progress(self, xy: np.ndarray, active: np.ndarray) -> np.ndarray:
        """Along-route progress (m) of positions ``xy`` (k, 2) flying to ``active`` (k,); arrived: length.

        ``D_{w-1} + (p - P_{w-1}) . u_w`` on the active leg, not clipped (negative behind the origin).
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        active = np.asarray(active, dtype=np.int64)
        out = np.full(len(active), self.length_m)
        fly = active != ARRIVED
        leg = active[fly] - 1
        rel = xy[fly] - self.waypoints_xy[leg]
        out[fly] = self.wp_dist[leg] + np.einsum("ij,ij->i", rel, self.leg_u[leg])
        return out

    def bank_rad(self, default_rad: float = DEFAULT_BANK_RAD) -> float:
        """The fleet's bank angle (radians): ``default_rad``, or more where the settings' ``turn_radius_m``
        needs it at the job's fastest speed (``atan(v^2 / (g r))``, below 80 degrees)."""
        r = self.settings.turn_radius_m
        if r is None:
            return float(default_rad)
        s = self.settings
        v = s.speed_bounds(self.cruise_speed_mps)[1] + 3.0 * s.speed_noise_mps
        if s.schedule_keeping_tau_s is not None:
            v += s.schedule_max_mps
        return float(max(default_rad, min(np.radians(80.0), np.arctan(v * v / (G0_MPS2 * r)))))

    def schedule_m(self, t_s: float) -> float:
        """The planner's nominal progress (m) at ``t_s`` seconds after departure: cruise x t."""
        return self.cruise_speed_mps * float(t_s)

    def duration_limit_s(self) -> float:
        """Simulated time after which the run stops even if some aircraft have not arrived."""
        if self.settings.max_duration_s is not None:
            return float(self.settings.max_duration_s)
        lo, _ = self.settings.speed_bounds(self.cruise_speed_mps)
        lo = max(0.5, lo - 3.0 * self.settings.speed_noise_mps)
        return self.length_m / lo + 3.0 * self.settings.chunk_s

    def to_lonlat(self, xy: np.ndarray) -> np.ndarray:
        lon, lat = self.frame.to_wgs84(xy[:, 0], xy[:, 1])
        return np.column_stack([np.atleast_1d(lon), np.atleast_1d(lat)])

    def to_local(self, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
        x, y = self.frame.to_local(lon, lat)
        return np.column_stack([np.atleast_1d(x), np.atleast_1d(y)])


@dataclass(frozen=True, eq=False)
class FleetState:
    """The fleet at a chunk boundary: positions (N, 2) local metres, active waypoint (N,) and speed (N,).

    ``active[i]`` is the index into the job's waypoints the aircraft is flying to (1..n-1), or
    :data:`ARRIVED`.
    """

    xy: np.ndarray
    active: np.ndarray
    speed: np.ndarray

    @property
    def size(self) -> int:
        return len(self.active)


@dataclass(frozen=True, eq=False)
class Traces:
    """Sampled states S_t^N (equation 6) of one job; arrays are (T, N), times (T,) s after departure.

    ``x``/``y`` local metres, ``alt`` metres, ``active`` active-waypoint index (:data:`ARRIVED` once
    arrived; arrived aircraft are parked on the last waypoint), ``tas`` m/s, ``chunk`` (T,) the chunk
    each sample belongs to (the boundary sample t_k closes chunk k-1), ``cohort`` the re-injection
    group each aircraft was spawned in for that chunk.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    alt: np.ndarray
    active: np.ndarray
    tas: np.ndarray
    chunk: np.ndarray
    cohort: np.ndarray | None = None  # (T, N) active waypoint at the aircraft's spawn (its group)

    @property
    def flying(self) -> np.ndarray:
        return self.active != ARRIVED

    def points(self, k: int) -> np.ndarray:
        """(N, 2) local positions at sample k."""
        return np.column_stack([self.x[k], self.y[k]])


@runtime_checkable
class Simulator(Protocol):
    """Port: flies Monte-Carlo jobs and returns their sampled traces.

    ``simulate`` returns one Traces per job, in order; ``simulate_iter`` yields ``(job index, traces)``
    as each job finishes (any order), so that callers can fit while the rest is still flying.
    """

    def simulate(self, jobs: Sequence[SimulationJob]) -> list[Traces]: ...

    def simulate_iter(self, jobs: Sequence[SimulationJob]) -> Iterator[tuple[int, Traces]]: ...
