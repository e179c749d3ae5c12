"""The contract's promise, ready for the conformance monitor: OVs, schedule and flight model of one
operation in a local metric frame centred on its origin (metres; times POSIX s; altitudes metres W84).

Promises are cached per process by (operation id, contract route version, departure): a new contract
(re-plan, modification) changes the key, a state change does not, so telemetry reads the contract
from the database once per contract.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from dataclasses import dataclass
from uuid import UUID

import numpy as np

from app.domain.flight.conformance import Promise as PromisedModel
from app.domain.flight.conformance import Schedule
from app.domain.flight.model import FlightModel, FlightModelError
from app.domain.geo import LocalFrame
from app.domain.volumes import OperationalVolume
from app.services.context import ServiceContext
from app.services.errors import Conflict
from app.services.ports import UnitOfWork
from app.services.records.operations import OperationRecord, VolumeKind


@dataclass(frozen=True, eq=False)
class Promise:
    """What one contract promises, in the operation's own local frame (centred on its origin)."""

    frame: LocalFrame
    volumes: tuple[OperationalVolume, ...]
    schedule: Schedule
    model: PromisedModel  # the stored FlightModel, or the service's default promise
    time_start: float
    time_end: float


@dataclass(frozen=True)
class _DefaultModel:
    along_track_tolerance_m: float | None
    initial_radius_m: float


class PromiseCache:
    """Per-process cache of promises by (operation id, version): the contract is read once per change."""

    def __init__(self, size: int = 20_000) -> None:
        self.size = size
        self._items: OrderedDict[tuple[UUID, int | None, float | None], Promise] = OrderedDict()
        self._mutex = threading.Lock()

    def get(self, uow: UnitOfWork, op: OperationRecord, ctx: ServiceContext) -> Promise:
        # the contract changes only with a new route version (re-plan, modification) or a new
        # departure; a state change (new OVN and version) keeps it
        key = (op.id, op.contract_route_version, op.departure)
        with self._mutex:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit
        promise = load_promise(uow, op, ctx)
        with self._mutex:
            self._items[key] = promise
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return promise


PROMISES = PromiseCache()


def operation_frame(op: OperationRecord) -> LocalFrame:
    """The operation's own local metric frame: centred on its route's origin (its airspace's centre
    when it has no route)."""
    lon, lat = op.route.waypoints_wgs84[0] if op.route is not None else op.origin_lonlat
    return _frame(float(lon), float(lat))


@functools.lru_cache(maxsize=4096)
def _frame(lon: float, lat: float) -> LocalFrame:
    """Frames are costly to build (pyproj, ~20 ms) and never change: one per origin."""
    return LocalFrame(lon, lat)


def load_promise(uow: UnitOfWork, op: OperationRecord, ctx: ServiceContext) -> Promise:
    """The operation's contract OVs, schedule and flight model, in a frame centred on its origin."""
    if op.route is None:
        raise Conflict(f"operation {op.id} has no route")
    frame = operation_frame(op)
    records = uow.volumes.of(op.id, VolumeKind.CONTRACT)
    if not records:
        raise Conflict(f"operation {op.id} has no contract")
    vols = tuple(
        OperationalVolume(
            v.time_start,
            v.time_end,
            frame.geometry_to_local(v.footprint),
            v.altitude_lower_m,
            v.altitude_upper_m,
        )
        for v in sorted(records, key=lambda v: v.time_start)
    )
    wp = np.asarray(op.route.waypoints_wgs84, dtype=float)
    x, y = frame.to_local(wp[:, 0], wp[:, 1])
    schedule = Schedule(np.column_stack([x, y]), np.asarray(op.route.eta, dtype=float))
    return Promise(
        frame,
        vols,
        schedule,
        flight_model_of(uow, op, ctx),
        min(v.time_start for v in vols),
        max(v.time_end for v in vols),
    )


def flight_model_of(uow: UnitOfWork, op: OperationRecord, ctx: ServiceContext) -> PromisedModel:
    """The contract's stated flight model, or (contracts from before it was stored) the service's
    planning promise: schedule keeping within PLANNING_ALONG_TRACK_TOLERANCE_M from the MC take-off disc."""
    if op.flight_model:
        try:
            return FlightModel.from_json(op.flight_model)
        except FlightModelError:
            pass
    radius = op.monte_carlo.get("initial_radius_m", ctx.settings.monte_carlo.initial_radius_m)
    return _DefaultModel(ctx.settings.planning.along_track_tolerance_m, float(radius))
