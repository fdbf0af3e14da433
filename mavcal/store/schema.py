"""The results database's one schema and its versioned migrations.

Two tables: ``runs`` (one row per ``calibrate`` or ``verify`` run) and ``run_tags`` (the
operator's ``--tag key=value`` pairs, one row each, so filters are plain SQL on both
SQLite and PostgreSQL). ``mavcal_schema`` lists the migrations applied; :func:`migrate`
brings any older database up to :data:`SCHEMA_VERSION` inside one locked transaction, so
eight stations opening a fresh database at once create it exactly once.

Units: efforts in the run's ``effort_unit`` (A, Nm or duty), times in seconds, angles do
not appear; torque ripple ratios are dimensionless fractions.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Callable

from sqlalchemy import (
    Boolean,
    Column,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    func,
    inspect,
    select,
    text,
)
from sqlalchemy.engine import Connection

metadata = MetaData()

runs = Table(
    "runs", metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("run_id", String(32), nullable=False, unique=True),  # uuid4 hex: unique across stations
    Column("kind", String(16), nullable=False),  # calibrate | verify
    Column("serial", String(128), nullable=False),
    Column("device_model", String(128)),
    Column("profile", String(128)),
    Column("station", String(128)),  # host name of the machine that ran it
    Column("started_at", DateTime(timezone=True), nullable=False),  # UTC
    Column("finished_at", DateTime(timezone=True), nullable=False),  # UTC
    Column("mavcal_version", String(32), nullable=False),
    Column("outcome", String(16), nullable=False),  # pass | fail | unverified | error
    Column("passed", Boolean, nullable=False),
    Column("exit_code", Integer, nullable=False),
    Column("error", Text),
    Column("effort_unit", String(8)),
    Column("cogging_rms", Float),  # fitted model, effort unit
    Column("cogging_p2p", Float),
    Column("orders", Text),  # JSON list of the model's harmonic orders
    Column("trr_reference", Float),  # effort the TRR is relative to (rated current, x Kt for Nm)
    Column("trr_before", Float),  # dimensionless, see docs/fleet.md
    Column("trr_after", Float),
    Column("rms_before", Float),  # measured holding-effort ripple, compensation off/on
    Column("rms_after", Float),
    Column("p2p_before", Float),
    Column("p2p_after", Float),
    Column("reduction_rms_percent", Float),
    Column("reduction_p2p_percent", Float),
    Column("noise_floor", Float),
    Column("require_reduction_percent", Float),
    Column("table_size", Integer),
    Column("table_dtype", String(16)),
    Column("table_crc32", String(10)),  # 0x%08x of the stored entries
    Column("device_time_s", Float),  # collect + verify, simulated or real seconds on the device
    Column("wall_s", Float),
    Column("outdir", Text),
    Column("model_path", Text),
    Column("table_path", Text),
    Column("report_path", Text),
    Column("model_json", Text),  # the model document itself, so the database stands alone
)
Index("ix_runs_serial_started", runs.c.serial, runs.c.started_at)
Index("ix_runs_started", runs.c.started_at)

run_tags = Table(
    "run_tags", metadata,
    Column("run", Integer, ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True),
    Column("key", String(64), primary_key=True),
    Column("value", Text, nullable=False),
)
Index("ix_run_tags_key_value", run_tags.c.key, run_tags.c.value)

schema_log = Table(
    "mavcal_schema", metadata,
    Column("version", Integer, primary_key=True, autoincrement=False),
    Column("description", Text, nullable=False),
    Column("applied_at", DateTime(timezone=True), nullable=False),
)


@dataclass(frozen=True)
class Migration:
    version: int
    description: str
    apply: Callable[[Connection], None]


def _create_v1(conn: Connection) -> None:
    # Version 1 is the schema as first released. When a later version changes a table, keep
    # this step creating the version-1 shape (freeze the definition here) and alter in the new step.
    metadata.create_all(conn, tables=[runs, run_tags])


MIGRATIONS: tuple[Migration, ...] = (Migration(1, "runs and run_tags", _create_v1),)
SCHEMA_VERSION = MIGRATIONS[-1].version
_PG_LOCK_KEY = 0x6D617663616C  # "mavcal": one advisory lock id for migrations


class NewerSchema(Exception):
    """The database was written by a newer mavcal than this one."""


def schema_version(conn: Connection) -> int:
    """The highest migration applied (0 for an empty database)."""
    if not inspect(conn).has_table(schema_log.name):
        return 0
    return int(conn.execute(select(func.max(schema_log.c.version))).scalar() or 0)


def migrate(conn: Connection, steps: tuple[Migration, ...] = MIGRATIONS) -> list[int]:
    """Apply the pending ``steps`` in the caller's transaction; returns the versions applied.

    The transaction is serialized against other mavcal processes (SQLite: the write lock that
    ``BEGIN IMMEDIATE`` takes; PostgreSQL: an advisory transaction lock), so concurrent first
    opens see one another's work instead of racing to create tables.
    """
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_LOCK_KEY})
    schema_log.create(conn, checkfirst=True)
    current = schema_version(conn)
    newest = steps[-1].version
    if current > newest:
        raise NewerSchema(f"database schema version {current} is newer than this mavcal's {newest}: upgrade mavcal")
    applied = []
    for step in steps:
        if step.version > current:
            step.apply(conn)
            conn.execute(schema_log.insert().values(version=step.version, description=step.description,
                                                    applied_at=datetime.now(timezone.utc)))
            applied.append(step.version)
    return applied
