"""Altitude layers in the service (``PLANNING_ALTITUDE_LAYERS=4``): an intent without its own band is
stored with its envelope [lo, layer_hi], its corridor pieces and its contract's OVs each with the band
of the vicinity rule, and the contract job accepts it; an intent with its own band keeps it."""

from __future__ import annotations

from dataclasses import replace

import pytest

from app.bootstrap import build
from app.services.operations import submit
from app.services.operations.contract_job import generate_contract
from app.services.operations.layers import op_bands
from app.services.records.operations import Endpoint, Intent, OperationState, VolumeKind
from tests.conftest import make_settings
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import at

pytestmark = pytest.mark.db


@pytest.fixture
def layered(fresh_db):
    st = make_settings(fresh_db)
    st = replace(st, planning=st.planning.model_copy(update={"altitude_layers": 4, "vicinity_m": 300.0}))
    c = build(st)
    yield c
    c.close()


def _intent(**band) -> Intent:
    t = at(hours=3)
    return Intent(
        origin=Endpoint(vertiport="0"),
        destination=Endpoint(vertiport="2"),
        earliest_departure=t,
        latest_departure=t + 300,
        cruise_speed_mps=15.0,
        **band,
    )


def _bands(recs) -> set[tuple[float, float]]:
    return {(r.altitude_lower_m, r.altitude_upper_m) for r in recs}


def test_a_layered_intent_reserves_and_commits_by_the_vicinity_rule(layered):
    ctx = layered.ctx
    rec = submit.submit_operation(ctx, _intent())
    assert rec.state is OperationState.PLANNED
    bands = op_bands(ctx, rec)
    assert bands is not None
    assert (rec.altitude_lower_m, rec.altitude_upper_m) == bands.envelope
    assert bands.envelope[0] == 60.0 and bands.cruise[1] - bands.cruise[0] == pytest.approx(15.0)
    with ctx.uow() as uow:
        assert _bands(uow.volumes.of(rec.id, VolumeKind.RESERVATION)) == {bands.vicinity, bands.cruise}
    assert generate_contract(ctx, ScriptedSimulator(), rec.id) is OperationState.ACCEPTED
    frame = ctx.view.base_airspace.frame
    with ctx.uow() as uow:
        ovs = uow.volumes.of(rec.id, VolumeKind.CONTRACT)
        op = uow.operations.get(rec.id)
    assert op is not None and op.state is OperationState.ACCEPTED
    assert _bands(ovs) == {bands.vicinity, bands.cruise}
    for v in ovs:
        assert (v.altitude_lower_m, v.altitude_upper_m) == bands.band_of(frame.geometry_to_local(v.footprint))


def test_an_intent_with_its_own_band_is_not_layered(layered):
    ctx = layered.ctx
    rec = submit.submit_operation(ctx, _intent(altitude_lower_m=70.0, altitude_upper_m=110.0))
    assert rec.state is OperationState.PLANNED
    assert op_bands(ctx, rec) is None
    with ctx.uow() as uow:
        assert _bands(uow.volumes.of(rec.id, VolumeKind.RESERVATION)) == {(70.0, 110.0)}
