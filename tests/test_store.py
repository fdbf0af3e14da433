"""The results database, the same suite on SQLite and PostgreSQL: round trip, filters,
8 concurrent writers, a writer killed mid-transaction, migrations, bad URLs."""

from __future__ import annotations

import multiprocessing
import signal
import subprocess
import sys
import textwrap
import time
from datetime import datetime, timedelta, timezone

import pytest
from sqlalchemy import text

from mavcal.store import MIGRATIONS, SCHEMA_VERSION, Migration, RunRecord, Store, StoreError, migrate, schema_version

from .db_backends import db_url  # noqa: F401  (the fixture)

T0 = datetime(2026, 12, 15, 8, 0, tzinfo=timezone.utc)
WRITERS_DEADLINE_S = 60.0


def run(serial: str, minutes: int = 0, **fields) -> RunRecord:
    fields.setdefault("outcome", "pass")
    fields.setdefault("passed", fields["outcome"] == "pass")
    fields.setdefault("kind", "calibrate")
    return RunRecord(serial=serial, started_at=T0 + timedelta(minutes=minutes),
                     finished_at=T0 + timedelta(minutes=minutes, seconds=70), **fields)


def test_a_run_reads_back_as_written_and_filters_select(db_url):
    with Store(db_url) as store:
        first = run("A1", 0, profile="gbm2804", tags={"price": "12.50", "batch": "A7"}, orders=(12, 84, 168),
                    trr_before=0.061, trr_after=0.0019, cogging_rms=0.0182, effort_unit="A", table_crc32="0xe61c60d1",
                    model_json='{"schema": "mavcal.cogging-model"}')
        store.record(first)
        store.record(run("A2", 10, profile="gbm2804", tags={"price": "14", "batch": "A7"}))
        store.record(run("B1", 20, profile="drone1306", tags={"batch": "B2"}, outcome="error", exit_code=4,
                         error="device fault: overcurrent"))
        store.record(run("A1", 30, kind="verify", profile="gbm2804", tags={"batch": "A7"}))

        back = store.runs(serial="A1", kind="calibrate")
        assert back == [first]  # every field, tags, orders and the UTC time round-trip
        assert back[0].started_at.tzinfo is not None and back[0].started_at == T0

        def serials(**filters):
            return [(r.serial, r.kind) for r in store.runs(**filters)]

        assert serials() == [("A1", "calibrate"), ("A2", "calibrate"), ("B1", "calibrate"), ("A1", "verify")]
        assert serials(tags={"batch": "A7"}) == [("A1", "calibrate"), ("A2", "calibrate"), ("A1", "verify")]
        assert serials(tags={"batch": "A7", "price": "14"}) == [("A2", "calibrate")]
        assert serials(tags={"batch": "nope"}) == []
        assert serials(profile="drone1306") == [("B1", "calibrate")]
        assert serials(kind="verify") == [("A1", "verify")]
        assert serials(since=T0 + timedelta(minutes=10), until=T0 + timedelta(minutes=30)) == [("A2", "calibrate"),
                                                                                              ("B1", "calibrate")]
        assert store.runs(serial="B1")[0].error == "device fault: overcurrent"
        paris = timezone(timedelta(hours=1))  # 09:10 in Paris is 08:10 UTC
        assert serials(since=datetime(2026, 12, 15, 9, 10, tzinfo=paris), kind="calibrate") == [("A2", "calibrate"),
                                                                                                ("B1", "calibrate")]


def _writer(url: str, worker: int, rows: int, barrier) -> None:
    with Store(url) as store:  # every worker opens (and migrates) the fresh database at once
        barrier.wait()
        for i in range(rows):
            store.record(run(f"W{worker}-{i:03d}", i, tags={"worker": str(worker), "station": f"S{worker}"}))


def test_eight_concurrent_writers_lose_no_row(db_url):
    writers, rows = 8, 25
    context = multiprocessing.get_context("fork")  # the writers need only the store: start them cheaply
    barrier = context.Barrier(writers)
    processes = [context.Process(target=_writer, args=(db_url, w, rows, barrier)) for w in range(writers)]
    for p in processes:
        p.start()
    deadline = time.monotonic() + WRITERS_DEADLINE_S  # a guard against a deadlock, not a timing test
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
    stuck = [p for p in processes if p.is_alive()]
    for p in stuck:
        p.kill()
        p.join()
    assert not stuck, f"{len(stuck)} writers still waiting after {WRITERS_DEADLINE_S:g} s"
    assert [p.exitcode for p in processes] == [0] * writers
    with Store(db_url) as store:
        got = store.runs()
        assert sorted(r.serial for r in got) == sorted(f"W{w}-{i:03d}" for w in range(writers) for i in range(rows))
        assert all(r.tags == {"worker": r.serial[1], "station": f"S{r.serial[1]}"} for r in got)
        assert len(store.runs(tags={"worker": "3"})) == rows
        with store.engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM mavcal_schema")).scalar() == len(MIGRATIONS)


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    from datetime import datetime, timezone
    from sqlalchemy import event
    from mavcal.store import RunRecord, Store

    store = Store(sys.argv[1])

    @event.listens_for(store.engine, "before_cursor_execute")
    def hold_inside(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip().upper().startswith("INSERT INTO RUN_TAGS"):
            print("inside the transaction", flush=True)  # the run row is written, not committed
            time.sleep(600)

    now = datetime.now(timezone.utc)
    store.record(RunRecord(kind="calibrate", serial="K1", started_at=now, finished_at=now, outcome="pass",
                           passed=True, tags={"batch": "K"}))
""")


def test_a_writer_killed_mid_transaction_leaves_no_half_row(db_url):
    with Store(db_url):
        pass  # schema in place, so the child's first statement inside record() is the run insert
    child = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, db_url], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "inside the transaction"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(30)
        child.stdout.close()
    with Store(db_url) as store:
        assert store.runs() == []
        store.record(run("K2", tags={"batch": "K"}))  # the killed writer's lock is gone
        with store.engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM run_tags")).scalar() == 1
        assert [r.serial for r in store.runs()] == ["K2"]


def test_an_old_database_upgrades_and_a_newer_one_is_refused(db_url):
    with Store(db_url) as store:
        store.record(run("U1"))
        with store.engine.connect() as conn:
            assert schema_version(conn) == SCHEMA_VERSION

        def add_station_bay(conn):
            conn.execute(text("ALTER TABLE runs ADD COLUMN bay INTEGER"))

        newer = MIGRATIONS + (Migration(SCHEMA_VERSION + 1, "station bay", add_station_bay),)
        with store.engine.begin() as conn:
            assert migrate(conn, newer) == [SCHEMA_VERSION + 1]
        with store.engine.begin() as conn:
            assert migrate(conn, newer) == []  # idempotent
            assert schema_version(conn) == SCHEMA_VERSION + 1
            assert conn.execute(text("SELECT serial, bay FROM runs")).all() == [("U1", None)]  # rows kept
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1} is newer"):
        Store(db_url)


def test_a_bare_path_is_an_sqlite_file(tmp_path):
    path = tmp_path / "sub" / "results.sqlite"
    with Store(str(path)) as store:
        store.record(run("P1"))
    assert path.is_file()
    with Store(f"sqlite:///{path}") as store:
        assert [r.serial for r in store.runs()] == ["P1"]


@pytest.mark.parametrize("url,code,message", [
    ("mysql://user@host/db", 6, "results databases are SQLite or PostgreSQL, not mysql"),
    ("postgresql://nobody@127.0.0.1:1/none", 2, "cannot open the results database"),
    ("not a url://", 2, "not a database URL"),
])
def test_a_bad_database_is_one_line_and_its_exit_code(run_cli, url, code, message):
    result = run_cli("fleet", "list", "--db", url)
    assert result.exit_code == code, result.output
    assert message in result.output and len(result.output.strip().splitlines()) == 1
    assert "Traceback" not in result.output


def test_calibrate_checks_the_database_before_the_motor_moves(run_cli, tmp_path):
    out = tmp_path / "cal"
    result = run_cli("calibrate", "--device", "sim://gbm2804", "-o", out, "--db", "postgresql://nobody@127.0.0.1:1/x")
    assert result.exit_code == 2 and "cannot open the results database" in result.output
    assert not out.exists()  # nothing was collected


@pytest.mark.parametrize("tag,message", [("price", "expected key=value"), ("=3", "expected key=value"),
                                         ("9lives=1", "expected key=value")])
def test_a_malformed_tag_is_refused(run_cli, tmp_path, tag, message):
    result = run_cli("calibrate", "--device", "sim://gbm2804", "-o", tmp_path / "cal", "--tag", tag)
    assert result.exit_code == 2 and message in result.output
    assert not (tmp_path / "cal").exists()


def test_without_a_url_the_default_file_or_mavcal_db_is_used(run_cli, tmp_path, monkeypatch):
    monkeypatch.delenv("MAVCAL_DB", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    with Store(str(tmp_path / "data" / "mavcal" / "results.sqlite")) as store:
        store.record(run("D1"))
    assert "D1" in run_cli("fleet", "list").output  # $XDG_DATA_HOME/mavcal/results.sqlite
    monkeypatch.setenv("MAVCAL_DB", f"sqlite:///{tmp_path / 'station.sqlite'}")
    assert run_cli("fleet", "list").output.strip() == "no runs recorded match"
    assert (tmp_path / "station.sqlite").is_file()
