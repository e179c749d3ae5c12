"""A process's own stored intent goes into its view as a sync would read it back (AirspaceView.apply_own).

After ``POST /operations`` stores an intent, the API's view already holds its reservation and pad slots
and stands at the new sequence number, so the next sync does not read them from the database again.
What it holds must be exactly what a view rebuilt from the database holds.
"""

from __future__ import annotations

import shapely

from app.services.airspace_view import AirspaceView
from app.services.operations.submit import submit_operation
from app.services.records.operations import Endpoint, Intent, OperationState
from tests.timeutil import at


def _intent(k: int) -> Intent:
    t = at(hours=24) + 60 * k
    return Intent(
        origin=Endpoint(vertiport="0"),
        destination=Endpoint(vertiport="2"),
        earliest_departure=t,
        latest_departure=t + 300,
        cruise_speed_mps=15.0,
        owner="alice",
    )


def _rebuilt(container) -> AirspaceView:
    view = AirspaceView(container.settings.planning)
    with container.ctx.uow() as uow:
        view.sync(uow, uow.state.peek())
    return view


def _times(o) -> tuple[float, float]:
    return (o.time_start, o.time_end)


def _slots(view: AirspaceView, op_id) -> list[tuple]:
    return sorted((s.vertiport_id, s.pad, s.start, s.end, s.movement) for s in view.pads.of(str(op_id)))


def test_own_writes_are_in_the_view_exactly_as_stored(container):
    ctx = container.ctx
    ops = [submit_operation(ctx, _intent(k)) for k in range(3)]
    assert all(op.state is OperationState.PLANNED for op in ops)
    with ctx.uow() as uow:
        stored_seq = uow.state.peek().seq
    assert ctx.view.seq == stored_seq  # the view stands at its own last write: nothing to read back

    fresh = _rebuilt(container)
    assert fresh.seq == stored_seq
    for op in ops:
        mine, theirs = ctx.view.index.obstacles(str(op.id)), fresh.index.obstacles(str(op.id))
        assert len(mine) == len(theirs) > 0
        for a, b in zip(sorted(mine, key=_times), sorted(theirs, key=_times), strict=True):
            assert shapely.to_wkb(a.footprint) == shapely.to_wkb(b.footprint)  # bit for bit
            assert (a.time_start, a.time_end) == (b.time_start, b.time_end)
            assert (a.altitude_lower_m, a.altitude_upper_m) == (b.altitude_lower_m, b.altitude_upper_m)
        assert _slots(ctx.view, op.id) == _slots(fresh, op.id) != []


def test_a_view_behind_the_write_reads_it_from_the_database(container):
    ctx = container.ctx
    op = submit_operation(ctx, _intent(0))
    before = ctx.view.seq
    assert not ctx.view.apply_own(before + 5, op.id, [], [])  # not the next change: left to the sync
    assert ctx.view.seq == before
