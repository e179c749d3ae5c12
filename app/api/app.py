"""FastAPI app factory: the container (engine, airspace view) opens and closes in the lifespan."""

from __future__ import annotations

import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio
from fastapi import Depends, FastAPI

from app.api import routes_uss
from app.api.auth import AIRSPACE_ACCESS, OPERATOR_ACCESS, install_auth, start_auth
from app.api.errors import install_error_handlers
from app.api.limits import BodySizeLimitMiddleware
from app.api.observe import RequestIdMiddleware, bind_path_ids
from app.api.observe import router as metrics_router
from app.api.routes import airspace, flight_planning, health, map, operations, vertiports
from app.api.routes import events as event_routes
from app.api.routes import flight as flight_routes
from app.api.routes import uss_telemetry as uss_telemetry_routes
from app.bootstrap import Container, build
from app.domain.planning.warmup import warm_kernels
from app.settings import Settings, load_settings

DESCRIPTION = """Strategic deconfliction for urban air mobility: one-shot A* routes through a shared
airspace and Monte-Carlo ellipse operational-volume contracts. Submit an intent with `POST /operations`;
a worker fits its contract, which is checked against every committed volume before it is Accepted.
Errors are RFC 9457 `application/problem+json`."""


def create_app(settings: Settings | None = None, container: Container | None = None) -> FastAPI:
    """The API. With ``container`` the caller owns it; otherwise the lifespan builds and closes one."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        own = container is None
        start_auth(app)  # refuse to start without a key in production; warn loudly in dev modes
        app.state.container = container or build(conf)
        # new intents are planned on at most API_PLANNING_THREADS threads; more POSTs wait here without
        # holding one of the threads the reads run on (the view's mutex lets one search run at a time)
        app.state.planning = anyio.CapacityLimiter(conf.api.planning_threads)
        warm_kernels()  # the planner's compiled kernels, before the first plan needs them
        # Everything loaded so far (libraries, settings, the container) lives as long as the process:
        # move it out of the collector's reach, so a full collection scans only what requests leave
        # behind (about 150 ms -> a few ms a gen-2 pass on the telemetry ingest benchmark).
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            if own:
                app.state.container.close()

    app = FastAPI(
        title="UAM strategic deconfliction",
        version="0.1.0",
        description=DESCRIPTION,
        lifespan=lifespan,
        dependencies=[Depends(bind_path_ids)],  # {operation_id} on the request's log lines
    )
    install_error_handlers(app)
    # Bearer-token auth (issue 5): every endpoint but health and the static map page needs a token.
    conf = container.settings if container is not None else (settings or load_settings())
    install_auth(app, conf.auth)
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=conf.limits.max_body_bytes)
    # outermost: X-Request-ID on every answer, and (METRICS_ENABLED) the HTTP histogram
    app.add_middleware(RequestIdMiddleware, measure=conf.observability.metrics_enabled)
    app.include_router(operations.router, dependencies=[Depends(OPERATOR_ACCESS)])
    app.include_router(airspace.router, dependencies=[Depends(AIRSPACE_ACCESS)])
    app.include_router(vertiports.router, dependencies=[Depends(AIRSPACE_ACCESS)])  # pads and slots
    app.include_router(routes_uss.router)
    app.include_router(routes_uss.lifecycle_router, dependencies=[Depends(OPERATOR_ACCESS)])
    app.include_router(uss_telemetry_routes.router)  # F3548 telemetry of off-nominal intents (issue 12)
    app.include_router(flight_routes.router, dependencies=[Depends(OPERATOR_ACCESS)])  # in flight
    app.include_router(event_routes.router, dependencies=[Depends(OPERATOR_ACCESS)])  # GET /events (SSE)
    app.include_router(flight_planning.router)  # InterUSS flight_planning v1 (scopes per endpoint)
    app.include_router(health.router)
    app.include_router(map.router)  # the offline /map page (app/api/static)
    if conf.observability.metrics_enabled:
        app.include_router(metrics_router)  # GET /metrics, on the API's port (README, "Operating")
    return app
