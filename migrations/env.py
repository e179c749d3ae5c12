"""Alembic environment: online migrations against ``DATABASE_URL`` (or a URL passed by the caller)."""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine, pool

from app.settings import DatabaseSettings

config = context.config


def _url() -> str:
    url = config.attributes.get("sqlalchemy_url") or config.get_main_option("sqlalchemy.url")
    return url or DatabaseSettings().sqlalchemy_url


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        context.configure(connection=connection)
        with context.begin_transaction():
            context.run_migrations()
        return
    engine = create_engine(_url(), poolclass=pool.NullPool)
    with engine.connect() as conn:
        context.configure(connection=conn)
        with context.begin_transaction():
            context.run_migrations()
    engine.dispose()


if context.is_offline_mode():
    raise SystemExit("offline migrations are not supported; run `python -m app migrate`")
run_migrations_online()
