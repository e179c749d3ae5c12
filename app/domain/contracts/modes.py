"""The contract modes: how a contract is made for each flight model (issue 13).

Each mode is the Monte-Carlo settings, fit settings and OV window a contract is generated with, and
the :class:`~app.domain.flight.model.FlightModel` it promises (``ContractMode.model``). Units: metres,
seconds, m/s; altitudes metres W84.

* ``paper``: the paper's rules as they are (section V): speeds uniform 13-17 m/s, a 30-m take-off disc,
  60-s chunks re-injected in 15-m discs around the active-waypoint group centroids, x = 0.995, 60-s OVs.
  Its promise is free flight of 13-17 m/s aircraft; the continuous-flight accuracy test shows how far
  the re-injected fleet is from that (the re-injection collapses the along-track spread every chunk).
* ``sound``: the same promise (free flight, 13-17 m/s, 30-m take-off disc, 60-s OVs), made with a
  re-injection that keeps the fleet's own along-track distribution
  (:func:`~app.domain.contracts.simulation.resample`:
  every aircraft keeps its state and speed, jittered in a small disc), so the Monte-Carlo fleet spreads
  as a freely flying one does. Settings chosen on one seed (benchmarks/ov_table.py states which).
* ``service``: the service's own default model (cruise +- spread, schedule keeping with the planner's
  along-track tolerance, short OVs); built from ``app.settings`` by
  :mod:`app.services.operations.monte_carlo` (the domain reads no settings): :func:`service_mode`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from app.domain.contracts.assembly import declared_model
from app.domain.contracts.fitting import FitSettings
from app.domain.contracts.simulation import MonteCarloSettings
from app.domain.flight.model import FlightModel

MODES = ("paper", "sound", "service")

# Sound mode (chosen on seed 0 of ov_table's route 4-5, reported on other seeds; see docs/experiments.md).
SOUND_AIRCRAFT = 200
SOUND_REINJECTION_RADIUS_M = 2.0
SOUND_INCLUSION = 0.995
SOUND_GROUP_SIZE = 15


@dataclass(frozen=True)
class ContractMode:
    """Everything a contract of one mode is generated with, and the model it promises."""

    name: str
    settings: MonteCarloSettings
    fit: FitSettings
    window_s: float
    along_track_tolerance_m: float | None = None  # with schedule keeping (anchored settings)
    group_size: int | None = None  # progress groups instead of fleet ellipses (contracting)

    def model(self, cruise_speed_mps: float) -> FlightModel:
        """The flight model a contract of this mode promises for a route at this cruise speed."""
        return declared_model(
            self.settings, cruise_speed_mps, self.window_s, self.fit, self.name, self.along_track_tolerance_m
        )


def paper_mode(aircraft: int = 100, seed: int = 0, altitude_m: float = 120.0) -> ContractMode:
    """The paper-faithful mode (module docstring)."""
    settings = MonteCarloSettings(
        aircraft=aircraft,
        seed=seed,
        altitude_m=altitude_m,
        speed_mode="paper",
        initial_radius_m=30.0,
        reinjection_radius_m=15.0,
        chunk_s=60.0,
        reinjection="groups",
        schedule_anchor=False,
    )
    return ContractMode("paper", settings, FitSettings(inclusion=0.995), 60.0)


def sound_mode(
    aircraft: int = SOUND_AIRCRAFT,
    seed: int = 0,
    altitude_m: float = 120.0,
    reinjection_radius_m: float = SOUND_REINJECTION_RADIUS_M,
    inclusion: float = SOUND_INCLUSION,
    group_size: int = SOUND_GROUP_SIZE,
) -> ContractMode:
    """The sound paper mode (module docstring): the paper's fleet (free flight 13-17 m/s), resampling
    re-injection."""
    settings = replace(
        paper_mode(aircraft, seed, altitude_m).settings,
        reinjection_radius_m=reinjection_radius_m,
        reinjection="resample",
    )
    fit = FitSettings(inclusion=inclusion)
    return ContractMode("sound", settings, fit, 60.0, group_size=group_size)


def service_mode(
    settings: MonteCarloSettings,
    window_s: float,
    window_margin_s: float,
    footprint_margin_m: float,
    along_track_tolerance_m: float,
) -> ContractMode:
    """The service's model (module docstring): its Monte-Carlo ``settings`` as given (cruise +- spread,
    schedule keeping in cruise mode), OVs of ``window_s`` widened by ``window_margin_s`` and buffered by
    ``footprint_margin_m``, and the along-track tolerance it promises."""
    fit = FitSettings(time_margin_s=window_margin_s, footprint_margin_m=footprint_margin_m)
    return ContractMode("service", settings, fit, window_s, along_track_tolerance_m)
