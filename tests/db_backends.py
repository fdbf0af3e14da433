"""The results-database backends every store test runs on: SQLite always, PostgreSQL on the
server MAVCAL_TEST_POSTGRES_URL names (.ci/run starts one) or, without it, on a throw-away
server the tests start themselves from an installed PostgreSQL (Debian's postgresql package),
as .ci/run does. Only a machine with neither skips them, and the run's summary says so."""

from __future__ import annotations

import glob
import os
import re
import shutil
import socket
import subprocess
import tempfile
import uuid

import pytest

POSTGRES_ENV = "MAVCAL_TEST_POSTGRES_URL"
NO_POSTGRES = (f"{POSTGRES_ENV} is not set and no PostgreSQL is installed to start one (apt install "
               "postgresql, or run .ci/run): the PostgreSQL store tests did not run")
_local: dict = {}  # the throw-away server of this test session: data directory, binaries, user, URL


def _local_server() -> str | None:
    """URL of a throw-away PostgreSQL in a temporary directory on a free loopback port, started
    once per session from the installed binaries (as the postgres user when run as root: it
    refuses root); None if none are installed. Stopped by :func:`stop_local_server`."""
    if "url" in _local:
        return _local["url"]
    found = glob.glob("/usr/lib/postgresql/*/bin/pg_ctl")  # Debian: one directory per major version
    if not found:
        return None
    bin_dir = os.path.dirname(max(found, key=lambda path: int(re.search(r"/(\d+)/bin/", path)[1])))
    data = tempfile.mkdtemp(prefix="mavcal-test-pg-")
    as_pg = []
    if os.geteuid() == 0:
        shutil.chown(data, "postgres", "postgres")
        as_pg = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    _local.update(data=data, bin=bin_dir, as_pg=as_pg)
    run = dict(check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        subprocess.run([*as_pg, f"{bin_dir}/initdb", "-D", f"{data}/data", "-A", "trust", "-U", "postgres"], **run)
        subprocess.run([*as_pg, f"{bin_dir}/pg_ctl", "-D", f"{data}/data", "-l", f"{data}/server.log", "-w", "-t", "60",
                        "-o", f"-c listen_addresses=127.0.0.1 -p {port} -k {data} -c fsync=off", "start"], **run)
    except subprocess.CalledProcessError as exc:
        stop_local_server()
        pytest.fail(f"the installed PostgreSQL ({bin_dir}) did not start: {exc.stderr.decode(errors='replace').strip()}")
    _local["url"] = f"postgresql://postgres@127.0.0.1:{port}/postgres"
    return _local["url"]


def stop_local_server() -> None:
    """Stop and remove the session's throw-away server, if one was started."""
    if "data" not in _local:
        return
    subprocess.run([*_local["as_pg"], f"{_local['bin']}/pg_ctl", "-D", f"{_local['data']}/data", "-m", "immediate",
                    "stop"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    shutil.rmtree(_local["data"], ignore_errors=True)
    _local.clear()
BACKENDS = ["sqlite", "postgresql"]


def sqlite_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'results.sqlite'}"


def postgres_database():
    """A fresh, empty PostgreSQL database: yields its URL, drops it afterwards."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    base = os.environ.get(POSTGRES_ENV)
    if not base and os.environ.get("CI"):
        pytest.fail(f"{POSTGRES_ENV} is not set in CI: .ci/run must start PostgreSQL")
    base = base or _local_server()
    if not base:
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
