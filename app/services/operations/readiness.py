"""Use case: is this process ready to serve (database up, schema at head, workers alive)?"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.services.context import ServiceContext


@dataclass(frozen=True)
class Readiness:
    """``checks``: database ("ok" or why not), migrations ("ok" or the revisions), workers (alive)."""

    ok: bool
    checks: dict[str, str | int] = field(default_factory=dict)


def readiness(ctx: ServiceContext) -> Readiness:
    """Ready when the database answers, its schema is at the head revision and a worker heart-beats."""
    checks: dict[str, str | int] = {}
    try:
        with ctx.uow() as uow:
            rev, head = uow.schema_revisions()
            checks["database"] = "ok"
            checks["migrations"] = "ok" if rev == head else f"at {rev}, head is {head}"
            checks["workers"] = uow.jobs.live_workers(ctx.settings.api.worker_alive_s)
    except Exception as exc:  # any database failure means not ready
        checks["database"] = f"unavailable: {type(exc).__name__}"
    workers = checks.get("workers", 0)
    ok = (
        checks.get("database") == "ok"
        and checks.get("migrations") == "ok"
        and isinstance(workers, int)
        and workers > 0
    )
    return Readiness(ok=ok, checks=checks)
