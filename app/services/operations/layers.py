"""Altitude layers of a flight from the service's settings (``PLANNING_ALTITUDE_LAYERS``,
``PLANNING_VICINITY_M``): one place for submit, re-plans, modifications and the contract job.

Units: metres (local frame and W84 altitudes). See :mod:`app.domain.layers` for the rule.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from app.domain.layers import FlightBands
from app.domain.layers import flight_bands as layered
from app.services.context import ServiceContext
from app.services.records.operations import OperationRecord
from app.settings import Settings

OWN_BAND_KEYS = ("altitude_lower_m", "altitude_upper_m")


def own_band(intent: Mapping[str, Any]) -> bool:
    """Whether an intent (stored as a mapping) gives an altitude band of its own."""
    return any(intent.get(k) is not None for k in OWN_BAND_KEYS)


def flight_bands(
    settings: Settings, own: bool, origin_xy: tuple[float, float], dest_xy: tuple[float, float]
) -> FlightBands | None:
    """The layers of a flight origin -> destination (local metres); None with one layer or a band of
    its own. Legs and corridor pieces get the OVs' footprint margin as slack (:mod:`app.domain.layers`)."""
    pl = settings.planning
    if own or pl.altitude_layers <= 1:
        return None
    band = (pl.altitude_lower_m, pl.altitude_upper_m)
    return layered(band, pl.altitude_layers, origin_xy, dest_xy, pl.vicinity_m, slack_m=pl.footprint_margin_m)


def op_bands(ctx: ServiceContext, op: OperationRecord) -> FlightBands | None:
    """The layers of a stored operation: None when its intent has its own band, or when its stored band
    is not the layered envelope (stored under other settings: it keeps its one band)."""
    frame = ctx.view.base_airspace.frame
    bands = flight_bands(
        ctx.settings,
        own_band(op.intent),
        frame.point_to_local(*op.origin_lonlat),
        frame.point_to_local(*op.destination_lonlat),
    )
    if bands is None or bands.envelope != (op.altitude_lower_m, op.altitude_upper_m):
        return None
    return bands
