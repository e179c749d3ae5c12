"""/healthz (the process answers) and /readyz (database, migrations, workers)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse
from sqlalchemy import text

from app.adapters.db.migrate import current_revision, head_revision
from app.adapters.db.repositories import JobRepository
from app.api.deps import container
from app.api.schemas import Health
from app.bootstrap import Container

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Any:
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health}})
def readyz(c: Container = Depends(container)) -> Any:
    checks: dict[str, Any] = {}
    try:
        with c.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
            checks["database"] = "ok"
            rev, head = current_revision(conn), head_revision()
            checks["migrations"] = "ok" if rev == head else f"at {rev}, head is {head}"
            workers = JobRepository(conn).live_workers(c.settings.api.worker_alive_s)
            checks["workers"] = workers
    except Exception as exc:  # any database failure means not ready
        checks["database"] = f"unavailable: {type(exc).__name__}"
    ok = checks.get("database") == "ok" and checks.get("migrations") == "ok" and checks.get("workers", 0) > 0
    body = Health(status="ok" if ok else "unavailable", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ok else 503)
