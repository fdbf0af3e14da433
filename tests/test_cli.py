"""The command line shell: version, help everywhere, the simulator demo."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import click
import pytest

from mavcal import __version__
from mavcal.cli import COMMANDS, cli, command_entry

from .conftest import FIXTURES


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


# --- one way to spell things (issue 13) ------------------------------------------------------
def _command(path):
    command, ctx = cli, click.Context(cli)
    for name in path:
        command = command.get_command(ctx, name)
    return command


def _leaves():
    return [path for path in _all_commands(cli) if not isinstance(_command(path), click.Group)]


def _options(command):
    return [p for p in command.params if isinstance(p, click.Option) and p.name != "help"]


# Words that say a number's unit in a help line.
UNIT_WORDS = ("rad", "[s", " s]", "s;", "Hz", "%", "degC", "[V]", "[ohm]", "[Nm]", "[Nm/A]", "fraction", "effort unit",
              "real time", "LSB")


@pytest.mark.parametrize("path", _leaves(), ids=" ".join)
def test_every_command_has_json_an_example_and_documented_options(path):
    command = _command(path)
    assert "Example" in command.help, "no example in the help"
    assert any("--json" in p.opts for p in _options(command)), "no --json"
    for option in _options(command):
        assert option.help, f"{option.opts} has no help"
        if option.name == "quiet":
            assert option.opts == ["-q", "--quiet"]
        if "--json" in option.opts:
            assert option.opts == ["--json"]
        if option.name == "device_url":
            assert option.opts == ["--device"] and option.metavar == "URL"
        if option.name == "profile":
            assert option.opts == ["--profile"] and option.metavar in ("NAME|PATH", "NAME")  # NAME: a filter
        if option.name in ("output", "outdir"):
            assert option.opts == ["-o", "--output"]
        if option.name == "strict":
            assert option.help == "turn mismatch warnings into errors (exit 2)"
        default = option.get_default(click.Context(command))
        if not (option.is_flag or option.required or option.multiple or default is None or "UNSET" in repr(default)):
            assert option.show_default or "default" in option.help, f"{option.opts}: default not shown"
        if isinstance(option.type, (click.types.FloatParamType, click.FloatRange)):
            assert any(word in option.help for word in UNIT_WORDS), f"{option.opts}: no unit in {option.help!r}"


def test_collect_and_calibrate_take_the_same_collection_options():
    collect, calibrate = _command(("collect",)), _command(("calibrate",))
    shared = {tuple(o.opts): o.help for o in _options(collect)}
    theirs = {tuple(o.opts): o.help for o in _options(calibrate)}
    for flag in (("--method",), ("--until-converged",), ("--speed",), ("--points",), ("--revolutions",),
                 ("--effort-limit",), ("--position-error-limit",), ("--temperature-limit",), ("--max-order",)):
        assert flag in shared and flag in theirs, flag


def test_top_level_help_imports_no_command_and_no_heavy_library():
    code = ("import sys\nfrom mavcal.cli import main\nsys.argv = ['mavcal', '--help']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'numpy', 'scipy', 'matplotlib', 'pandas', 'numba'})\n"
            "cmds = sorted(m for m in sys.modules if m.startswith('mavcal.commands.'))\n"
            "print('HEAVY', heavy, 'CMDS', cmds, file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY [] CMDS []" in done.stderr
    assert "calibrate" in done.stdout and "export-table" in done.stdout


def test_fit_of_a_map_does_not_import_the_characterize_analysis(tmp_path):
    """scipy's signal, optimize and special (the characterize analysis, analysis.ripple) took 1.2 s
    of a map fit's 2.3 s on scipy 1.17.1, over the 2 s goal: the fit path must not load them."""
    cm = FIXTURES / "real" / "siteks-odrive" / "cm.npy"
    code = ("import sys\nfrom mavcal.cli import main\n"
            f"sys.argv = ['mavcal', 'fit', {str(cm)!r}, '--cpr', '32768', '--slots', '12', '--poles', '14',"
            f" '-o', {str(tmp_path / 'model.json')!r}]\n"
            "try:\n    main()\nexcept SystemExit as done:\n    assert not done.code, done.code\n"
            "loaded = sorted(m for m in sys.modules if m in {'scipy.signal', 'scipy.optimize', 'scipy.special',"
            " 'mavcal.analysis.ripple'})\n"
            "print('LOADED', loaded, file=sys.stderr)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert (tmp_path / "model.json").exists()
    assert "LOADED []" in done.stderr, done.stderr


def test_command_summaries_are_the_commands_own_first_lines():
    """An entry may give just the module; then --help imports it for its summary (slower, still right)."""
    ctx = click.Context(cli)
    for name in COMMANDS:
        _, summary = command_entry(name)
        assert summary is None or cli.get_command(ctx, name).help.splitlines()[0] == summary, name


def test_python_dash_m_mavcal_runs_the_cli():
    done = subprocess.run([sys.executable, "-m", "mavcal", "--version"], capture_output=True, text=True)
    assert done.returncode == 0 and __version__ in done.stdout


def test_broken_pipe_exits_quietly():
    read, write = os.pipe()
    os.close(read)  # the reader is gone before mavcal writes a byte
    done = subprocess.run([sys.executable, "-m", "mavcal", "profiles", "show", "gbm2804"], stdout=write,
                          stderr=subprocess.PIPE, text=True)
    os.close(write)
    assert done.returncode == 1 and done.stderr == ""


@pytest.mark.parametrize("args, hint", [
    (["calbrate"], "Did you mean one of: 'calibrate'"),  # characterize is close too
    (["profiles", "lst"], "Did you mean 'list'?"),
    (["profiles", "show", "gbm280"], "did you mean 'gbm2804'?"),
    (["collect", "--devce", "sim://gbm2804"], "Did you mean '--device'?"),
])
def test_typos_get_a_suggestion_in_one_line(run_cli, args, hint):
    result = run_cli(*args)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavcal: error:") and hint in lines[0], result.output
