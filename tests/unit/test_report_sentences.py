"""report.py states every model from the parameters a run used (no fixed model sentences)."""

from __future__ import annotations

from dataclasses import asdict

from app.verification.flights import FlightModel
from benchmarks import report_sections as report


def test_fleet_sentences_follow_the_recorded_parameters() -> None:
    keep = FlightModel(aircraft_per_contract=4, spread="uniform", speed_spread_mps=1.5, schedule_tau_s=20.0)
    free = FlightModel(position_sigma_m=7.0, speed_sigma_mps=0.4, schedule_tau_s=None)
    a = report.fleet_sentence({"model": asdict(keep)})
    b = report.fleet_sentence({"model": asdict(free)})
    assert "U(-1.5, +1.5)" in a and "tau = 20 s" in a and a.startswith("4 AMZN")
    assert "sigma 7 m" in b and "N(0, 0.4 m/s)" in b and "without schedule keeping" in b
    # an older run (no model_sentence stored, schedule keeping on) is not described as free flight
    old = report.fleet_sentence({"model": {"aircraft_per_contract": 5, "schedule_tau_s": 30.0}})
    assert "with schedule keeping" in old and "no re-synchronisation" not in old
    assert report.fleet_sentence({"model_sentence": "stored"}) == "stored."
    assert report.speeds({"speeds_mps": [12.0, 21.0]}) == "12-21"


def test_seed_runs_table_reports_both_fleets() -> None:
    run = {
        "config": {"seed": 7, "window_s": 120.0},
        "summary": {"placed_in_window": 50, "mean_wall_s_per_placed": 2.0},
        "verification": {
            "inside_share": 0.9999,
            "intersecting_contract_pairs": 0,
            "nfz_incursion_samples": 0,
            "model_sentence": "kept",
        },
        "verification_free": {"inside_share": 0.55, "model_sentence": "free"},
    }
    text = report.seeds_section({"seed7": run})
    assert "99.990 %" in text and "55.000 %" in text and "kept" in text and "free" in text
    assert report.seeds_section({}) == ""
