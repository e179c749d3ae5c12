"""Migration 0105 on a database holding data: migrate to 0104, store rows, upgrade, and find them all in
the partitioned tables (their own day partitions, ids and sequences kept, GiST per partition)."""

from __future__ import annotations

import json
import time
import uuid

import psycopg
import pytest
from alembic import command
from psycopg import sql

from app.adapters.db.migrate import alembic_config
from app.settings import DatabaseSettings
from tests.conftest import _admin_url, _with_db

pytestmark = pytest.mark.db

DAY = 86400.0


@pytest.fixture
def db_at_0104():
    name = f"uam_test_mig_{uuid.uuid4().hex[:8]}"
    admin = _with_db(_admin_url(), "postgres")
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = _with_db(_admin_url(), name)
    try:
        command.upgrade(alembic_config(DatabaseSettings(url=url).sqlalchemy_url), "0104")
        yield url
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))


def ts(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime(t))


def test_0105_moves_existing_rows_into_partitions(db_at_0104):
    now = time.time()
    old = now - 3 * DAY
    op = uuid.uuid4()
    with psycopg.connect(db_at_0104, autocommit=True) as conn:
        conn.execute(
            "INSERT INTO operations (id, owner, state, ovn, intent, origin, destination, earliest_departure, "
            "latest_departure, cruise_speed_mps, aircraft_type, altitude_lower_m, altitude_upper_m, "
            "monte_carlo, deadline_at, seq) VALUES (%s, 'alice', 'Accepted', 'ovn', '{}', "
            "ST_GeomFromText('POINT(-77 38.9)', 4326), ST_GeomFromText('POINT(-77.01 38.9)', 4326), "
            "%s, %s, 15, 'generic', 60, 120, '{}', %s, 1)",
            (op, ts(now), ts(now + 60), ts(now + 600)),
        )
        for k, (t0, t1) in enumerate([(old, old + 60), (now + 60, now + 120)]):
            conn.execute(
                "INSERT INTO volumes (operation_id, kind, ordinal, footprint, during, altitude_lower_m, "
                "altitude_upper_m, seq) VALUES (%s, 'contract', %s, "
                "ST_GeomFromText('POLYGON((-77 38.9,-77.01 38.9,-77.01 38.91,-77 38.9))', 4326), "
                "tstzrange(%s, %s, '[)'), 60, 120, 1)",
                (op, k, ts(t0), ts(t1)),
            )
        conn.execute(
            "INSERT INTO telemetry (operation_id, time, position, altitude_m, conforming) "
            "VALUES (%s, %s, ST_GeomFromText('POINT(-77 38.9)', 4326), 90, true)",
            (op, ts(old)),
        )
        conn.execute(
            "INSERT INTO operator_events (owner, operation_id, kind, payload, time) "
            "VALUES ('alice', %s, 'state', %s, %s)",
            (op, json.dumps({"to": "Accepted"}), ts(old)),
        )
        conn.execute(
            "INSERT INTO uss_outbox (peer_base_url, operational_intent_id, payload, created_at) "
            "VALUES ('http://peer', %s, '{}', %s)",
            (op, ts(old)),
        )
        before = {
            t: conn.execute(f"SELECT max(id) FROM {t}").fetchone()[0]
            for t in ("volumes", "operator_events", "uss_outbox")
        }

    command.upgrade(alembic_config(DatabaseSettings(url=db_at_0104).sqlalchemy_url), "0105")

    day = time.strftime("%Y%m%d", time.gmtime(old))
    with psycopg.connect(db_at_0104, autocommit=True) as conn:
        kinds = dict(
            conn.execute(
                "SELECT relname, relkind FROM pg_class WHERE relname = ANY(%s)",
                (["volumes", "telemetry", "operator_events", "uss_outbox"],),
            ).fetchall()
        )
        assert set(kinds.values()) == {"p"}, kinds  # all four partitioned
        for table in ("telemetry", "operator_events", "uss_outbox"):  # in their day's partition
            assert conn.execute(f"SELECT count(*) FROM {table}_p{day}").fetchone()[0] == 1, table
            assert conn.execute(f"SELECT count(*) FROM {table}_default").fetchone()[0] == 0, table
        assert conn.execute(f"SELECT count(*) FROM volumes_p{day}").fetchone()[0] == 1
        assert conn.execute("SELECT count(*) FROM volumes WHERE ends_at > now()").fetchone()[0] == 1
        ends = conn.execute(
            "SELECT extract(epoch FROM ends_at) FROM operations WHERE id = %s", (op,)
        ).fetchone()
        assert abs(float(ends[0]) - (now + 120)) < 1.0  # the last nominal volume's end
        # every partition has the 4D GiST, under the parent index's name
        gist = conn.execute(
            "SELECT tablename, indexname FROM pg_indexes "
            "WHERE indexdef LIKE '%%USING gist (footprint, during, kind)%%'"
        ).fetchall()
        assert ("volumes_p" + day, f"volumes_4d_gist_p{day}") in gist
        parts = conn.execute(
            "SELECT count(*) FROM pg_inherits WHERE inhparent = 'volumes'::regclass"
        ).fetchone()[0]
        assert len([g for g in gist if g[0].startswith("volumes_")]) == parts
        # ids and sequences kept: a new row continues after the old ones
        for table, last in before.items():
            ids = [r[0] for r in conn.execute(f"SELECT id FROM {table}").fetchall()]
            assert last in ids
            assert conn.execute(f"SELECT nextval('{table}_id_seq')").fetchone()[0] > last
        fks = conn.execute(
            "SELECT conrelid::regclass::text FROM pg_constraint WHERE contype = 'f' "
            "AND confrelid = 'operations'::regclass AND conparentid = 0"
        ).fetchall()
        assert {"volumes", "operator_events"} <= {f[0] for f in fks}
