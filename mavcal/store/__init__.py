"""The results database: one row per ``calibrate`` or ``verify`` run, read by ``mavcal fleet``.

SQLAlchemy Core over SQLite (default) or PostgreSQL; nothing else in mavcal talks SQL.
"""

from contextlib import AbstractContextManager, nullcontext

from .database import DB_ENV, Store, StoreError, StoreUnsupported, default_path, default_url, resolve_url
from .log import RunLog
from .records import RunContext, RunRecord, calibration_record, parse_tags, verify_record
from .schema import MIGRATIONS, SCHEMA_VERSION, Migration, migrate, schema_version


def open_store(db: str | None) -> AbstractContextManager[Store | None]:
    """``with open_store(db) as store``: the store at ``db`` (URL or SQLite path), closed on
    leaving; None when no database was asked for."""
    return nullcontext(None) if db is None else Store(db)


__all__ = [
    "DB_ENV", "MIGRATIONS", "SCHEMA_VERSION", "Migration", "RunContext", "RunLog", "RunRecord", "Store",
    "StoreError", "StoreUnsupported", "calibration_record", "default_path", "default_url", "migrate",
    "open_store", "parse_tags", "resolve_url", "schema_version", "verify_record",
]
