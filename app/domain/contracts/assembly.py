"""Contract assembly: a route's Monte-Carlo traces -> ellipses -> operational volumes.

Frames and units: local metres inside, POSIX seconds for times, metres for altitudes.

The steps live beside this module: :mod:`.sample_fits` (per-sample ellipses, the pieces at bends, the
cohorts' and progress groups'), :mod:`.footprint` (OVs per window: swept footprints, altitude bands,
time margins) and :mod:`.accuracy` (the continuous fleet of the contract's flight model and the share of
its positions inside the OVs). Every contract carries the flight model it was generated for
(:class:`~app.domain.flight.model.FlightModel`, :func:`declared_model`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Concatenate, ParamSpec

import numpy as np
import shapely

from app.domain.contracts.accuracy import continuous_settings, contract_accuracy
from app.domain.contracts.check import TOLERANCE_S
from app.domain.contracts.fitting import EllipseFit, FitSettings
from app.domain.contracts.footprint import build_contract
from app.domain.contracts.sample_fits import fit_cohorts, fit_pieces, fit_progress_groups, fit_samples
from app.domain.contracts.simulation import (
    MonteCarloSettings,
    RouteLike,
    SimulationJob,
    Simulator,
    Traces,
)
from app.domain.flight.model import FlightModel
from app.domain.geo import LocalFrame
from app.domain.layers import FlightBands
from app.domain.occupancy import Obstacle4D
from app.domain.volumes import Contract

DEFAULT_ALONG_TRACK_TOLERANCE_M = 30.0  # schedule keeping: the service's PLANNING_ALONG_TRACK_TOLERANCE_M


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
    flown altitude +- the fit's altitude margin (metres W84); turns: the settings' ``turn_radius_m``.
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
        turn_radius_m=settings.turn_radius_m,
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


def clip_to_corridor(
    contract: Contract, traces: Traces, departure: float, corridor: Sequence[Obstacle4D]
) -> Contract:
    """Every OV's footprint clipped to the reservation corridor (local metres) where its fleet lies inside.

    The corridor pieces covering an OV are those spanning its whole time range (the commit check's rule,
    :func:`~app.domain.contracts.check.corridor_violations`). An OV is clipped only when every flying
    1-s position of its window lies inside those pieces: clipping then drops the tail of an ellipse
    that reaches past the corridor (a fleet 37 m off a 30-m/s arc of a 54-m corridor, its fitted
    ellipse 4-5 m beyond), never a sample. An OV whose fleet left the corridor keeps its footprint,
    so that the commit check reports it (as :func:`clip_altitude` does for altitudes).
    """
    times = departure + traces.t
    flying = traces.flying
    starts = np.array([p.time_start for p in corridor], dtype=float)
    ends = np.array([p.time_end for p in corridor], dtype=float)
    unions: dict[tuple[int, ...], shapely.Geometry] = {}  # covering pieces -> their (prepared) union
    ovs = []
    for ov in contract.ovs:
        cover = tuple(
            np.flatnonzero(
                (starts <= ov.time_start + TOLERANCE_S) & (ends >= ov.time_end - TOLERANCE_S)
            ).tolist()
        )
        rows = np.flatnonzero((times >= ov.time_start - 1e-9) & (times <= ov.time_end + 1e-9))
        if not cover or not len(rows):
            ovs.append(ov)
            continue
        if cover not in unions:  # one piece: itself (its union is the same polygon, vertex for vertex)
            pieces = [corridor[i].footprint for i in cover]
            unions[cover] = pieces[0] if len(pieces) == 1 else shapely.union_all(pieces)
            shapely.prepare(unions[cover])
        union = unions[cover]
        if shapely.covers(union, ov.footprint):  # nothing to clip (most OVs: one prepared predicate)
            ovs.append(ov)
            continue
        fly = flying[rows]
        x, y = traces.x[rows][fly], traces.y[rows][fly]
        # Every point is inside when their convex hull is (one cheap test), else each point is tested.
        hull = shapely.convex_hull(shapely.linestrings(np.column_stack([x, y]))) if len(x) > 1 else None
        inside = (hull is not None and bool(shapely.covers(union, hull))) or bool(
            shapely.intersects_xy(union, x, y).all()
        )
        clipped = ov.footprint.intersection(union) if inside else ov.footprint
        ok = inside and clipped.geom_type == "Polygon" and not clipped.is_empty
        ovs.append(replace(ov, footprint=clipped) if ok and clipped.area < ov.footprint.area else ov)
    return replace(contract, ovs=tuple(ovs))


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


def layer_altitudes(contract: Contract, layers: FlightBands, margin_m: float) -> Contract:
    """Every OV's altitude band by the layers' rule on its footprint (:meth:`FlightBands.band_of`): the
    vicinity band (climb and descent) near the endpoints, the cruise layer elsewhere (metres W84).

    As :func:`clip_altitude`: an OV gets its band only where its sampled range (its band shrunk by
    ``margin_m``) lies inside it; an OV whose fleet left it keeps its band, so that the commit check
    reports it. Apply after :func:`clip_to_corridor` (a clipped footprint is the one the rule sees).
    """
    ovs = []
    for ov in contract.ovs:
        lo, hi = layers.band_of(ov.footprint)
        inside = ov.altitude_lower_m + margin_m >= lo - 1e-9 and ov.altitude_upper_m - margin_m <= hi + 1e-9
        ovs.append(replace(ov, altitude_lower_m=lo, altitude_upper_m=hi) if inside and lo < hi else ov)
    return replace(contract, ovs=tuple(ovs))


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
    corridor: Sequence[Obstacle4D] | None = None,
    layers: FlightBands | None = None,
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
    ``corridor`` (the reservation pieces, local metres) clips each OV's footprint to it where the fleet
    lies inside (:func:`clip_to_corridor`); a single route's, so only with one route. ``layers`` (one
    route's altitude layers) then sets each OV's band by the rule on its footprint
    (:func:`layer_altitudes`).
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
        if corridor is not None:
            contract = clip_to_corridor(contract, tr, dep, corridor)
        if layers is not None:
            contract = layer_altitudes(contract, layers, fs.altitude_margin_m)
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
