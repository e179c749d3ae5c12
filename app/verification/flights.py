"""Independent verification of accepted contracts by flying them all at once in BlueSky.

Every accepted contract is flown in **one** BlueSky run: ``aircraft_per_contract`` aircraft per
contract take off at the operation's departure time from its origin (with a Gaussian position offset,
clipped to the initial-uncertainty disc) and follow its route with LNAV at its cruise speed plus a
speed error redrawn every ``speed_redraw_s`` (Gaussian, ``speed_sigma_mps``), or, with
``spread="uniform"``, the Monte-Carlo's own spread (take-off uniform in the disc, one speed per aircraft
uniform in cruise +- ``speed_spread_mps``). By default they keep to
their schedule (``schedule_tau_s``: at each redraw the speed command also corrects the along-track error
against cruise x time since departure over ``schedule_tau_s``, as a 4D-conformant operator would); with
``schedule_tau_s=None`` they fly free and the error accumulates. The along-track position is measured
from the aircraft's actual position (as GNSS gives it): projected, in a Lambert azimuthal equal-area
plane centred on the route's origin, on the route leg it is flying or the one before. Not from BlueSky's
integrated ground speed: BlueSky moves aircraft on a 6371-km sphere, so at 39 deg N an aircraft covers
0.24 % more true (WGS84) distance than that integral eastbound and 0.16 % less northbound (~2 m per
minute at 15 m/s), so a schedule kept on that integral drifts from the true one by tens of metres over
a flight.
BlueSky steps every ``simdt_s`` = 0.25 s (the service's Monte-Carlo uses 0.5 s): the planner's corner arcs
are chains of ~10-m legs, and at 19-20 m/s a 0.5-s step is one such leg, so BlueSky's waypoint switching
(at most one per step) makes an aircraft swing wide of the arc by a step-phase dependent amount, up to
16 m off the route (measured): a numerical artefact of the integration, not a behaviour of an aircraft
flying the arc, which the finer step removes. The uncertainty model above is not changed by it.
Turns: an aircraft of a contract whose flight model states a ``turn_radius_m`` banks
``max(25 deg, atan(v^2 / (g r)))`` for its own fastest commanded speed v (its speed, plus the schedule
keeper's ``schedule_max_mps``), so it turns no tighter than the promise allows, and no wider: at 30 m/s
BlueSky's 25-deg bank turns 197 m wide and cuts the planner's 50-m corner arcs. A contract that states
none (older contracts) is flown with the 25-deg bank.
It checks:

* samples outside every valid OV of their own contract (valid: ``time_start <= t <= time_end``;
  inside: footprint covers the point and the altitude is in the band);
* pairs of accepted contracts whose published Volume4Ds intersect in 4D
  (:func:`app.verification.pairwise.find_conflicts`, written independently of the planner);
* NFZ incursions: samples inside an NFZ of the airspace or inside a constraint active at that time,
  and planned routes whose segments cross an NFZ;
* the minimum horizontal separation between aircraft of different contracts;
* the one-shot rate: the share of accepted operations accepted on their first contract (no re-plan),
  read from the operation records.

Nothing here reuses the planner's or the service's geometry: inputs are the service's JSON (WGS84
lon/lat, RFC 3339 times, metres), footprints are tested in this module's own Lambert azimuthal
equal-area plane (pyproj) centred on the airspace, and BlueSky is driven directly in a spawned worker
process (initialised once, stdout silenced).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from app.verification.checks import (
    first_contract_share,
    min_horizontal_separation,
    nfz_incursions,
    one_shot,
    samples_outside_own_ov,
)
from app.verification.fleet import bank_rad, fleet_plan, fly
from app.verification.model import (
    ContractFlight,
    FlightModel,
    Samples,
    Snapshot,
    VerificationError,
    parse_time,
)
from app.verification.pairwise import conflicting_contracts, find_conflicts
from app.verification.plane import Plane, plane_for, progress_m
from app.verification.snapshot import contract_volumes, fetch_snapshot, flights_of

__all__ = [
    "ContractFlight",
    "FlightModel",
    "Plane",
    "Samples",
    "Snapshot",
    "VerificationError",
    "VerificationReport",
    "bank_rad",
    "contract_volumes",
    "fetch_snapshot",
    "first_contract_share",
    "fleet_plan",
    "flights_of",
    "fly",
    "min_horizontal_separation",
    "nfz_incursions",
    "one_shot",
    "parse_time",
    "plane_for",
    "progress_m",
    "samples_outside_own_ov",
    "verify",
]


@dataclass
class VerificationReport:
    contracts: int
    aircraft: int
    samples: int
    samples_outside_own_ov: int
    inside_share: float
    outside_by_contract: dict[str, int]
    outside_diagnostics: dict[str, Any]
    intersecting_contract_pairs: int
    intersecting_volume_pairs: int
    intersecting_pairs: list[tuple[str, str]]
    nfz_incursion_samples: int
    routes_crossing_nfz: int
    min_horizontal_separation_m: float | None
    min_separation_at: dict[str, Any] | None
    accepted: int
    accepted_first_contract: int
    one_shot_rate: float | None
    contracted: int  # decided operations that were planned and went to contract generation
    first_contract_rate: float | None  # accepted on the first contract / contracted
    rejected: int
    unfinished_aircraft: int
    seconds: dict[str, float] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["intersecting_pairs"] = [list(p) for p in self.intersecting_pairs]
        return out


def verify(
    snapshot: Snapshot, model: FlightModel | None = None, workdir: Path | None = None
) -> VerificationReport:
    """Fly every accepted contract of ``snapshot`` and count what the module docstring lists."""
    model = model or FlightModel()
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    flights = flights_of(snapshot)
    plane = plane_for(snapshot.airspace)
    conflicts = find_conflicts({f.operation_id: f.volumes for f in flights})
    pairs = sorted(conflicting_contracts(conflicts))
    seconds["pairwise"] = time.perf_counter() - t
    t = time.perf_counter()
    samples = fly(flights, model, workdir)
    seconds["fly"] = time.perf_counter() - t
    t = time.perf_counter()
    outside, by, diag = samples_outside_own_ov(samples, flights, plane)
    nfz_samples, crossing = nfz_incursions(samples, flights, snapshot, plane)
    sep, at = min_horizontal_separation(samples, flights, plane, model.aircraft_per_contract)
    seconds["checks"] = time.perf_counter() - t
    accepted, first, rate, rejected = one_shot(snapshot.operations)
    contracted, first_rate = first_contract_share(snapshot.operations)
    n = len(samples.t)
    return VerificationReport(
        contracts=len(flights),
        aircraft=len(flights) * model.aircraft_per_contract,
        samples=n,
        samples_outside_own_ov=outside,
        inside_share=(n - outside) / n if n else 1.0,
        outside_by_contract=by,
        outside_diagnostics=diag,
        intersecting_contract_pairs=len(pairs),
        intersecting_volume_pairs=len(conflicts),
        intersecting_pairs=pairs,
        nfz_incursion_samples=nfz_samples,
        routes_crossing_nfz=crossing,
        min_horizontal_separation_m=sep,
        min_separation_at=at,
        accepted=accepted,
        accepted_first_contract=first,
        one_shot_rate=rate,
        contracted=contracted,
        first_contract_rate=first_rate,
        rejected=rejected,
        unfinished_aircraft=samples.unfinished,
        seconds=seconds,
        model=asdict(model),
    )
