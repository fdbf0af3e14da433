"""Placeholder for subcommands a later release provides."""

from __future__ import annotations

import click

from ..errors import NotImplementedYet


def pending(name: str, summary: str) -> click.Command:
    """A command that exits 2 with a one-line "not implemented yet"."""

    @click.command(name=name, help=f"{summary} (not implemented yet)",
                   context_settings={"ignore_unknown_options": True, "allow_extra_args": True})
    def command() -> None:
        raise NotImplementedYet(f"mavcal {name} is not implemented yet")

    return command
