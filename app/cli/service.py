"""Service sub-commands: migrate, serve, worker, import-airspace, openapi."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.cli import CliError
from app.observability.logs import configure as configure_logs


def _migrate(args: argparse.Namespace) -> int:
    from app.adapters.db.migrate import head_revision, upgrade_to_head
    from app.settings import load_settings

    settings = load_settings()
    try:
        upgrade_to_head(settings.database.sqlalchemy_url)
    except Exception as exc:  # connection refused, missing extension, ...
        raise CliError(f"migration failed: {str(exc).splitlines()[0]}") from None
    print(f"database at revision {head_revision()}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.api.app import create_app
    from app.settings import load_settings

    settings = load_settings()
    host = args.host or settings.api.host
    port = args.port or settings.api.port
    configure_logs(settings.observability.log_format, settings.observability.log_level)
    if settings.auth.mode == "jwt":  # a production server without a signing key: one line, exit 2
        from app.api.auth import build_verifier

        try:
            build_verifier(settings.auth)
        except ValueError as exc:
            raise CliError(str(exc)) from None
    # uvloop + httptools (uvicorn[standard]): about twice the request rate of the pure-Python h11 stack
    uvicorn.run(  # log_config=None: uvicorn's loggers go through ours (JSON lines, request ids)
        create_app(settings),
        host=host,
        port=port,
        log_level=args.log_level,
        log_config=None,
        loop="uvloop",
        http="httptools",
    )
    return 0


def _worker(args: argparse.Namespace) -> int:
    from app.bootstrap import run_worker
    from app.settings import load_settings

    settings = load_settings()
    configure_logs(settings.observability.log_format, settings.observability.log_level)
    run_worker(settings)
    return 0


def _import_airspace(args: argparse.Namespace) -> int:
    from app.bootstrap import build
    from app.services.airspace.importing import current_airspace, import_airspace
    from app.services.errors import InvalidInput, NoAirspace

    path = Path(args.path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise CliError(f"cannot read {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"{path} is not valid JSON: {exc}") from None
    container = build(role="cli")
    try:
        if args.if_empty:
            try:
                airspace_id, _, _ = current_airspace(container.ctx)
                print(f"airspace {airspace_id} already loaded; not importing {path}")
                return 0
            except NoAirspace:
                pass
        try:
            airspace_id, airspace = import_airspace(container.ctx, doc)
        except InvalidInput as exc:
            raise CliError(f"{path}: " + "; ".join(exc.problems)) from None
    finally:
        container.close()
    print(
        f"imported airspace {airspace_id} {airspace.name!r}: {len(airspace.vertiports)} vertiports, "
        f"{len(airspace.nfzs)} NFZs"
    )
    return 0


def _openapi(args: argparse.Namespace) -> int:
    from app.api.openapi import openapi_document

    text = json.dumps(openapi_document(), indent=2, sort_keys=True) + "\n"
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("migrate", help="apply the database migrations (Alembic upgrade head)")
    p.set_defaults(handler=_migrate)

    p = sub.add_parser("serve", help="run the HTTP API (uvicorn)")
    p.add_argument("--host", default=None, help="bind address (default API_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default API_PORT or 8000)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(handler=_serve)

    p = sub.add_parser("worker", help="run a contract worker (procrastinate + BlueSky)")
    p.set_defaults(handler=_worker)

    p = sub.add_parser("import-airspace", help="import a scenario GeoJSON as the airspace in force")
    p.add_argument("path", help="scenario GeoJSON file")
    p.add_argument("--if-empty", action="store_true", help="only when no airspace is loaded yet")
    p.set_defaults(handler=_import_airspace)

    p = sub.add_parser("openapi", help="write the OpenAPI document generated from the app")
    p.add_argument("--output", default="-", help="file to write (default: stdout)")
    p.set_defaults(handler=_openapi)
