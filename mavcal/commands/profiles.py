"""``mavcal profiles list|show``: the motor profiles mavcal ships and reads."""

from __future__ import annotations

import json

import click

from ..profiles import load_profile, shipped_profiles


@click.group(name="profiles")
def command() -> None:
    """List and show motor profiles (shipped by name, or any profile file by path)."""


@command.command(name="list")
def list_profiles() -> None:
    """List the shipped profiles."""
    for name in shipped_profiles():
        p = load_profile(name)
        m = p.motor
        click.echo(f"{name:<14} {m.slots}N{m.poles}P  cogging order {m.cogging_fundamental:<4} {p.description}")


@command.command(name="show")
@click.argument("profile")
@click.option("--json", "as_json", is_flag=True, help="Print the resolved profile as JSON.")
def show(profile: str, as_json: bool) -> None:
    """Validate PROFILE (name or path) and print it resolved to SI units."""
    doc = load_profile(profile).to_document()
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    click.echo("\n".join(_toml_lines(doc)))


def _toml_lines(doc: dict, prefix: str = "") -> list[str]:
    """A profile document as TOML: tables, nested tables ([sim.x]) and arrays of tables."""
    lines = []
    for section, body in doc.items():
        name = f"{prefix}{section}"
        if isinstance(body, list):
            for row in body:
                lines += [f"[[{name}]]", *(f"{k} = {json.dumps(v)}" for k, v in row.items()), ""]
        elif all(isinstance(v, (dict, list)) for v in body.values()) and body:
            lines += _toml_lines(body, f"{name}.")
        else:
            lines += [f"[{name}]", *(f"{k} = {json.dumps(v)}" for k, v in body.items()), ""]
    return lines
