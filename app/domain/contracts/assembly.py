"""Contract assembly: Monte-Carlo traces -> ellipses -> operational volumes; the accuracy test.

Frames and units: local metres inside, POSIX seconds for times, metres for altitudes.

An OV covers one window ``[departure + k w, departure + (k + 1) w]`` (``w = window_s``, default 60 s;
the last window ends at the last sample). Its ellipses are those of the samples in the window (the
boundary samples belong to both neighbours). Its footprint is the union, over consecutive samples,
of the convex hull of the two circumscribed ellipse polygons: it contains every ellipse of the window
and the straight sweep between consecutive samples (where the aircraft are between two 1-s samples).
In chunks whose fleet was re-injected as several groups (a chunk boundary while the fleet straddled
a waypoint: bimodal along track), each group also gets its own ellipses (:func:`fit_cohorts`), swept
and added the same way. Windows in which aircraft arrive also hold the destination pad (a disc of the
re-injection radius around the last waypoint). At **bends** (a sample whose fleet ellipse had to be
bloated past ``SPLIT_Z_RATIO`` times the normal-theory radius: the fleet is curved around a turn or split
at a waypoint, and one ellipse of that banana reaches far beyond it, up to 150 m off the route) the
fleet's ellipse is replaced by the ellipses of its halves along the major axis, halved again while
still bloated (at most ``MAX_SPLIT_DEPTH`` times), when their areas add up to less (:func:`fit_pieces`);
each is fitted like the fleet's (a half of fewer than ``min_fit_points`` by the stated rule: to all its
points, containing every one). Any group with a validation set (more than ``min_fit_points`` aircraft)
can bloat, so any such group is split, and so is a bloated cohort ellipse (:func:`fit_cohorts`): a
thin fleet (1-2 m wide after direct-to guidance) bent by a 30-degree turn bloated one ellipse to
z = 8-14, 3-4 times its length, 40-90 m ahead of or behind every aircraft along the route. The sweep
then takes the convex hull of *all* the polygons of two consecutive samples. Its altitude band is the
sampled altitude range plus a margin, and its time range is widened by ``time_margin_s`` (2 s) on both
sides, so that neighbouring OVs overlap: an aircraft a second or two off the fleet's schedule at a
window boundary is still inside a valid OV.

Every contract carries the flight model it was generated for (:class:`~app.domain.flight.model.FlightModel`,
:func:`declared_model`). The accuracy test flies an independent fleet of **that model, continuously**
(:func:`continuous_settings`: another seed, plain draws, one speed per aircraft for the whole flight,
no re-injection, no teleport, schedule keeping only if the model assumes it) and reports the share of
its 1-s positions, while flying, that lie inside a valid OV: one whose time range contains the sample
time, whose altitude band contains the altitude and whose footprint contains the position. Positions
after the contract's end count as outside. (The Monte-Carlo's own re-injections are how the contract
is *made*; they are not what the accuracy fleet flies.)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Concatenate, ParamSpec

import numpy as np
import shapely

from app.domain.contracts.fitting import (
    EllipseFit,
    FitSettings,
    altitude_band,
    base_z,
    fit_ellipse,
    fit_ellipses,
)
from app.domain.contracts.simulation import (
    ARRIVED,
    MonteCarloSettings,
    RouteLike,
    SimulationJob,
    Simulator,
    Traces,
)
from app.domain.flight.model import FlightModel
from app.domain.geo import LocalFrame
from app.domain.volumes import Contract, Ellipse, OperationalVolume

DEFAULT_ALONG_TRACK_TOLERANCE_M = 30.0  # schedule keeping: the service's PLANNING_ALONG_TRACK_TOLERANCE_M
POLYGON_VERTICES = 16  # circumscribed: +1 % area over 32, half the union time
SPLIT_Z_RATIO = FitSettings.split_z_ratio  # default: a fleet ellipse with z above this x base z is split
MAX_SPLIT_DEPTH = FitSettings.max_split_depth  # default: at most 4 pieces per sample
ACCURACY_SCHEDULE_TAU_S = 10.0  # the accuracy fleet's schedule keeper (when the model assumes one)


@dataclass(frozen=True)
class ContractResult:
    """A contract and how it was made: ``seconds`` = {"simulate", "fit", "total"}; accuracy in [0, 1]."""

    contract: Contract
    seconds: dict[str, float]
    accuracy: float | None
    fits: tuple[EllipseFit, ...] = ()
    traces: Traces | None = None
    accuracy_traces: Traces | None = None


def declared_model(
    settings: MonteCarloSettings,
    cruise_speed_mps: float,
    window_s: float,
    fit_settings: FitSettings,
    name: str | None = None,
    along_track_tolerance_m: float | None = None,
) -> FlightModel:
    """The flight model a Monte-Carlo of ``settings`` stands for (the contract's promise).

    Speeds: the settings' range for this cruise speed; take-off disc: ``initial_radius_m``; schedule
    keeping when the re-injections are anchored on the schedule (``settings.anchored``), with
    ``along_track_tolerance_m`` (default :data:`DEFAULT_ALONG_TRACK_TOLERANCE_M`); altitude band: the
    flown altitude +- the fit's altitude margin (metres W84).
    """
    lo, hi = settings.speed_bounds(cruise_speed_mps)
    keep = settings.anchored
    tol = (along_track_tolerance_m or DEFAULT_ALONG_TRACK_TOLERANCE_M) if keep else None
    return FlightModel(
        name=name or settings.speed_mode,
        speed_mode="uniform",
        nominal_speed_mps=float(cruise_speed_mps),
        speed_min_mps=float(lo),
        speed_max_mps=float(hi),
        initial_radius_m=float(settings.initial_radius_m),
        schedule_keeping=keep,
        along_track_tolerance_m=tol,
        altitude_lower_m=float(settings.altitude_m - fit_settings.altitude_margin_m),
        altitude_upper_m=float(settings.altitude_m + fit_settings.altitude_margin_m),
        inclusion=float(fit_settings.inclusion),
        window_s=float(window_s),
    )


def fit_samples(traces: Traces, departure: float, settings: FitSettings, seed: int) -> list[EllipseFit]:
    """One ellipse per time sample (POSIX time departure + t), seeded random splits.

    Samples where some aircraft have arrived are fitted to the flying aircraft only (parked ones sit on
    one point and would shrink the ellipse of the others); with none flying, to the parked ones.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0x5EED]))
    points = np.stack([traces.x, traces.y], axis=-1)
    times = departure + traces.t
    flying = traces.flying
    mixed = ~flying.all(axis=1) & flying.any(axis=1)
    fits = fit_ellipses(times, points, rng, settings)
    for k in np.flatnonzero(mixed):
        fits[k] = fit_ellipse(float(times[k]), points[k, flying[k]], rng, settings)
    return fits


def _splittable(n: int, settings: FitSettings) -> bool:
    """Whether a group of ``n`` aircraft can be halved at a bend: only a fit with a validation set (more
    than ``min_fit_points`` points) is bloated; halves too small for one are fitted to all their points."""
    return n > settings.min_fit_points


def _split_fit(
    t: float,
    pts: np.ndarray,
    rng: np.random.Generator,
    settings: FitSettings,
    depth: int,
    fit: EllipseFit | None = None,
) -> list[EllipseFit]:
    """The ellipses of ``pts`` (n, 2) metres at ``t``: ``fit`` (fitted here when None), or while it is
    bloated the pieces of its halves along its major axis, down to ``max_split_depth``."""
    fit = fit_ellipse(t, pts, rng, settings) if fit is None else fit
    limit = settings.split_z_ratio * base_z(settings.inclusion)
    if depth >= settings.max_split_depth or fit.ellipse.z <= limit or not _splittable(len(pts), settings):
        return [fit]
    axis = np.array([np.cos(fit.rotation_rad), np.sin(fit.rotation_rad)])
    order = np.argsort(pts @ axis, kind="stable")
    half = len(pts) // 2
    return _split_fit(t, pts[order[:half]], rng, settings, depth + 1) + _split_fit(
        t, pts[order[half:]], rng, settings, depth + 1
    )


def fit_pieces(
    traces: Traces, departure: float, fits: Sequence[EllipseFit], settings: FitSettings, seed: int
) -> dict[int, tuple[EllipseFit, ...]]:
    """Sample index -> the ellipses replacing a bloated fleet ellipse there (module docstring: bends).

    Only flying aircraft are split; a sample keeps its fleet ellipse unless the pieces' areas add up
    to less than its area.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xB3D5]))
    out: dict[int, tuple[EllipseFit, ...]] = {}
    for k, f in enumerate(fits):
        fly = traces.flying[k]
        pieces = _unbend(f, np.column_stack([traces.x[k, fly], traces.y[k, fly]]), rng, settings)
        if pieces is not None:
            out[k] = pieces
    return out


def _unbend(
    fit: EllipseFit, pts: np.ndarray, rng: np.random.Generator, settings: FitSettings
) -> tuple[EllipseFit, ...] | None:
    """The pieces replacing ``fit``, the ellipse of the (n, 2) positions ``pts`` (metres), when it is
    bloated past the split ratio and its pieces' areas add up to less; else None."""
    limit = settings.split_z_ratio * base_z(settings.inclusion)
    if fit.ellipse.z <= limit or not _splittable(len(pts), settings):
        return None
    pieces = _split_fit(fit.ellipse.t, pts, rng, settings, 0, fit)  # halves along its own axis
    if len(pieces) > 1 and sum(p.ellipse.area() for p in pieces) < fit.ellipse.area():
        return tuple(pieces)
    return None


@dataclass(frozen=True, eq=False)
class CohortFits:
    """Ellipses of one re-injection group (cohort) over the samples ``rows`` of one chunk; ``pieces``:
    position in ``rows`` -> the ellipses replacing a bloated one there (module docstring: bends)."""

    rows: np.ndarray
    fits: tuple[EllipseFit, ...]
    pieces: Mapping[int, tuple[EllipseFit, ...]] = field(default_factory=dict)


def fit_cohorts(traces: Traces, departure: float, settings: FitSettings, seed: int) -> list[CohortFits]:
    """Per-cohort ellipses for every chunk whose fleet was re-injected as more than one group.

    When a chunk boundary falls while the fleet straddles a waypoint, the groups are spawned around
    their own centroids and the fleet is bimodal along track; one ellipse then puts a small group at
    its narrow tip. Each group's own ellipse (fitted like the fleet's; the stated rules for fewer than
    15 points) covers it, a bloated one replaced by pieces as the fleet's (:func:`fit_pieces`). Arrived
    aircraft are left out.
    """
    if traces.cohort is None:
        return []
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xC0407]))
    split_rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xC0B3D5]))
    out = []
    times = departure + traces.t
    for c in np.unique(traces.chunk):
        rows = np.flatnonzero(traces.chunk == c)
        labels = traces.cohort[rows[-1]]
        groups = [g for g in np.unique(labels) if g != ARRIVED]
        if len(groups) < 2:
            continue
        for g in groups:
            members = np.flatnonzero(labels == g)
            fly = traces.flying[np.ix_(rows, members)]
            pts = np.stack([traces.x[np.ix_(rows, members)], traces.y[np.ix_(rows, members)]], axis=-1)
            keep = fly.any(axis=1)
            if not keep.any():
                continue
            r = rows[keep]
            if fly[keep].all():
                fits = fit_ellipses(times[r], pts[keep], rng, settings)
            else:
                fits = [
                    fit_ellipse(float(times[rr]), pts[i][fly[i]], rng, settings)
                    for i, rr in zip(np.flatnonzero(keep), r, strict=True)
                ]
            pieces = {}
            for j, (i, f) in enumerate(zip(np.flatnonzero(keep), fits, strict=True)):
                split = _unbend(f, pts[i][fly[i]], split_rng, settings)
                if split is not None:
                    pieces[j] = split
            out.append(CohortFits(r, tuple(fits), pieces))
    return out


@dataclass(frozen=True, eq=False)
class GroupFit:
    """One progress group at one sample: its ellipse and the members' mean displacement (m) to the next
    sample (zero at the last), which the footprint sweeps it along."""

    k: int
    fit: EllipseFit
    shift: tuple[float, float]


def fit_progress_groups(
    traces: Traces, job: SimulationJob, departure: float, settings: FitSettings, seed: int, group_size: int
) -> list[GroupFit]:
    """Ellipses of the fleet cut into groups of ~``group_size`` aircraft by along-route progress.

    At each sample the flying aircraft are ranked by their progress along the route
    (:meth:`SimulationJob.progress`) and cut into ``max(1, n // group_size)`` runs of consecutive ranks,
    neighbours sharing their boundary aircraft; each run is fitted like the fleet (the stated fit,
    bloating included). A fleet strung out along a curved route (free flight: 4 m/s of speed spread
    string it out by 240 m a minute) is then covered by a chain of small ellipses that follows the
    route, instead of one ellipse (or a few halves) spanning its bends.
    """
    if group_size < 2:
        raise ValueError("group_size must be >= 2")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0x6A0F]))
    times = departure + traces.t
    pts = np.stack([traces.x, traces.y], axis=-1)
    flying = traces.flying
    n_all = pts.shape[1]
    out: list[GroupFit] = []
    full = np.flatnonzero(flying.all(axis=1))
    if len(full):
        prog = np.stack([job.progress(pts[k], traces.active[k]) for k in full])
        order = np.argsort(prog, axis=1, kind="stable")
        for lo, hi in _group_bounds(n_all, group_size):
            members = order[:, lo : hi + 1]  # (K, m)
            gp = np.take_along_axis(pts[full], members[:, :, None], axis=1)
            fits = fit_ellipses(times[full], gp, rng, settings)
            nxt = np.minimum(full + 1, len(traces.t) - 1)
            gq = np.take_along_axis(pts[nxt], members[:, :, None], axis=1)
            shift = (gq - gp).mean(axis=1)
            out += [
                GroupFit(int(k), f, (float(d[0]), float(d[1])))
                for k, f, d in zip(full, fits, shift, strict=True)
            ]
    for k in np.flatnonzero(~flying.all(axis=1)):
        fly = np.flatnonzero(flying[k]) if flying[k].any() else np.arange(n_all)
        prog = job.progress(pts[k, fly], traces.active[k, fly])
        ranked = fly[np.argsort(prog, kind="stable")]
        k_next = min(int(k) + 1, len(traces.t) - 1)
        for lo, hi in _group_bounds(len(ranked), group_size):
            m = ranked[lo : hi + 1]
            f = fit_ellipse(float(times[k]), pts[k, m], rng, settings)
            d = (pts[k_next, m] - pts[k, m]).mean(axis=0)
            out.append(GroupFit(int(k), f, (float(d[0]), float(d[1]))))
    out.sort(key=lambda g: g.k)
    return out


def _group_bounds(n: int, group_size: int) -> list[tuple[int, int]]:
    """Rank ranges [lo, hi] (inclusive) of ``max(1, n // group_size)`` runs; neighbours share hi/lo."""
    g = max(1, n // group_size)
    cuts = np.round(np.linspace(0, n - 1, g + 1)).astype(int)
    return [(int(cuts[i]), int(cuts[i + 1])) for i in range(g)]


def group_hulls(groups: Sequence[GroupFit]) -> np.ndarray:
    """Convex hull of each group's ellipse polygon and its copy moved by the group's shift."""
    verts = ellipse_vertices([g.fit.ellipse for g in groups])
    moved = verts + np.array([g.shift for g in groups])[:, None, :]
    return shapely.convex_hull(shapely.multipoints(np.concatenate([verts, moved], axis=1)))


def ellipse_vertices(ellipses: Sequence[Ellipse], n: int = POLYGON_VERTICES) -> np.ndarray:
    """(m, n, 2) vertices of polygons circumscribing each ellipse (local metres)."""
    means = np.array([e.mean for e in ellipses], dtype=float)
    covs = np.array([e.cov for e in ellipses], dtype=float)
    z = np.array([e.z for e in ellipses], dtype=float)
    evals, evecs = np.linalg.eigh(covs)
    radii = z[:, None] * np.sqrt(np.maximum(evals, 0.0)) / np.cos(np.pi / n)
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (n, 2)
    local = unit[None, :, :] * radii[:, None, :]  # (m, n, 2) in eigen axes
    return np.einsum("mij,mkj->mki", evecs, local) + means[:, None, :]


def sweep_hulls(vertices: np.ndarray) -> np.ndarray:
    """Convex hulls of consecutive ellipse polygons, (m, n, 2) vertices -> (max(m - 1, 1),) polygons.

    A sample's n vertices may hold several polygons (pieces): the hull is of all of them.
    """
    if len(vertices) == 1:
        return np.array([shapely.convex_hull(shapely.multipoints(vertices[0]))])
    pairs = np.concatenate([vertices[:-1], vertices[1:]], axis=1)  # (m-1, 2n, 2)
    return shapely.convex_hull(shapely.multipoints(pairs))


def _outline(hulls: Sequence[shapely.Geometry] | np.ndarray) -> shapely.Polygon:
    geom = shapely.union_all(np.asarray(hulls))
    if geom.geom_type != "Polygon":  # should not happen: consecutive hulls overlap
        geom = shapely.convex_hull(geom)
    return shapely.Polygon(geom.exterior)  # drop any tiny interior holes: the footprint stays conservative


def sweep_footprint(vertices: np.ndarray) -> shapely.Polygon:
    """Union over consecutive samples of the convex hull of their ellipse polygons; (m, n, 2) vertices."""
    return _outline(sweep_hulls(vertices))


def build_contract(
    traces: Traces,
    departure: float,
    fits: Sequence[EllipseFit],
    window_s: float,
    altitude_margin_m: float,
    time_margin_s: float = 0.0,
    cohorts: Sequence[CohortFits] = (),
    arrival: tuple[float, float, float] | None = None,
    pieces: Mapping[int, Sequence[EllipseFit]] | None = None,
    footprint_margin_m: float = 0.0,
    groups: Sequence[GroupFit] | None = None,
) -> Contract:
    """OVs per window from per-sample fits (see the module docstring).

    ``time_margin_s`` widens each OV's time range on both sides (never before the departure), so
    neighbouring OVs overlap by twice the margin: tolerance for schedule jitter at window boundaries.
    ``cohorts``: per-group ellipses, swept and added to the footprints and ellipses like the fleet's.
    ``arrival`` = (x, y, radius) in metres: the destination pad, a disc added to the footprint of every
    window in which aircraft arrive (the last flyers can overshoot the last waypoint by a few metres
    before they count as arrived, when the ellipse of the few still flying is small).
    ``pieces``: sample index -> ellipses that replace the fleet's there (:func:`fit_pieces`).
    ``footprint_margin_m``: each footprint is buffered by this (navigation error the fleet does not
    model, e.g. the step-phase wobble of a simulator on short legs).
    ``groups``: progress-group ellipses (:func:`fit_progress_groups`); when given they replace the
    fleet's ellipses and pieces: each is swept along its members' motion to the next sample.
    """
    if window_s <= 0:
        raise ValueError("window_s must be > 0")
    t = traces.t
    ellipses = [f.ellipse for f in fits]
    verts = ellipse_vertices(ellipses)
    ovs = []
    end = float(t[-1])
    k = 0
    while k * window_s < end or k == 0:
        lo, hi = k * window_s, min((k + 1) * window_s, end)
        sel = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
        k += 1
        if len(sel) == 0:
            continue
        extra: list[Ellipse] = []
        if groups is not None:
            mine = [g for g in groups if sel[0] <= g.k <= sel[-1]]
            hulls = [group_hulls(mine)] if mine else []
            extra = [g.fit.ellipse for g in mine]
        else:
            hulls = [sweep_hulls(_sample_vertices(verts, sel, pieces))]
        for block in cohorts:
            inwin = (t[block.rows] >= lo - 1e-9) & (t[block.rows] <= hi + 1e-9)
            if inwin.any():
                rows = np.flatnonzero(inwin)
                extra += _sample_ellipses([f.ellipse for f in block.fits], rows, block.pieces)
                cverts = ellipse_vertices([f.ellipse for f in block.fits])
                hulls.append(sweep_hulls(_sample_vertices(cverts, rows, block.pieces)))
        if arrival is not None and not traces.flying[sel].all():
            ax, ay, ar = arrival
            pad = Ellipse(t=float(t[sel[-1]]), mean=(ax, ay), cov=((ar * ar, 0.0), (0.0, ar * ar)), z=1.0)
            hulls.append(sweep_hulls(ellipse_vertices([pad])))
        footprint = _outline(np.concatenate(hulls))
        if footprint_margin_m > 0:  # 4 segments a quarter circle: >= 92 % of the margin everywhere
            footprint = _outline([footprint.buffer(footprint_margin_m, quad_segs=4)])
        alt_lo, alt_hi = altitude_band(traces.alt[sel], altitude_margin_m)
        ovs.append(
            OperationalVolume(
                time_start=departure + max(0.0, lo - time_margin_s),
                time_end=departure + hi + time_margin_s,
                footprint=footprint,
                altitude_lower_m=alt_lo,
                altitude_upper_m=alt_hi,
                ellipses=tuple(
                    sorted(
                        ([] if groups is not None else _sample_ellipses(ellipses, sel, pieces)) + extra,
                        key=lambda e: e.t,
                    )
                ),
            )
        )
        if hi >= end:
            break
    return Contract(tuple(ovs))


def _sample_vertices(
    verts: np.ndarray, sel: np.ndarray, pieces: Mapping[int, Sequence[EllipseFit]] | None
) -> np.ndarray:
    """(len(sel), p n, 2) vertices of the samples ``sel``: each sample's pieces (or its one ellipse),
    padded to the window's most pieces by repeating its first polygon (hulls are unchanged by it)."""
    if not pieces or not any(int(k) in pieces for k in sel):
        return verts[sel]
    per = [
        ellipse_vertices([f.ellipse for f in pieces[int(k)]]).reshape(-1, 2) if int(k) in pieces else verts[k]
        for k in sel
    ]
    width = max(len(v) for v in per)
    return np.stack([np.concatenate([v, np.resize(v, (width - len(v), 2))]) for v in per])


def _sample_ellipses(
    ellipses: Sequence[Ellipse], sel: np.ndarray, pieces: Mapping[int, Sequence[EllipseFit]] | None
) -> list[Ellipse]:
    out: list[Ellipse] = []
    for k in sel:
        if pieces and int(k) in pieces:
            out += [f.ellipse for f in pieces[int(k)]]
        else:
            out.append(ellipses[k])
    return out


def contract_accuracy(contract: Contract, traces: Traces, departure: float) -> float:
    """Share of the flying positions of ``traces`` that lie inside a valid OV for their time."""
    flying = traces.flying
    times = departure + traces.t
    inside = np.zeros(traces.x.shape, dtype=bool)
    for ov in contract.ovs:
        rows = np.flatnonzero((times >= ov.time_start - 1e-9) & (times <= ov.time_end + 1e-9))
        if len(rows) == 0:
            continue
        x, y, alt = traces.x[rows], traces.y[rows], traces.alt[rows]
        ok = (alt >= ov.altitude_lower_m) & (alt <= ov.altitude_upper_m)
        ok &= shapely.contains_xy(ov.footprint, x, y) | shapely.intersects_xy(ov.footprint.boundary, x, y)
        inside[rows] |= ok
    total = int(flying.sum())
    return float(inside[flying].sum() / total) if total else 1.0


def continuous_settings(
    model: FlightModel,
    settings: MonteCarloSettings,
    seed: int | None = None,
    aircraft: int | None = None,
    schedule_tau_s: float = ACCURACY_SCHEDULE_TAU_S,
) -> MonteCarloSettings:
    """The accuracy fleet of ``model``: an independent fleet flying it **continuously**.

    Each aircraft takes off uniformly (plain draws) in the model's take-off disc, flies one speed drawn
    uniformly (plain draws) from the model's range for the whole flight, with no re-injection and no
    teleport; with schedule keeping only if the model assumes it (a proportional keeper of time
    constant ``schedule_tau_s``, see :func:`~app.domain.contracts.simulation.schedule_speeds`). The seed
    defaults
    to one derived from the contract's (a different stream); altitude: the middle of the model's band.
    Sampling, step and chunk grid (which only groups jobs into runs) are the contract's.
    """
    return replace(
        settings,
        aircraft=settings.aircraft if aircraft is None else int(aircraft),
        seed=(settings.seed * 7919 + 104_729) % (2**63) if seed is None else int(seed),
        initial_radius_m=model.initial_radius_m,
        speed_range_mps=(model.speed_min_mps, model.speed_max_mps),
        altitude_m=(model.altitude_lower_m + model.altitude_upper_m) / 2.0,
        reinjection="none",
        stratified=False,
        position_noise_m=0.0,
        speed_noise_mps=0.0,
        schedule_anchor=False,
        schedule_keeping_tau_s=schedule_tau_s if model.schedule_keeping else None,
    )


def trim_traces(traces: Traces, t_max: float) -> Traces:
    """The samples at or before ``t_max`` (seconds after departure); at least the first two."""
    keep = max(2, int(np.searchsorted(traces.t, t_max + 1e-9, side="right")))
    if keep >= len(traces.t):
        return traces
    cut = slice(0, keep)
    return replace(
        traces,
        t=traces.t[cut],
        x=traces.x[cut],
        y=traces.y[cut],
        alt=traces.alt[cut],
        active=traces.active[cut],
        tas=traces.tas[cut],
        chunk=traces.chunk[cut],
        cohort=None if traces.cohort is None else traces.cohort[cut],
    )


def clip_altitude(contract: Contract, band: tuple[float, float], margin_m: float) -> Contract:
    """Every OV's altitude band (and the flight model's) clipped to ``band`` (metres W84).

    An OV's band is its sampled altitudes +- ``margin_m``; it is clipped only where the sampled range
    itself lies inside ``band`` (clipping then drops margin, never a sample). An OV whose fleet left the
    band keeps its band, so that the commit check reports it.
    """
    lo, hi = float(band[0]), float(band[1])
    ovs = []
    for ov in contract.ovs:
        inside = ov.altitude_lower_m + margin_m >= lo - 1e-9 and ov.altitude_upper_m - margin_m <= hi + 1e-9
        a, b = max(ov.altitude_lower_m, lo), min(ov.altitude_upper_m, hi)
        ovs.append(replace(ov, altitude_lower_m=a, altitude_upper_m=b) if inside and a < b else ov)
    model = contract.flight_model
    if model is not None and max(model.altitude_lower_m, lo) < min(model.altitude_upper_m, hi):
        model = replace(
            model,
            altitude_lower_m=max(model.altitude_lower_m, lo),
            altitude_upper_m=min(model.altitude_upper_m, hi),
        )
    return replace(contract, ovs=tuple(ovs), flight_model=model)


def _jobs(
    routes: Sequence[RouteLike],
    frame: LocalFrame,
    settings: MonteCarloSettings,
    models: Sequence[FlightModel],
    check_accuracy: bool,
) -> list[SimulationJob]:
    jobs = [SimulationJob.from_route(r, frame, settings) for r in routes]
    if check_accuracy:
        jobs += [
            SimulationJob.from_route(r, frame, continuous_settings(m, settings))
            for r, m in zip(routes, models, strict=True)
        ]
    return jobs


def generate_contracts(
    routes: Sequence[RouteLike],
    frame: LocalFrame,
    simulator: Simulator,
    settings: MonteCarloSettings,
    window_s: float = 60.0,
    inclusion: float = 0.995,
    check_accuracy: bool = False,
    fit_settings: FitSettings | None = None,
    keep_traces: bool = False,
    flight_model: FlightModel | None = None,
    along_track_tolerance_m: float | None = None,
    group_size: int | None = None,
    altitude_band: tuple[float, float] | None = None,
    until: float | None = None,
) -> list[ContractResult]:
    """Contracts for several routes from one batched simulator call (one BlueSky run per worker).

    The simulator streams finished jobs (:meth:`Simulator.simulate_iter`), so each contract is fitted
    as soon as its traces arrive, overlapping the rest of the run.
    ``seconds["simulate"]`` is the wall time from the call until that contract's traces arrived,
    ``"fit"`` its own fitting time and ``"total"`` their sum (its end-to-end latency).

    Every contract carries its flight model (``Contract.flight_model``): ``flight_model`` if given
    (the caller's word, for every route), else :func:`declared_model` of ``settings`` and the route
    (with ``along_track_tolerance_m`` when anchored).

    The contract stays inside what its route reserved: ``altitude_band`` (metres W84, the intent's)
    clips every OV's band and the model's (:func:`clip_altitude`), and ``until`` (POSIX s, the
    reservation corridor's end) drops the samples after ``until - time_margin_s`` (:func:`trim_traces`),
    so no OV outlasts the corridor (a fleet still flying then is behind the promised schedule).
    """
    fs = fit_settings if fit_settings is not None else FitSettings(inclusion=inclusion)
    t0 = time.perf_counter()
    models = [
        flight_model
        if flight_model is not None
        else declared_model(settings, r.cruise_speed_mps, window_s, fs, None, along_track_tolerance_m)
        for r in routes
    ]
    jobs = _jobs(routes, frame, settings, models, check_accuracy)
    n = len(routes)
    traces: dict[int, Traces] = {}
    built: dict[int, tuple[Contract, list[EllipseFit], dict[str, float]]] = {}
    for k, tr in simulator.simulate_iter(jobs):
        traces[k] = tr
        if k >= n:
            continue
        sim_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        dep = float(routes[k].departure)
        if until is not None:
            tr = trim_traces(tr, until - dep - fs.time_margin_s)
        fits = fit_samples(tr, dep, fs, settings.seed)
        cohorts = fit_cohorts(tr, dep, fs, settings.seed) if settings.reinjection == "groups" else []
        pieces = fit_pieces(tr, dep, fits, fs, settings.seed) if group_size is None else None
        groups = (
            None
            if group_size is None
            else fit_progress_groups(tr, jobs[k], dep, fs, settings.seed, group_size)
        )
        end = np.asarray(routes[k].waypoints, dtype=float)[-1]
        pad = (float(end[0]), float(end[1]), float(settings.reinjection_radius_m))
        contract = build_contract(
            tr,
            dep,
            fits,
            window_s,
            fs.altitude_margin_m,
            fs.time_margin_s,
            cohorts,
            arrival=pad,
            pieces=pieces,
            footprint_margin_m=fs.footprint_margin_m,
            groups=groups,
        )
        contract = replace(contract, flight_model=models[k])
        if altitude_band is not None:
            contract = clip_altitude(contract, altitude_band, fs.altitude_margin_m)
        fit_s = time.perf_counter() - t1
        built[k] = (contract, fits, {"simulate": sim_s, "fit": fit_s, "total": sim_s + fit_s})
    results = []
    for i, route in enumerate(routes):
        contract, fits, seconds = built[i]
        acc = contract_accuracy(contract, traces[n + i], float(route.departure)) if check_accuracy else None
        results.append(
            ContractResult(
                contract=contract,
                seconds=seconds,
                accuracy=acc,
                fits=tuple(fits),
                traces=traces[i] if keep_traces else None,
                accuracy_traces=traces[n + i] if (keep_traces and check_accuracy) else None,
            )
        )
    return results


P = ParamSpec("P")  # generate_contracts' arguments after the routes


def _one_route(
    batch: Callable[Concatenate[Sequence[RouteLike], P], list[ContractResult]],
) -> Callable[Concatenate[RouteLike, P], ContractResult]:
    """The single-route form of ``batch``: the same arguments after the route, one result."""

    def one(route: RouteLike, /, *args: P.args, **kwargs: P.kwargs) -> ContractResult:
        return batch([route], *args, **kwargs)[0]

    return one


generate_contract = _one_route(generate_contracts)
generate_contract.__name__ = generate_contract.__qualname__ = "generate_contract"
generate_contract.__doc__ = """The contract of one route: :func:`generate_contracts` of ``[route]``.

The arguments after ``route`` are :func:`generate_contracts`' (typed through the ParamSpec). With
``check_accuracy`` the accuracy fleet flies in the same simulator run and its time is included in
``seconds["simulate"]``.
"""
