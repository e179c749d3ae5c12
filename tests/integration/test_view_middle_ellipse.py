"""A view sync reads only each contract volume's middle ellipse (for_operations(middle_ellipse=True)).

An occupancy obstacle keeps the ellipse sampled nearest the middle of its OV's window; the database now
picks it, so the sync parses one ellipse per volume instead of ten or more. The obstacles built from
that read must be exactly those built from every ellipse: checked on contracts fitted by the service
and on a volume whose middle falls exactly halfway between two ellipses (the first wins, as Python's
min() has it).
"""

from __future__ import annotations

import pytest
import shapely

from app.services.conversions import obstacles_by_owner
from app.services.operations.contract_job import generate_contract
from app.services.operations.submit import submit_operation
from app.services.records.operations import (
    Endpoint,
    Intent,
    OperationState,
    VolumeKind,
    VolumeRecord,
)
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import at

pytestmark = pytest.mark.db


def _intent(o: str, d: str, t: float) -> Intent:
    return Intent(
        origin=Endpoint(vertiport=o),
        destination=Endpoint(vertiport=d),
        earliest_departure=t,
        latest_departure=t + 300,
        cruise_speed_mps=15.0,
        monte_carlo={"aircraft": 9, "seed": 1},
    )


def _key(o) -> tuple:
    return (
        shapely.to_wkb(o.footprint),
        o.time_start,
        o.time_end,
        o.altitude_lower_m,
        o.altitude_upper_m,
        o.mean,
        o.cov,
    )


def _both(ctx, ids):
    frame = ctx.view.base_airspace.frame
    with ctx.uow() as uow:
        every = uow.volumes.for_operations(ids)
        middle = uow.volumes.for_operations(ids, middle_ellipse=True)
    return dict(obstacles_by_owner(every, frame)), dict(obstacles_by_owner(middle, frame)), every, middle


def test_the_middle_ellipse_read_gives_the_same_obstacles(container):
    ctx = container.ctx
    ops = [
        submit_operation(ctx, _intent(o, d, at(hours=3) + 400 * k))
        for k, (o, d) in enumerate([("0", "2"), ("4", "5")])
    ]
    for op in ops:
        assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    ids = [op.id for op in ops]
    full, lean, every, middle = _both(ctx, ids)
    assert sum(len(v) for v in every.values()) > 10
    assert any(len(r.ellipses) > 1 for recs in every.values() for r in recs)  # more than one to pick from
    assert all(len(r.ellipses) <= 1 for recs in middle.values() for r in recs)
    assert any(o.mean is not None for obs in full.values() for o in obs)
    for owner in full:
        assert [_key(o) for o in full[owner]] == [_key(o) for o in lean[owner]]


def test_a_tie_between_two_ellipses_goes_to_the_first(container):
    ctx = container.ctx
    op = submit_operation(ctx, _intent("0", "2", at(hours=5)))
    frame = ctx.view.base_airspace.frame
    t0 = float(int(at(hours=5)))
    lon, lat = frame.to_wgs84(0.0, 0.0)

    def ellipse(t: float, var: float) -> dict:
        return {"t": t, "z": 2.0, "cov": [[var, 0.0], [0.0, var]], "mean": [float(lon), float(lat)]}

    # window [t0, t0 + 10]: middle t0 + 5, exactly 0.5 s from both t0 + 4.5 and t0 + 5.5
    ellipses = [
        ellipse(t0 + 1.0, 1.0),
        ellipse(t0 + 5.5, 2.0),
        ellipse(t0 + 4.5, 3.0),
        ellipse(t0 + 9.0, 4.0),
    ]
    rec = VolumeRecord(
        operation_id=op.id,
        kind=VolumeKind.CONTRACT,
        ordinal=0,
        footprint=frame.geometry_to_wgs84(shapely.box(-50, -50, 50, 50)),
        time_start=t0,
        time_end=t0 + 10.0,
        altitude_lower_m=30.0,
        altitude_upper_m=120.0,
        ellipses=ellipses,
    )
    with ctx.locked() as uow:
        uow.volumes.replace(op.id, [rec], uow.next_seq())
    full, lean, _, middle = _both(ctx, [op.id])
    (picked,) = middle[op.id][0].ellipses
    assert picked["cov"][0][0] == 2.0  # the first of the two at the same distance
    assert [_key(o) for o in full[str(op.id)]] == [_key(o) for o in lean[str(op.id)]]
    assert full[str(op.id)][0].cov == ((2.0, 0.0), (0.0, 2.0))
