"""The command line shell: version, help everywhere, the simulator demo."""

from __future__ import annotations

import re

import click
import pytest

from mavcal import __version__
from mavcal.cli import cli


def _all_commands(group: click.Group, prefix=()):
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        yield (*prefix, name)
        if isinstance(command, click.Group):
            yield from _all_commands(command, (*prefix, name))


def test_version(run_cli):
    result = run_cli("--version")
    assert result.exit_code == 0 and __version__ in result.output


@pytest.mark.parametrize("path", list(_all_commands(cli)), ids=" ".join)
def test_help_on_every_command(run_cli, path):
    result = run_cli(*path, "--help")
    assert result.exit_code == 0
    assert result.output.startswith("Usage: ")


def test_required_commands_are_registered():
    for name in ("collect", "fit", "export-table", "verify", "report", "calibrate", "sim", "profiles"):
        assert name in cli.list_commands(click.Context(cli)) and cli.get_command(click.Context(cli), name)


def test_sim_run_prints_holding_effort_near_the_truth(run_cli):
    result = run_cli("sim", "run", "--profile", "gbm2804", "--points", "4")
    assert result.exit_code == 0, result.output
    rows = [line.split() for line in result.output.splitlines() if re.match(r"^\s+-?\d", line)]
    assert len(rows) == 4
    for _, _, effort, _, true in rows:
        assert abs(float(effort) - float(true)) < 0.006  # stiction band 0.45 mNm / Kt = 4.7 mA, + noise
    assert "disarmed" in result.output
