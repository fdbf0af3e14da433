"""``mavcal profiles init``: a commented profile template for a real motor.

The template is written from the profile's own field declarations (key, unit, description),
so it always loads with the current loader once its required lines are filled in. Values the
device reported (encoder cpr, effort unit, limit, gains, loop rate) are filled in; required
values nobody knows yet (slots, poles) stay commented out, so loading the file fails naming
them until they are written.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from .profiles import REAL_SECTIONS, shipped_profiles, tomllib

# Conservative starting values for safety limits a device does not report (written active,
# marked "check"): they only ever stop a run early.
SAFE_DEFAULTS = {("limits", "temperature"): "70 degC", ("limits", "position_error"): "0.5 rad"}
# Illustrative values for commented-out lines: a shipped profile's, as written there.
EXAMPLE_PROFILE = "gbm2804"


def _toml_value(value: Any) -> str:
    return f'"{value}"' if isinstance(value, str) else repr(value)


def template_text(name: str, known: dict[tuple[str, str], Any], origin: str) -> str:
    """The template for profile ``name``; ``known`` maps (section, key) to a TOML value
    (``"0.5 A"`` or ``16384``) learned from ``origin`` (a device URL or the command line)."""
    lines = [
        f"# Profile of {name}: the real motor and its driver, as mavcal needs to know them.",
        f"# Written by `mavcal profiles init` ({origin}). Fill in the REQUIRED lines (remove the '#'),",
        "# check the others, then: mavcal profiles show THIS_FILE. Units are required on every",
        "# dimensional value. Simulator physics ([sim]) is not needed for a real device.",
        "[profile]",
        f'name = "{name}"',
        'description = ""',
        "",
    ]
    examples = tomllib.loads(shipped_profiles()[EXAMPLE_PROFILE].read_text(encoding="utf-8"))
    for section, cls in REAL_SECTIONS.items():
        lines.append(f"[{section}]")
        for f in dataclasses.fields(cls):
            key = f.metadata["toml"]
            required = f.default is dataclasses.MISSING
            tag = "REQUIRED: " if required else ""
            if (section, key) in known:
                lines.append(f"{key} = {_toml_value(known[(section, key)])}  # {f.metadata['doc']} (from {origin})")
            elif (section, key) in SAFE_DEFAULTS:
                lines.append(f"{key} = {_toml_value(SAFE_DEFAULTS[(section, key)])}  # {tag}{f.metadata['doc']}; "
                             "a conservative default: check")
            elif key in examples.get(section, {}):
                lines.append(f"# {key} = {_toml_value(examples[section][key])}  # {tag}{f.metadata['doc']} "
                             f"(e.g. {EXAMPLE_PROFILE}'s)")
            else:  # what the example leaves at its default
                default = f.default if not required and f.default is not None else None
                value = "..." if default is None else _toml_value(
                    f"{default!r} {f.metadata['unit']}" if "unit" in f.metadata else default)
                lines.append(f"# {key} = {value}  # {tag}{f.metadata['doc']} (the default)")
        lines.append("")
    return "\n".join(lines)

