"""A contract job the database dropped under it is run again (after a wait, up to the attempts), while
any other error fails it."""

from __future__ import annotations

import psycopg
import sqlalchemy.exc

from app.adapters.jobs import make_app
from app.services.records.operations import CONTRACT_TASK
from tests.conftest import make_settings


class _Job:
    def __init__(self, attempts: int) -> None:
        self.attempts = attempts


def test_database_errors_are_retried_and_others_are_not():
    settings = make_settings("postgresql://postgres@127.0.0.1:5432/unused")
    task = make_app(settings, lambda op, attempt: None).tasks[CONTRACT_TASK]
    strategy = task.retry_strategy
    assert strategy is not None
    dropped = sqlalchemy.exc.OperationalError("SELECT 1", {}, psycopg.OperationalError("server closed"))
    first = strategy.get_retry_decision(exception=dropped, job=_Job(1))
    assert first is not None and first.retry_at is not None  # run again later
    assert strategy.get_retry_decision(exception=ValueError("bug"), job=_Job(1)) is None
    last = settings.worker.max_attempts
    assert strategy.get_retry_decision(exception=dropped, job=_Job(last)) is None  # attempts are bounded
