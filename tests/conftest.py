"""Shared test helpers: the CLI runner and small profile files."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mavcal.cli import cli

REPO = Path(__file__).resolve().parent.parent
FIXTURES = REPO / "fixtures"


def pytest_sessionfinish(session, exitstatus):
    from .db_backends import stop_local_server

    stop_local_server()


def pytest_terminal_summary(terminalreporter):
    """Say it where nobody misses it when the PostgreSQL half of the store tests did not run."""
    from .db_backends import NO_POSTGRES

    skipped = [r for r in terminalreporter.stats.get("skipped", []) if NO_POSTGRES in str(r.longrepr)]
    if skipped:
        terminalreporter.write_line(f"NOT RUN: {len(skipped)} PostgreSQL store tests: {NO_POSTGRES}", red=True, bold=True)


@pytest.fixture
def run_cli():
    """Invoke ``mavcal ARGS...`` in-process; returns click's Result (exit_code, output)."""

    def invoke(*args: str, **kwargs):
        return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False, **kwargs)

    return invoke
