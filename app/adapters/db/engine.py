"""SQLAlchemy engine (psycopg 3 driver) and plain psycopg connections for LISTEN."""

from __future__ import annotations

import psycopg
from sqlalchemy import Engine, create_engine

from app.settings import DatabaseSettings


def make_engine(settings: DatabaseSettings) -> Engine:
    """A pooled engine; ``pool_pre_ping`` makes a restarted database a transient error, not a dead pool."""
    return create_engine(
        settings.sqlalchemy_url,
        pool_size=settings.pool_size,
        max_overflow=settings.pool_size,
        pool_pre_ping=True,
        connect_args={"connect_timeout": int(max(1, settings.connect_timeout_s))},
    )


def listen_connection(settings: DatabaseSettings) -> psycopg.Connection:
    """An autocommit psycopg connection, for LISTEN/NOTIFY."""
    return psycopg.connect(
        settings.url, autocommit=True, connect_timeout=int(max(1, settings.connect_timeout_s))
    )
