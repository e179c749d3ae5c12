"""Altitude layers in the contract: each OV's band by the vicinity rule on its footprint, always
within its corridor's bands (the commit check), and the service's layers off by default."""

from __future__ import annotations

import time
from dataclasses import replace

from app.domain.contracts.assembly import layer_altitudes
from app.domain.contracts.check import ViolationKind, corridor_violations
from app.domain.layers import flight_bands
from app.domain.planning import Planner, PlannerParams
from app.domain.volumes import Contract, OperationalVolume
from app.services.operations.layers import flight_bands as service_bands
from app.services.operations.layers import own_band
from app.settings import Settings
from tests.unit.planner_helpers import simple_airspace

BAND = (60.0, 120.0)
PARAMS = PlannerParams(separation_m=40.0, window_s=10.0, window_margin_s=2.0, arrival_tail_s=5.0)
W, E = (-1500.0, 0.0), (1500.0, 0.0)
MARGIN = 5.0  # the fit's altitude margin, metres


def _layered_contract(alt_m: float):
    """A layered route's corridor and a contract whose OVs are its pieces shrunk by 3 m, flown at
    ``alt_m`` (+- MARGIN), banded by the rule."""
    bands = flight_bands(BAND, 4, W, E, 500.0, slack_m=3.0)
    route = Planner(simple_airspace(), PARAMS).plan(W, E, time.time() + 600.0, 15.0)
    corridor = Planner(simple_airspace(), PARAMS).corridor("A", route, BAND, bands)
    ovs = tuple(
        OperationalVolume(p.time_start, p.time_end, p.footprint.buffer(-3.0), alt_m - MARGIN, alt_m + MARGIN)
        for p in corridor
    )
    return bands, corridor, layer_altitudes(Contract(ovs), bands, MARGIN)


def test_ov_bands_follow_the_rule_and_stay_inside_the_corridor():
    bands, corridor, contract = _layered_contract(82.5)  # mid-layer 1 ([75, 90])
    got = {(ov.altitude_lower_m, ov.altitude_upper_m) for ov in contract.ovs}
    assert got == {bands.vicinity, bands.cruise}
    for ov in contract.ovs:
        assert (ov.altitude_lower_m, ov.altitude_upper_m) == bands.band_of(ov.footprint)
    assert corridor_violations(contract, corridor) == []


def test_an_ov_flown_outside_its_layer_keeps_its_band_and_fails_the_check():
    bands, corridor, contract = _layered_contract(110.0)  # the fleet flew in layer 3
    kinds = {v.kind for v in corridor_violations(contract, corridor)}
    assert kinds == {ViolationKind.CORRIDOR_ALTITUDE}
    assert all(ov.altitude_upper_m == 115.0 for ov in contract.ovs)


def test_a_vicinity_ov_is_never_in_cruise_pieces_only():
    """OVs reaching the vicinity by up to the footprint margin (3 m) outside their corridor pieces."""
    bands, corridor, _ = _layered_contract(82.5)
    ovs = tuple(
        OperationalVolume(p.time_start, p.time_end, p.footprint.buffer(3.0), 77.5, 87.5) for p in corridor
    )
    contract = layer_altitudes(Contract(ovs), bands, MARGIN)
    assert corridor_violations(contract, corridor, margin_m=3.0) == []


def test_one_layer_by_default_and_intents_with_their_own_band_stay_unlayered():
    st = Settings()
    assert st.planning.altitude_layers == 1 and st.planning.vicinity_m == 1000.0
    assert service_bands(st, False, W, E) is None
    four = replace(st, planning=st.planning.model_copy(update={"altitude_layers": 4}))
    b = service_bands(four, False, W, E)
    assert b is not None and b.cruise == (75.0, 90.0) and b.envelope == (60.0, 90.0)
    assert b.slack_m == st.planning.footprint_margin_m
    assert service_bands(four, True, W, E) is None
    assert own_band({"altitude_lower_m": 50.0}) and not own_band({"cruise_speed_mps": 20.0})
