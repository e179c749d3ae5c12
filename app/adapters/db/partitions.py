"""Time partitions (PostgreSQL declarative range partitioning) and their retention, kept by the janitor.

Four tables are partitioned by a time column (migration 0105): ``volumes`` by ``ends_at`` (the end of
the volume's time range), ``telemetry`` by ``time``, ``operator_events`` by ``time`` and ``uss_outbox``
by ``created_at``. Each has a DEFAULT partition (``<table>_default``) so that no insert ever fails for a
missing partition, and range partitions ``<table>_pYYYYMMDD`` (``..tHHMM`` when shorter than a day),
aligned on multiples of the partition length from the epoch (UTC).

:func:`maintain` makes the partitions from one partition before now to ``ahead_s`` after it (rows that
landed in the default partition are moved into a new partition of their range), and drops the
partitions whose range ended more than the retention before now, unless one still holds a row that
matters: a volume, report or event of a live operation, or an outbox notification not yet delivered
or given up. Every partition's indexes are named ``<parent index>_<suffix>`` (the 4D GiST of
``volumes_p20260101`` is ``volumes_4d_gist_p20260101``). The DDL runs under a transaction-scoped
advisory lock (one janitor at a time) and a ``lock_timeout``: a busy table is left for the next round.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime

from sqlalchemy import Connection, Engine, text
from sqlalchemy.exc import OperationalError

log = logging.getLogger(__name__)

#: The partitioned tables and their partition key (a ``timestamptz`` column).
PARTITION_KEYS: dict[str, str] = {
    "volumes": "ends_at",
    "telemetry": "time",
    "operator_events": "time",
    "uss_outbox": "created_at",
}
LIVE_STATES = ("Planned", "Accepted", "Activated", "Nonconforming", "Contingent")
ADVISORY_KEY = 0x75616D70  # pg_advisory_xact_lock(key, table) of partition maintenance ('uamp')

_BOUND = re.compile(r"FROM \('([^']+)'\) TO \('([^']+)'\)")


@dataclass(frozen=True)
class Partition:
    """One range partition: ``[lo, hi)`` in POSIX seconds."""

    name: str
    lo: float
    hi: float


@dataclass
class Maintenance:
    """What one :func:`maintain` call did (partition names)."""

    created: list[str] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)  # past retention, but still holding a row that matters


def partition_name(table: str, lo: float, length_s: int) -> str:
    """``<table>_pYYYYMMDD`` (``_pYYYYMMDDtHHMM`` for partitions shorter than a day)."""
    start = datetime.fromtimestamp(lo, UTC)
    return f"{table}_p{start:%Y%m%d}" if length_s % 86400 == 0 else f"{table}_p{start:%Y%m%dt%H%M}"


def _ts(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat()


def partitions(conn: Connection, table: str) -> list[Partition]:
    """The range partitions of ``table`` (not the default one), oldest first."""
    rows = conn.execute(
        text(
            "SELECT c.relname, pg_get_expr(c.relpartbound, c.oid) AS bound FROM pg_inherits i "
            "JOIN pg_class c ON c.oid = i.inhrelid WHERE i.inhparent = CAST(:t AS regclass)"
        ),
        {"t": table},
    )
    out = []
    for name, bound in rows:
        m = _BOUND.search(bound or "")
        if m is not None:
            lo, hi = (datetime.fromisoformat(x).timestamp() for x in m.groups())
            out.append(Partition(name, lo, hi))
    return sorted(out, key=lambda p: p.lo)


def name_indexes(conn: Connection, partition: str) -> None:
    """Rename the partition's indexes that belong to a parent index to ``<parent index>_<suffix>``."""
    suffix = partition.rsplit("_", 1)[1]
    rows = conn.execute(
        text(
            "SELECT c.relname AS child, p.relname AS parent FROM pg_index x "
            "JOIN pg_class c ON c.oid = x.indexrelid JOIN pg_inherits i ON i.inhrelid = c.oid "
            "JOIN pg_class p ON p.oid = i.inhparent WHERE x.indrelid = CAST(:t AS regclass)"
        ),
        {"t": partition},
    ).all()
    for child, parent in rows:
        wanted = f"{parent}_{suffix}"[:63]
        if child != wanted:
            conn.execute(text(f'ALTER INDEX "{child}" RENAME TO "{wanted}"'))


def create_partition(conn: Connection, table: str, lo: float, hi: float, length_s: int) -> str:
    """Partition ``[lo, hi)`` of ``table``; rows of that range in the default partition move into it."""
    key = PARTITION_KEYS[table]
    name = partition_name(table, lo, length_s)
    bounds = {"lo": _ts(lo), "hi": _ts(hi)}
    in_range = f"{key} >= CAST(:lo AS timestamptz) AND {key} < CAST(:hi AS timestamptz)"
    values = f"FOR VALUES FROM ('{_ts(lo)}') TO ('{_ts(hi)}')"
    stranded = conn.execute(text(f"SELECT EXISTS (SELECT 1 FROM {table}_default WHERE {in_range})"), bounds)
    if stranded.scalar_one():
        conn.execute(text(f"CREATE TABLE {name} (LIKE {table} INCLUDING DEFAULTS INCLUDING CONSTRAINTS)"))
        conn.execute(
            text(
                f"WITH moved AS (DELETE FROM {table}_default WHERE {in_range} RETURNING *) "
                f"INSERT INTO {name} SELECT * FROM moved"
            ),
            bounds,
        )
        conn.execute(text(f"ALTER TABLE {table} ATTACH PARTITION {name} {values}"))
    else:
        conn.execute(text(f"CREATE TABLE {name} PARTITION OF {table} {values}"))
    name_indexes(conn, name)
    return name


def still_needed(conn: Connection, table: str, partition: str) -> bool:
    """True while the partition holds a row that matters (see the module docstring)."""
    if table == "uss_outbox":
        sql = f"SELECT 1 FROM {partition} WHERE delivered_at IS NULL AND failed_at IS NULL"
    else:  # probe the partition's operation_id index once per live operation (a few thousand at most)
        sql = (
            "SELECT 1 FROM operations o WHERE o.state = ANY(CAST(:live AS text[])) "
            f"AND EXISTS (SELECT 1 FROM {partition} x WHERE x.operation_id = o.id)"
        )
    return bool(conn.execute(text(f"SELECT EXISTS ({sql})"), {"live": list(LIVE_STATES)}).scalar_one())


def wanted_ranges(now: float, length_s: int, ahead_s: float) -> list[tuple[float, float]]:
    """Partition ranges from the one before ``now`` to the one holding ``now + ahead_s``."""
    first = math.floor(now / length_s) - 1
    last = math.floor((now + ahead_s) / length_s)
    return [(float(k * length_s), float((k + 1) * length_s)) for k in range(first, last + 1)]


def _stranded_ranges(conn: Connection, table: str, length_s: int) -> list[tuple[float, float]]:
    """Ranges of the rows that sit in the default partition."""
    key = PARTITION_KEYS[table]
    buckets = conn.execute(
        text(f"SELECT DISTINCT floor(extract(epoch FROM {key}) / :n) FROM {table}_default"), {"n": length_s}
    ).scalars()
    return [(float(b) * length_s, (float(b) + 1) * length_s) for b in buckets]


def maintain_table(
    conn: Connection, table: str, now: float, length_s: int, ahead_s: float, keep_s: float
) -> Maintenance:
    """:func:`maintain` for one table (the caller holds the advisory lock)."""
    done = Maintenance()
    have = partitions(conn, table)
    wanted = set(wanted_ranges(now, length_s, ahead_s)) | set(_stranded_ranges(conn, table, length_s))
    for lo, hi in sorted(wanted):
        if not any(p.lo < hi and lo < p.hi for p in have):
            done.created.append(create_partition(conn, table, lo, hi, length_s))
    cutoff = now - keep_s
    for p in partitions(conn, table) if done.created else have:
        if p.hi > cutoff:
            continue
        if still_needed(conn, table, p.name):
            done.kept.append(p.name)
        else:
            conn.execute(text(f"DROP TABLE {p.name}"))
            done.dropped.append(p.name)
    return done


def maintain(
    engine: Engine,
    now: float,
    length_s: int,
    ahead_s: float,
    keep_s: float,
    volumes_ahead_s: float,
    lock_timeout_s: float,
) -> Maintenance:
    """Make the partitions ahead and drop those past the retention, for every partitioned table, one
    transaction per table (``now`` POSIX s; lengths in seconds). A table whose lock is not had within
    ``lock_timeout_s``, or held by another janitor's maintenance, is left for the next call."""
    total = Maintenance()
    for k, table in enumerate(PARTITION_KEYS):
        ahead = volumes_ahead_s if table == "volumes" else ahead_s
        try:
            with engine.begin() as conn:
                if not conn.execute(
                    text("SELECT pg_try_advisory_xact_lock(:k, :t)"), {"k": ADVISORY_KEY, "t": k}
                ).scalar_one():
                    continue
                conn.execute(text(f"SET LOCAL lock_timeout = '{int(lock_timeout_s * 1000)}ms'"))
                one = maintain_table(conn, table, now, length_s, ahead, keep_s)
        except OperationalError as exc:  # lock_timeout: the table was busy
            log.warning("partitions of %s: %s (next round)", table, exc.orig)
            continue
        total.created += one.created
        total.dropped += one.dropped
        total.kept += one.kept
    if total.created or total.dropped:
        log.info("partitions: created %s, dropped %s", total.created, total.dropped)
    return total
