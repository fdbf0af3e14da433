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

from .profiles import REAL_SECTIONS

# Conservative starting values for safety limits a device does not report (written active,
# marked "check"): they only ever stop a run early.
SAFE_DEFAULTS = {("limits", "temperature"): "70 degC", ("limits", "position_error"): "0.5 rad"}
# Illustrative values for commented-out optional lines (a 12N14P gimbal motor).
EXAMPLES = {"slots": 12, "poles": 14, "kt": "0.095 Nm/A", "inertia": "6.0e-6 kg m^2", "phase_resistance": "10 ohm",
            "phase_inductance": "2.5 mH", "viscous": "1.0e-6 Nm s/rad", "magnet_temp_coeff": "-0.12 %/K",
            "cpr": 16384, "current": "1.0 A", "overcurrent_trip": "1.5 A", "loop_rate": "8 kHz",
            "pos_gain": "60 1/s", "vel_gain": "0.02 A s/rad", "vel_integrator_gain": "1.0 A/rad",
            "vel_estimator_bandwidth": "160 Hz", "current_bandwidth": "1 kHz", "effort_unit": "A",
            "bus_voltage": "12 V"}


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
            else:
                lines.append(f"# {key} = {_toml_value(EXAMPLES[key])}  # {tag}{f.metadata['doc']}")
        lines.append("")
    return "\n".join(lines)

