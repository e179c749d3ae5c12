"""A new intent is searched without the airspace lock and checked under it (``PLANNING_SUBMIT_SEARCH_TRIES``).

Two service containers on one real PostGIS stand for two API processes. While process A's search of an
intent runs (outside the lock), process B plans and stores the same intent: the same shortest route at
the same departure. Under the lock, A's final check must see B's corridor and search again; what A
stores must be clear of B by the planner's own check in a third, freshly synced process.
"""

from __future__ import annotations

import logging

import pytest

from app.bootstrap import build
from app.domain.planning.route import Route
from app.services.operations import submit
from app.services.records.operations import Endpoint, Intent, OperationState
from tests.conftest import make_settings
from tests.timeutil import at

pytestmark = pytest.mark.db


def test_a_commit_during_the_search_sends_the_intent_back_to_search(fresh_db, monkeypatch, caplog):
    a, b, c = (build(make_settings(fresh_db)) for _ in range(3))
    try:
        t = at(hours=3)
        intent = Intent(
            origin=Endpoint(vertiport="0"),
            destination=Endpoint(vertiport="2"),
            earliest_departure=t,
            latest_departure=t + 300,
            cruise_speed_mps=15.0,
        )
        original = submit._search
        found_by_a: list[Route] = []
        stored_by_b = []

        def search(ctx, req):
            found = original(ctx, req)
            if ctx is a.ctx:
                found_by_a.append(found)
                if not stored_by_b:  # B commits while A's first search is still outside the lock
                    stored_by_b.append(submit.submit_operation(b.ctx, intent))
            return found

        monkeypatch.setattr(submit, "_search", search)
        with caplog.at_level(logging.INFO, logger=submit.__name__):
            rec_a = submit.submit_operation(a.ctx, intent)
        rec_b = stored_by_b[0]
        assert rec_b.state is OperationState.PLANNED and rec_a.state is OperationState.PLANNED
        first = found_by_a[0]
        assert isinstance(first, Route) and first.departure == rec_b.departure  # the same slot as B's
        assert len(found_by_a) == 2, "the route B's commit met must be searched again"
        assert "a commit met the new intent's route" in caplog.text
        final = found_by_a[-1]
        assert isinstance(final, Route) and final.departure == rec_a.departure
        # what A stored is clear of B by the planner's own check, in a process synced afresh
        with c.ctx.uow() as uow:
            c.ctx.view.sync(uow, uow.state.peek())
        index = c.ctx.view.index
        index.remove(str(rec_a.id))
        assert str(rec_b.id) in index.owners()
        band = (rec_a.altitude_lower_m, rec_a.altitude_upper_m)
        assert c.ctx.view.planner().still_clear(final, index, band)
        assert not c.ctx.view.planner().still_clear(first, index, band), (
            "A's first route must meet B's corridor (else this test proves nothing)"
        )
    finally:
        for x in (a, b, c):
            x.close()
