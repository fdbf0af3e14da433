"""The results-database backends every store test runs on: SQLite always, PostgreSQL when
MAVCAL_TEST_POSTGRES_URL names a server (.ci/run starts one; a clone without it skips them)."""

from __future__ import annotations

import os
import uuid

import pytest

POSTGRES_ENV = "MAVCAL_TEST_POSTGRES_URL"
NO_POSTGRES = f"{POSTGRES_ENV} is not set: no PostgreSQL server to test against (.ci/run starts one)"
BACKENDS = ["sqlite", "postgresql"]


def sqlite_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'results.sqlite'}"


def postgres_database():
    """A fresh, empty PostgreSQL database: yields its URL, drops it afterwards."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    base = os.environ.get(POSTGRES_ENV)
    if not base:
        if os.environ.get("CI"):
            pytest.fail(f"{POSTGRES_ENV} is not set in CI: .ci/run must start PostgreSQL")
        pytest.skip(NO_POSTGRES)
    admin_url = make_url(base).set(drivername="postgresql+psycopg")
    name = f"mavcal_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield admin_url.set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture(params=BACKENDS)
def db_url(request, tmp_path):
    """An empty results database URL on each backend."""
    if request.param == "sqlite":
        yield sqlite_url(tmp_path)
    else:
        yield from postgres_database()
