"""The results database behind one small interface: open by URL, record a run, query runs.

SQLite (``sqlite:///PATH``, or a bare file path) is the default and needs no server;
PostgreSQL (``postgresql://user@host/db``, driver psycopg 3) serves many stations. Every
write is one transaction (the run and its tags land together or not at all). SQLite runs in
WAL mode with ``BEGIN IMMEDIATE`` transactions and a generous busy timeout, so concurrent
writers queue instead of failing.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path
from typing import Mapping

from sqlalchemy import and_, create_engine, event, exists, select
from sqlalchemy.engine import URL, Engine, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, SQLAlchemyError

from ..errors import ExitCode, MavcalError
from .records import RunRecord
from .schema import NewerSchema, migrate, run_tags, runs

DB_ENV = "MAVCAL_DB"  # the database used when no --db is given (fleet commands, or MAVCAL_DB set)
SQLITE_TIMEOUT_S = 60.0  # how long a writer waits for another's transaction to finish


class StoreError(MavcalError):
    """The results database cannot be opened, read or written (bad URL, server down, ...)."""

    exit_code = ExitCode.INPUT


class StoreUnsupported(StoreError):
    """A database kind or driver this installation does not have."""

    exit_code = ExitCode.UNSUPPORTED


def default_path() -> Path:
    """Where the results database lives when no URL is given: $XDG_DATA_HOME/mavcal/results.sqlite
    (``~/.local/share/mavcal/results.sqlite``)."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "mavcal" / "results.sqlite"


def default_url() -> str:
    """``$MAVCAL_DB``, else the default SQLite file."""
    return os.environ.get(DB_ENV) or f"sqlite:///{default_path()}"


def resolve_url(db: str) -> URL:
    """A database URL from ``db`` (a URL, or a path to an SQLite file); psycopg 3 for PostgreSQL."""
    if "://" not in db:
        db = f"sqlite:///{Path(db).expanduser().resolve()}"
    try:
        url = make_url(db)
    except ArgumentError:
        raise StoreError(f"--db {db!r}: not a database URL (sqlite:///PATH or postgresql://USER@HOST/DB)") from None
    backend = url.get_backend_name()
    if backend == "postgresql" and url.drivername == "postgresql":
        url = url.set(drivername="postgresql+psycopg")
    if backend not in ("sqlite", "postgresql"):
        raise StoreUnsupported(f"--db {url.render_as_string()}: results databases are SQLite or PostgreSQL, not {backend}")
    return url


def _shown(url: URL) -> str:
    return url.render_as_string(hide_password=True)


def _sqlite_engine(url: URL) -> Engine:
    if url.database and url.database != ":memory:":
        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"timeout": SQLITE_TIMEOUT_S})

    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection, record):
        # Let SQLAlchemy, not the driver, open transactions, so each can be BEGIN IMMEDIATE:
        # the write lock is taken up front and waits on the busy timeout, never a deadlock.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")  # readers never block the writer
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(conn):
        conn.exec_driver_sql("BEGIN IMMEDIATE")

    return engine


class Store:
    """An open results database, migrated to this mavcal's schema."""

    def __init__(self, db: str):
        self.url = resolve_url(db)
        self.shown = _shown(self.url)
        try:
            if self.url.get_backend_name() == "sqlite":
                self.engine = _sqlite_engine(self.url)
            else:
                self.engine = create_engine(self.url, pool_pre_ping=True)
            with self.engine.begin() as conn:
                migrate(conn)
        except NoSuchModuleError:
            raise StoreUnsupported(f"{self.shown}: no driver installed (pip install 'mavcal[postgres]')") from None
        except ModuleNotFoundError as exc:
            raise StoreUnsupported(f"{self.shown}: driver {exc.name} is not installed "
                                   "(pip install 'mavcal[postgres]')") from None
        except NewerSchema as exc:
            raise StoreError(f"{self.shown}: {exc}") from None
        except (SQLAlchemyError, OSError) as exc:
            raise StoreError(f"{self.shown}: cannot open the results database ({_reason(exc)})") from None

    def record(self, run: RunRecord) -> int:
        """Write one run and its tags in one transaction; returns the run's row id."""
        try:
            with self.engine.begin() as conn:
                row_id = conn.execute(runs.insert().values(**run.row())).inserted_primary_key[0]
                if run.tags:
                    conn.execute(run_tags.insert(), [{"run": row_id, "key": k, "value": v} for k, v in run.tags.items()])
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: cannot record the run ({_reason(exc)})") from None
        return int(row_id)

    def runs(self, *, serial: str | None = None, kind: str | None = None, profile: str | None = None,
             tags: Mapping[str, str] | None = None, since: datetime | None = None,
             until: datetime | None = None) -> list[RunRecord]:
        """The runs matching every filter given (tags: all key=value pairs), oldest first."""
        conditions = []
        if serial is not None:
            conditions.append(runs.c.serial == serial)
        if kind is not None:
            conditions.append(runs.c.kind == kind)
        if profile is not None:
            conditions.append(runs.c.profile == profile)
        if since is not None:  # times are stored in UTC (SQLite keeps no offset): compare in UTC
            conditions.append(runs.c.started_at >= since.astimezone(timezone.utc))
        if until is not None:
            conditions.append(runs.c.started_at < until.astimezone(timezone.utc))
        for key, value in (tags or {}).items():
            conditions.append(exists().where(and_(run_tags.c.run == runs.c.id, run_tags.c.key == key,
                                                  run_tags.c.value == value)))
        chosen = select(runs).where(*conditions).order_by(runs.c.started_at, runs.c.id)
        try:
            with self.engine.connect() as conn:
                rows = conn.execute(chosen).mappings().all()
                tag_rows = conn.execute(select(run_tags).where(
                    run_tags.c.run.in_(select(runs.c.id).where(*conditions)))).all() if rows else []
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: cannot read runs ({_reason(exc)})") from None
        by_run: dict[int, dict[str, str]] = {}
        for run_id, key, value in tag_rows:
            by_run.setdefault(run_id, {})[key] = value
        return [RunRecord.from_row(row, by_run.get(row["id"], {})) for row in rows]

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _reason(exc: BaseException) -> str:
    original = getattr(exc, "orig", None) or exc
    return (str(original).strip().splitlines() or [type(original).__name__])[0]
