"""The ``mavcal`` command line: a thin click layer over the library.

Every command lives in ``mavcal/commands/<name>.py``. Errors the library raises as
:class:`~mavcal.errors.MavcalError` become one line on stderr and their exit code; Ctrl-C
and SIGTERM unwind through every ``finally`` (so devices are disarmed) and exit 130 / 143;
a closed stdout (``mavcal ... | head``) ends the run quietly with exit 1 (click's own
handling, reached because BrokenPipeError is not turned into an internal error).

``mavcal --help`` imports no command: each one's summary line is in :data:`COMMANDS`, and a
command module (with numpy, scipy, matplotlib... behind it) is imported only when it runs or
its own ``--help`` is asked for. "Did you mean" for a mistyped command is click's own (>= 8.4).
"""

from __future__ import annotations

import importlib
import os

import click

from . import __version__, interrupts
from .errors import ExitCode, MavcalError, Terminated

# command name -> (module in mavcal.commands defining ``command``, the first line of its docstring, shown by
# ``mavcal --help`` without importing it; tests/test_cli.py checks they agree)
COMMANDS = {
    "calibrate": ("calibrate", "Calibrate a motor end to end and print a summary table."),
    "collect": ("collect", "Collect a cogging waveform from a device into an MCAP recording."),
    "inspect": ("inspect", "Summarize an MCAP recording: points, directions, coverage, bad points, times."),
    "fit": ("fit", "Fit a harmonic cogging model to recordings, CSV files or .npy maps."),
    "export-table": ("export_table", "Export a firmware lookup table from a cogging model."),
    "verify": ("verify", "Upload TABLE.json to the device, measure ripple with compensation off and on, report."),
    "report": ("report", "Render a calibration report with plots, from a model, recordings and a verify result."),
    "sim": ("sim", "Run the built-in physics simulator of a motor and its driver."),
    "profiles": ("profiles", "List, show and create motor profiles."),
    "fleet": ("fleet", "Read the results database that calibrate --db and verify --db write."),
    "characterize": ("characterize", "Measure torque ripple at each PWM frequency, decompose it into cogging, friction, dead"),
}


class CommandFailed(click.ClickException):
    """A MavcalError on its way out of click, with its own exit code."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file=None) -> None:
        click.echo(f"mavcal: {self.message}", err=True)


class MavcalGroup(click.Group):
    """Subcommands are imported only when used (numba, matplotlib... load only where needed)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, _ = command_entry(name)
        return importlib.import_module(f"mavcal.commands.{module}").command

    def resolve_command(self, ctx: click.Context, args: list[str]):
        name = args[0] if args else ""
        if name and name not in COMMANDS and not name.startswith("-") and not ctx.resilient_parsing:
            # click suggests from self.commands, which a lazy group leaves empty
            raise click.exceptions.NoSuchCommand(name, possibilities=list(COMMANDS), ctx=ctx)
        return super().resolve_command(ctx, args)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, command_entry(name)[1] or self.get_command(ctx, name).get_short_help_str()) for name in COMMANDS]
        with formatter.section("Commands"):
            formatter.write_dl(sorted(rows))

    def invoke(self, ctx: click.Context):
        previous = interrupts.install()
        try:
            return super().invoke(ctx)
        except MavcalError as exc:
            raise CommandFailed(f"error: {exc}", exc.exit_code) from None
        except KeyboardInterrupt:
            raise CommandFailed("interrupted (device disarmed)", ExitCode.INTERRUPTED) from None
        except Terminated:
            raise CommandFailed("terminated (device disarmed)", ExitCode.TERMINATED) from None
        except BrokenPipeError:
            raise  # the reader went away (| head): click exits 1 without a message
        except click.UsageError as exc:
            # one line, like every other bad input (click's own form is usage + hint + error)
            where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            raise CommandFailed(f"error: {exc.format_message()}{where}", exc.exit_code) from None
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except Exception as exc:
            if os.environ.get("MAVCAL_DEBUG"):
                raise
            raise CommandFailed(
                f"internal error: {type(exc).__name__}: {exc} (set MAVCAL_DEBUG=1 for a traceback)",
                ExitCode.INTERNAL,
            ) from None
        finally:
            interrupts.restore(previous)


def command_entry(name: str) -> tuple[str, str | None]:
    """(module, summary) of a COMMANDS entry; a bare module name has its summary read from it."""
    entry = COMMANDS[name]
    return (entry, None) if isinstance(entry, str) else entry


@click.group(cls=MavcalGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mavcal")
def cli() -> None:
    """Calibrate cogging torque in brushless motors and export firmware lookup tables.

    \b
    Example (the built-in simulator of a 12N14P gimbal motor):
      mavcal calibrate --device sim://gbm2804 -o calibration
    Your own motor: mavcal profiles init mymotor --device serial:///dev/ttyACM0

    Shell completion: eval "$(_MAVCAL_COMPLETE=bash_source mavcal)" (zsh_source, fish_source).
    """


# BLAS thread pools: the fits are many small matrix products, which threads only slow down,
# badly so on a loaded machine (joint24n22p's fit: 8-10 s with default threads on 2 busy
# cores, 1.1-1.5 s with one). Defaults only: the user's own setting wins.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main() -> None:
    for name in BLAS_THREAD_VARIABLES:  # before numpy loads (the commands import it lazily)
        os.environ.setdefault(name, "1")
    cli.main(prog_name="mavcal")


if __name__ == "__main__":  # pragma: no cover
    main()
