"""Use case: import (replace) the airspace from a scenario GeoJSON document."""

from __future__ import annotations

from app.domain.airspace import Airspace, ScenarioError, parse_scenario
from app.services.airspace.changes import Affected, on_airspace
from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NoAirspace
from app.services.ports import JsonDict


def import_airspace(ctx: ServiceContext, doc: JsonDict) -> tuple[int, Airspace]:
    """Validate (every problem reported at once) and store; planning uses it from the next request.

    Operations already stored keep their volumes (WGS84), which stay obstacles in the new airspace; those
    its NFZs meet are re-planned or flagged (:func:`import_and_propagate`).
    """
    airspace_id, airspace, _ = import_and_propagate(ctx, doc)
    return airspace_id, airspace


def import_and_propagate(ctx: ServiceContext, doc: JsonDict) -> tuple[int, Airspace, list[Affected]]:
    """:func:`import_airspace`, and the operations its NFZs meet (:func:`on_airspace`, same transaction)."""
    clearance = ctx.settings.planning.clearance_m
    try:
        airspace = parse_scenario(doc, clearance)
    except ScenarioError as exc:
        raise InvalidInput("invalid scenario", exc.problems) from None
    with ctx.view.mutex:
        try:
            with ctx.uow() as uow:
                uow.lock()
                airspace_id = uow.airspaces.add(dict(doc), airspace, clearance)
                uow.next_seq(new_airspace_id=airspace_id)
                version = uow.state.peek().airspace_version
                affected = on_airspace(uow, ctx, airspace_id, airspace, version)
        finally:
            ctx.view.invalidate()
    return airspace_id, airspace, affected


def current_airspace(ctx: ServiceContext) -> tuple[int, JsonDict, float]:
    """(id, scenario document, import time) of the airspace in force."""
    with ctx.uow() as uow:
        state = uow.state.peek()
        if state.airspace_id is None:
            raise NoAirspace()
        stored = uow.airspaces.get(state.airspace_id)
        if stored is None:
            raise NoAirspace()
    return stored.id, stored.scenario, stored.imported_at
