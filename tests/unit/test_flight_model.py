"""The flight model a contract states (its promise): validation, JSON round trip, attachment."""

from __future__ import annotations

import json

import pytest

from app.domain.contracts.assembly import declared_model
from app.domain.contracts.fitting import FitSettings
from app.domain.contracts.simulation import MonteCarloSettings
from app.domain.flight.model import FlightModel, FlightModelError


def _model(**kw) -> FlightModel:
    base = dict(
        name="service",
        speed_mode="uniform",
        nominal_speed_mps=15.0,
        speed_min_mps=14.0,
        speed_max_mps=16.0,
        initial_radius_m=30.0,
        schedule_keeping=True,
        along_track_tolerance_m=30.0,
        altitude_lower_m=85.0,
        altitude_upper_m=95.0,
        inclusion=0.995,
        window_s=10.0,
    )
    base.update(kw)
    return FlightModel(**base)


def test_json_round_trip_is_exact_and_strict() -> None:
    m = _model()
    text = json.dumps(m.to_json())
    assert FlightModel.from_json(text) == m
    assert FlightModel.from_json(m.to_json()) == m
    free = _model(schedule_keeping=False, along_track_tolerance_m=None, name="sound")
    assert FlightModel.from_json(json.loads(json.dumps(free.to_json()))) == free
    with pytest.raises(FlightModelError, match="unknown keys"):
        FlightModel.from_json({**m.to_json(), "extra": 1})
    with pytest.raises(FlightModelError, match="missing keys"):
        FlightModel.from_json({k: v for k, v in m.to_json().items() if k != "window_s"})
    with pytest.raises(FlightModelError, match="boolean"):
        FlightModel.from_json({**m.to_json(), "schedule_keeping": "yes"})


def test_inconsistent_models_are_refused() -> None:
    with pytest.raises(FlightModelError, match="speed_min"):
        _model(speed_min_mps=17.0)
    with pytest.raises(FlightModelError, match="tolerance"):
        _model(along_track_tolerance_m=None)
    with pytest.raises(FlightModelError, match="only defined"):
        _model(schedule_keeping=False)
    with pytest.raises(FlightModelError, match="finite"):
        _model(initial_radius_m=float("nan"))
    with pytest.raises(FlightModelError, match="inclusion"):
        _model(inclusion=1.0)
    assert _model().speed_spread_mps == 1.0
    assert _model().schedule_m(10.0) == 150.0
    assert (
        "schedule keeping" in _model().describe()
        and "free flight" in _model(schedule_keeping=False, along_track_tolerance_m=None).describe()
    )


def test_declared_model_follows_the_monte_carlo_settings() -> None:
    fs = FitSettings(inclusion=0.99, altitude_margin_m=5.0)
    paper = declared_model(MonteCarloSettings(speed_mode="paper", altitude_m=120.0), 15.0, 60.0, fs, "paper")
    assert (paper.speed_min_mps, paper.speed_max_mps, paper.schedule_keeping) == (13.0, 17.0, False)
    assert paper.along_track_tolerance_m is None
    assert (paper.altitude_lower_m, paper.altitude_upper_m, paper.inclusion, paper.window_s) == (
        115.0,
        125.0,
        0.99,
        60.0,
    )
    svc = declared_model(
        MonteCarloSettings(speed_mode="cruise", speed_spread_mps=1.0, initial_radius_m=30.0),
        12.0,
        10.0,
        fs,
        "service",
        along_track_tolerance_m=25.0,
    )
    assert (svc.speed_min_mps, svc.speed_max_mps, svc.nominal_speed_mps) == (11.0, 13.0, 12.0)
    assert svc.schedule_keeping and svc.along_track_tolerance_m == 25.0 and svc.initial_radius_m == 30.0


def test_the_turn_radius_is_part_of_the_promise_and_older_models_keep_the_25_degree_bank() -> None:
    arcs = _model(turn_radius_m=45.0)
    assert FlightModel.from_json(json.dumps(arcs.to_json())) == arcs
    assert "no wider than 45 m" in arcs.describe()
    older = {k: v for k, v in _model().to_json().items() if k != "turn_radius_m"}  # stored before the field
    assert FlightModel.from_json(older).turn_radius_m is None
    assert "25-deg bank" in FlightModel.from_json(older).describe()
    with pytest.raises(FlightModelError, match="turn_radius_m"):
        _model(turn_radius_m=0.0)
    fs = FitSettings()
    stated = declared_model(MonteCarloSettings(speed_mode="cruise", turn_radius_m=45.0), 30.0, 10.0, fs)
    assert stated.turn_radius_m == 45.0
    assert declared_model(MonteCarloSettings(speed_mode="cruise"), 30.0, 10.0, fs).turn_radius_m is None


def test_the_accuracy_fleet_turns_as_the_model_states() -> None:
    from app.domain.contracts.accuracy import continuous_settings

    mc = MonteCarloSettings(speed_mode="cruise", turn_radius_m=None, seed=3)
    assert continuous_settings(_model(turn_radius_m=45.0), mc).turn_radius_m == 45.0
    mc45 = MonteCarloSettings(speed_mode="cruise", turn_radius_m=45.0, seed=3)
    assert continuous_settings(_model(), mc45).turn_radius_m is None
