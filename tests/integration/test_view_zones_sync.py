"""A zones-only sync (AirspaceView.sync(occupancy=False)): what a contract worker's commit needs.

The commit proves a contract against the active constraints and checks the others' volumes in
PostGIS, so the worker brings only the constraints up to the lock, not the occupancy index. The
constraints must then be exactly current, the occupancy left where it stood (its sequence too, so no
change is ever skipped), and the next full sync must apply every change it skipped.
"""

from __future__ import annotations

from shapely.geometry import box

from app.services.airspace.constraints import (
    add_constraint_and_propagate,
    change_constraint,
    delete_constraint,
)
from app.services.airspace_view import AirspaceView
from app.services.operations.submit import submit_operation
from app.services.records.airspace import Extent4D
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


def _sync(container, view: AirspaceView, occupancy: bool) -> None:
    with container.ctx.uow() as uow:
        view.sync(uow, uow.state.peek(), occupancy=occupancy)


def _constraint_ids(view: AirspaceView) -> set[str]:
    return {z.id for z in view.airspace.nfzs if z.id.startswith("constraint-")}


def test_a_zones_only_sync_brings_the_constraints_and_leaves_the_occupancy(container):
    ctx = container.ctx
    first = submit_operation(ctx, _intent(0))
    worker = AirspaceView(container.settings.planning)
    _sync(container, worker, occupancy=True)
    stood = worker.seq
    assert first.state is OperationState.PLANNED and worker.index.obstacles(str(first.id))

    second = submit_operation(ctx, _intent(5))
    frame = worker.base_airspace.frame
    c = worker.base_airspace.bounds.centroid
    area = frame.geometry_to_wgs84(box(c.x - 300, c.y - 300, c.x + 300, c.y + 300))
    rec, _ = add_constraint_and_propagate(ctx, "closure", Extent4D(area, at(hours=1), at(hours=2)))

    _sync(container, worker, occupancy=False)
    assert _constraint_ids(worker) == {f"constraint-{rec.id}"}  # the constraint is current
    assert worker.seq == stood  # the occupancy did not move: its next full sync reads what it skipped
    assert not worker.index.obstacles(str(second.id))

    delete_constraint(ctx, rec.id)
    _sync(container, worker, occupancy=False)
    assert _constraint_ids(worker) == set()

    _sync(container, worker, occupancy=True)  # the full sync applies everything it skipped
    with ctx.uow() as uow:
        assert worker.seq == uow.state.peek().seq
    assert worker.index.obstacles(str(second.id)) and worker.index.obstacles(str(first.id))
    assert _constraint_ids(worker) == set()


def test_a_full_sync_after_zones_only_ones_sees_a_constraint_added_in_between(container):
    ctx = container.ctx
    worker = AirspaceView(container.settings.planning)
    _sync(container, worker, occupancy=True)
    frame = worker.base_airspace.frame
    c = worker.base_airspace.bounds.centroid
    area = frame.geometry_to_wgs84(box(c.x - 300, c.y - 300, c.x + 300, c.y + 300))
    _sync(container, worker, occupancy=False)
    rec, _ = add_constraint_and_propagate(ctx, "closure", Extent4D(area, at(hours=1), at(hours=2)))
    submit_operation(ctx, _intent(1))
    _sync(container, worker, occupancy=True)  # never zones-synced past the constraint: the full sync reads it
    assert _constraint_ids(worker) == {f"constraint-{rec.id}"}


def test_a_constraint_changed_in_place_gives_the_planner_its_new_shape(container):
    ctx = container.ctx
    worker = AirspaceView(container.settings.planning)
    _sync(container, worker, occupancy=True)
    frame = worker.base_airspace.frame
    c = worker.base_airspace.bounds.centroid
    first = frame.geometry_to_wgs84(box(c.x - 300, c.y - 300, c.x + 300, c.y + 300))
    rec, _ = add_constraint_and_propagate(ctx, "closure", Extent4D(first, at(hours=1), at(hours=2)))
    _sync(container, worker, occupancy=True)
    before = worker.planner()
    moved = frame.geometry_to_wgs84(box(c.x + 1000, c.y - 300, c.x + 1600, c.y + 300))
    change_constraint(ctx, rec.id, "closure", Extent4D(moved, at(hours=1), at(hours=2)))  # same id
    _sync(container, worker, occupancy=True)
    after = worker.planner()
    assert after is not before
    (zone,) = [z for z in after.airspace.nfzs if z.id == f"constraint-{rec.id}"]
    assert zone.polygon.centroid.x > c.x + 1000  # the new place, not the old one


def test_a_view_far_behind_reloads_to_what_a_rebuild_holds(container, monkeypatch):
    """Beyond RELOAD_AFTER_CHANGES changes behind, a sync reads the live occupancy afresh (keeping its
    planner): the same obstacles, pad slots and sequence as a view rebuilt from scratch."""
    import app.services.airspace_view as view_module

    ctx = container.ctx
    worker = AirspaceView(container.settings.planning)
    _sync(container, worker, occupancy=True)
    planner = worker.planner()
    first = submit_operation(ctx, _intent(0))
    monkeypatch.setattr(view_module, "RELOAD_AFTER_CHANGES", 2)
    ops = [submit_operation(ctx, _intent(k)) for k in (3, 6, 9)]
    kinds: list[str] = []

    class Seen:
        def view_synced(self, kind: str, seconds: float) -> None:
            kinds.append(kind)

    worker.metrics = Seen()
    _sync(container, worker, occupancy=True)
    assert kinds == ["reload"]
    fresh = AirspaceView(container.settings.planning)
    _sync(container, fresh, occupancy=True)
    assert worker.seq == fresh.seq
    assert worker.planner() is planner  # same airspace and constraints: the planner is kept
    for op in [first, *ops]:
        mine, theirs = worker.index.obstacles(str(op.id)), fresh.index.obstacles(str(op.id))
        assert len(mine) == len(theirs) > 0
        assert sorted(o.time_start for o in mine) == sorted(o.time_start for o in theirs)
        assert sorted((s.pad, s.start) for s in worker.pads.of(str(op.id))) == sorted(
            (s.pad, s.start) for s in fresh.pads.of(str(op.id))
        )


def test_a_contract_commits_while_another_thread_holds_the_views_mutex(container):
    """A contract job syncs only the constraints, under the view's zones_mutex: it is decided while
    another thread of the process holds the view's mutex (a re-plan's search or catch-up can hold it for
    seconds), instead of waiting for it."""
    import threading

    from app.services.operations.contract_job import generate_contract
    from tests.scripted_sim import ScriptedSimulator

    ctx = container.ctx
    op = submit_operation(ctx, _intent(0))
    held, release = threading.Event(), threading.Event()

    def holder() -> None:
        with ctx.view.mutex:
            held.set()
            release.wait(60)

    threading.Thread(target=holder, daemon=True).start()
    assert held.wait(5)
    decided: dict[str, object] = {}
    job = threading.Thread(
        target=lambda: decided.update(state=generate_contract(ctx, ScriptedSimulator(), op.id)), daemon=True
    )
    job.start()
    job.join(30)
    done_while_held = decided.get("state")
    release.set()
    job.join(30)
    assert done_while_held is OperationState.ACCEPTED  # decided while the mutex was held


def test_a_processs_contract_commits_queue_in_the_process_not_in_the_database(container):
    """While one zones-only locked() (a contract commit) holds the airspace lock, a second one of the same
    process waits at the process's turnstile: no backend of this database waits in PostgreSQL's lock
    queue, where a POST of the API would wait behind every commit queued there."""
    import threading
    import time

    from sqlalchemy import text

    ctx = container.ctx
    submit_operation(ctx, _intent(0))  # the view loaded
    inside, release, second_in = threading.Event(), threading.Event(), threading.Event()

    def commit(mark: threading.Event, wait: threading.Event | None) -> None:
        with ctx.locked(index=False, constraints=True):
            mark.set()
            if wait is not None:
                wait.wait(30)

    a = threading.Thread(target=commit, args=(inside, release), daemon=True)
    a.start()
    assert inside.wait(10)
    b = threading.Thread(target=commit, args=(second_in, None), daemon=True)
    b.start()
    time.sleep(1.0)
    with container.engine.connect() as conn:
        waiting = conn.execute(
            text(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database()"
                " AND wait_event_type = 'Lock'"
            )
        ).scalar_one()
    assert not second_in.is_set()
    release.set()
    a.join(10)
    b.join(10)
    assert second_in.is_set()
    assert waiting == 0
