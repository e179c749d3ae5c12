"""/healthz (the process answers) and /readyz (database, migrations, workers)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.api.deps import Ctx
from app.api.schemas import Health
from app.services.operations.readiness import readiness

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Any:
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health}})
def readyz(ctx: Ctx) -> Any:
    ready = readiness(ctx)
    body = Health(status="ok" if ready.ok else "unavailable", checks=dict(ready.checks))
    return JSONResponse(body.model_dump(), status_code=200 if ready.ok else 503)
