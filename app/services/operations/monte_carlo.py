"""The service's Monte-Carlo and contract mode, from its settings: one mapping for the contract job,
the ``contract`` CLI's ``--mode service`` and the benchmarks, so what they run is what the worker runs.

Units: metres, seconds, m/s; altitudes metres W84.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from app.domain.contracts.modes import ContractMode, service_mode
from app.domain.contracts.simulation import MonteCarloSettings
from app.services.records.operations import OperationRecord
from app.settings import Settings


def mc_defaults(settings: Settings) -> dict[str, Any]:
    """An intent's Monte-Carlo keys before its own overrides: the ``MC_*`` settings."""
    d = settings.monte_carlo
    out: dict[str, Any] = {
        "aircraft": d.aircraft,
        "aircraft_type": d.aircraft_type,
        "initial_radius_m": d.initial_radius_m,
        "speed_mode": d.speed_mode,
        "speed_spread_mps": d.speed_spread_mps,
        "chunk_s": d.chunk_s,
        "turn_radius_m": d.turn_radius_m,
    }
    if d.seed is not None:
        out["seed"] = d.seed
    return out


def monte_carlo_of(
    mc: Mapping[str, Any], aircraft_type: str, band: tuple[float, float], replans: int = 0
) -> MonteCarloSettings:
    """Monte-Carlo settings from an intent's keys (unknown keys are ignored), flown mid-``band``. The seed
    is the intent's plus ``replans``: a re-plan after a refused contract draws a new fleet (the same
    route with the same draws would be refused again), and every run of one history is reproducible."""
    names = {f.name for f in dataclasses.fields(MonteCarloSettings)}
    kwargs = {k: v for k, v in mc.items() if k in names and k != "wind"}
    kwargs["aircraft_type"] = aircraft_type
    kwargs["seed"] = int(kwargs.get("seed", 0)) + replans
    kwargs.setdefault("altitude_m", (band[0] + band[1]) / 2.0)
    return MonteCarloSettings(**kwargs)


def monte_carlo_settings(
    op: OperationRecord, cruise: tuple[float, float] | None = None
) -> MonteCarloSettings:
    """The Monte-Carlo the contract job flies for ``op`` (its stored keys, band and re-plan count);
    ``cruise``: its altitude layer's band (metres W84), flown mid-layer instead of mid-band."""
    band = (op.altitude_lower_m, op.altitude_upper_m) if cruise is None else cruise
    return monte_carlo_of(op.monte_carlo, op.aircraft_type, band, op.replans)


def contract_mode(settings: Settings, mc: MonteCarloSettings) -> ContractMode:
    """The service's contract mode for ``mc``: the ``PLANNING_*`` OV window, margins and tolerance."""
    pl = settings.planning
    return service_mode(
        mc, pl.window_s, pl.window_margin_s, pl.footprint_margin_m, pl.along_track_tolerance_m
    )


def default_contract_mode(settings: Settings, seed: int) -> ContractMode:
    """The contract mode of an intent that overrides nothing (``MC_*`` defaults, the middle of the
    ``PLANNING_*`` band), drawn with ``seed``: the CLI's and the benchmarks' ``service`` mode."""
    pl = settings.planning
    band = (pl.altitude_lower_m, pl.altitude_upper_m)
    mc = monte_carlo_of({**mc_defaults(settings), "seed": seed}, settings.monte_carlo.aircraft_type, band)
    return contract_mode(settings, mc)
