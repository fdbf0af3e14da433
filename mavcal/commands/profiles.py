"""``mavcal profiles list|show|init``: the motor profiles mavcal ships, reads and starts."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..errors import InputError
from ..fileio import atomic_write
from ..profiles import load_profile, shipped_profiles


@click.group(name="profiles")
def command() -> None:
    """List, show and create motor profiles.

    \b
    Example:
      mavcal profiles list
      mavcal profiles show gbm2804
      mavcal profiles init mymotor --device serial:///dev/ttyACM0
    """


@command.command(name="list")
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
def list_profiles(as_json: bool) -> None:
    """List the shipped profiles.

    \b
    Example:
      mavcal profiles list
    """
    rows = []
    for name in shipped_profiles():
        p = load_profile(name)
        m = p.motor
        rows.append({"name": name, "slots": m.slots, "poles": m.poles, "cogging_order": m.cogging_fundamental,
                     "simulated": p.sim is not None, "description": p.description})
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    for r in rows:
        click.echo(f"{r['name']:<14} {r['slots']}N{r['poles']}P  cogging order {r['cogging_order']:<4} {r['description']}")


@command.command(name="show")
@click.argument("profile")
@click.option("--json", "as_json", is_flag=True, help="Print the resolved profile as JSON.")
def show(profile: str, as_json: bool) -> None:
    """Validate PROFILE (name or path) and print it resolved to SI units.

    \b
    Example:
      mavcal profiles show gbm2804
    """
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


@command.command(name="init")
@click.argument("name")
@click.option("--device", "device_url", metavar="URL", help="Fill in what the device reports (cpr, effort unit, "
              "limit, loop rate, gains), e.g. serial:///dev/ttyACM0.")
@click.option("--slots", type=click.IntRange(min=3), help="Stator slots (teeth) [default: left for you to fill in].")
@click.option("--poles", type=click.IntRange(min=2), help="Magnet poles [default: left for you to fill in].")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="File to write [default: NAME.toml].")
@click.option("--force", is_flag=True, help="Overwrite an existing file.")
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def init(name: str, device_url: str | None, slots: int | None, poles: int | None, output: Path | None,
         force: bool, as_json: bool) -> None:
    """Write a commented profile template for a real motor.

    The device, if given, is only asked for its info and gains (the motor is not armed).
    Lines nobody knows yet stay commented out; `mavcal profiles show FILE` names what is missing.

    \b
    Example:
      mavcal profiles init mymotor --device serial:///dev/ttyACM0 --slots 12 --poles 14
    """
    from ..profile_template import template_text

    output = output or Path(f"{name}.toml")
    if output.exists() and not force:
        raise InputError(f"{output}: exists (use --force to overwrite it)")
    known: dict[tuple[str, str], object] = {}
    if slots is not None:
        known[("motor", "slots")] = slots
    if poles is not None:
        known[("motor", "poles")] = poles
    origin = "the command line"
    if device_url:
        known |= _from_device(device_url)
        origin = device_url
    atomic_write(output, template_text(name, known, origin) + "\n")
    if as_json:
        click.echo(json.dumps({"path": str(output), "filled": {f"{s}.{k}": v for (s, k), v in known.items()}}, indent=2))
    else:
        click.echo(f"wrote {output} ({len(known)} values filled in); next: mavcal profiles show {output}")


def _from_device(url: str) -> dict[tuple[str, str], object]:
    """What a device's info and gains say about its profile, as TOML values."""
    from ..device import Capability, open_device

    known: dict[tuple[str, str], object] = {}
    with open_device(url) as device:
        info = device.info()
        gains = device.gains() if Capability.GAINS in info.capabilities else None
    known[("encoder", "cpr")] = info.cpr
    known[("controller", "effort_unit")] = info.effort_unit
    if info.loop_rate_hz:
        known[("controller", "loop_rate")] = f"{info.loop_rate_hz:g} Hz"
    if info.effort_unit == "A":
        known[("limits", "current")] = f"{info.effort_limit:g} A"
        if gains is not None:
            known[("controller", "pos_gain")] = f"{gains.pos_gain_per_s:g} 1/s"
            known[("controller", "vel_gain")] = f"{gains.vel_gain:g} A s/rad"
            known[("controller", "vel_integrator_gain")] = f"{gains.vel_integrator_gain:g} A/rad"
    return known
