"""A contract's accuracy: the share of a continuous fleet of its flight model inside its OVs.

Every contract carries the flight model it was generated for
(:class:`~app.domain.flight.model.FlightModel`, :func:`~app.domain.contracts.assembly.declared_model`).
The accuracy test flies an independent fleet of **that model, continuously** (:func:`continuous_settings`:
another seed, plain draws, one speed per aircraft for the whole flight, no re-injection, no teleport,
schedule keeping only if the model assumes it) and reports the share of its 1-s positions, while flying,
that lie inside a valid OV: one whose time range contains the sample time, whose altitude band contains
the altitude and whose footprint contains the position. Positions after the contract's end count as
outside. (The Monte-Carlo's own re-injections are how the contract is *made*; they are not what the
accuracy fleet flies.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import shapely

from app.domain.contracts.simulation import MonteCarloSettings, Traces
from app.domain.flight.model import FlightModel
from app.domain.volumes import Contract

ACCURACY_SCHEDULE_TAU_S = 10.0  # the accuracy fleet's schedule keeper (when the model assumes one)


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
    constant ``schedule_tau_s``, see :func:`~app.domain.contracts.simulation.schedule_speeds`), turning
    no wider than the model's ``turn_radius_m`` (BlueSky's 25-deg bank when None). The seed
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
        turn_radius_m=model.turn_radius_m,
    )
