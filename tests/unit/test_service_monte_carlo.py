"""The service's Monte-Carlo and contract mode: a re-plan draws a new fleet, reproducibly, and the CLI's
``service`` mode is what the contract job flies."""

from __future__ import annotations

from dataclasses import replace
from uuid import uuid4

from app.services.operations.monte_carlo import (
    contract_mode,
    default_contract_mode,
    mc_defaults,
    monte_carlo_settings,
)
from app.services.records.operations import OperationRecord, OperationState
from app.settings import Settings


def _operation(
    monte_carlo: dict, replans: int = 0, band: tuple[float, float] = (100.0, 140.0)
) -> OperationRecord:
    return OperationRecord(
        id=uuid4(),
        owner="o",
        state=OperationState.PLANNED,
        ovn="x",
        version=1,
        priority=0,
        intent={},
        origin_ref=None,
        destination_ref=None,
        origin_lonlat=(0.0, 0.0),
        destination_lonlat=(0.01, 0.0),
        earliest_departure=0.0,
        latest_departure=60.0,
        cruise_speed_mps=15.0,
        aircraft_type="B744",
        altitude_lower_m=band[0],
        altitude_upper_m=band[1],
        monte_carlo=monte_carlo,
        route=None,
        departure=None,
        arrival=None,
        created_at=0.0,
        updated_at=0.0,
        deadline_at=600.0,
        seq=1,
        replans=replans,
    )


def test_first_contract_uses_the_operations_seed_and_flies_mid_band() -> None:
    mc = monte_carlo_settings(_operation({"seed": 7, "aircraft": 20, "unknown": 1}))
    assert (mc.seed, mc.aircraft, mc.aircraft_type, mc.altitude_m) == (7, 20, "B744", 120.0)
    assert monte_carlo_settings(_operation({})).seed == 0  # no seed given: the settings' default


def test_each_replan_draws_a_new_fleet_reproducibly() -> None:
    op = _operation({"seed": 7})
    seeds = [monte_carlo_settings(replace(op, replans=k)).seed for k in range(4)]
    assert seeds == [7, 8, 9, 10]
    assert monte_carlo_settings(replace(op, replans=2)).seed == 9  # same history, same draws


def test_the_cli_service_mode_is_what_the_contract_job_flies_for_a_default_intent() -> None:
    settings = Settings()
    pl = settings.planning
    op = _operation({**mc_defaults(settings), "seed": 5}, band=(pl.altitude_lower_m, pl.altitude_upper_m))
    op = replace(op, aircraft_type=settings.monte_carlo.aircraft_type)
    worker = contract_mode(settings, monte_carlo_settings(op))
    assert default_contract_mode(settings, 5) == worker
    assert worker.window_s == pl.window_s and worker.along_track_tolerance_m == pl.along_track_tolerance_m
    assert worker.fit.footprint_margin_m == pl.footprint_margin_m and worker.settings.anchored
    assert default_contract_mode(settings, 6) != worker  # the seed is part of it
