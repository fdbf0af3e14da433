"""The ``mavcal`` command line: a thin click layer over the library.

Every command lives in ``mavcal/commands/<name>.py``. Errors the library raises as
:class:`~mavcal.errors.MavcalError` become one line on stderr and their exit code; Ctrl-C
and SIGTERM unwind through every ``finally`` (so devices are disarmed) and exit 130 / 143.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys

import click

from . import __version__
from .errors import ExitCode, MavcalError, Terminated

# command name -> module in mavcal.commands defining ``command``
COMMANDS = {
    "collect": "collect",
    "inspect": "inspect",
    "fit": "fit",
    "export-table": "export_table",
    "verify": "verify",
    "report": "report",
    "calibrate": "calibrate",
    "fleet": "fleet",
    "characterize": "characterize",
    "sim": "sim",
    "profiles": "profiles",
}


class CommandFailed(click.ClickException):
    """A MavcalError on its way out of click, with its own exit code."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code

    def show(self, file=None) -> None:
        click.echo(f"mavcal: {self.message}", err=True)


def _raise_terminated(signum, frame):
    raise Terminated()


class MavcalGroup(click.Group):
    """Subcommands are imported only when used (numba, matplotlib... load only where needed)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        return importlib.import_module(f"mavcal.commands.{COMMANDS[name]}").command

    def invoke(self, ctx: click.Context):
        previous = None
        try:
            previous = signal.signal(signal.SIGTERM, _raise_terminated)
        except ValueError:  # not the main thread: leave signals alone
            pass
        try:
            return super().invoke(ctx)
        except MavcalError as exc:
            raise CommandFailed(f"error: {exc}", exc.exit_code) from None
        except KeyboardInterrupt:
            raise CommandFailed("interrupted (device disarmed)", ExitCode.INTERRUPTED) from None
        except Terminated:
            raise CommandFailed("terminated (device disarmed)", ExitCode.TERMINATED) from None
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
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)


@click.group(cls=MavcalGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="mavcal")
def cli() -> None:
    """Calibrate cogging torque in brushless motors and export firmware lookup tables.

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
    sys.exit(main())
