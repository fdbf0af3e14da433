"""Shared test helpers: the CLI runner and small profile files."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mavcal.cli import cli

REPO = Path(__file__).resolve().parent.parent
FIXTURES = REPO / "fixtures"


@pytest.fixture
def run_cli():
    """Invoke ``mavcal ARGS...`` in-process; returns click's Result (exit_code, output)."""

    def invoke(*args: str, **kwargs):
        return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False, **kwargs)

    return invoke
