"""Physical quantities written as ``"<number> <unit>"`` strings, as in profiles.

Every dimensional profile field carries its unit explicitly; :func:`parse_quantity`
converts it to the SI unit the field is declared in, so a typo or a missing unit is
caught at load time instead of becoming a wrong torque on the bench.
"""

from __future__ import annotations

import math
import re

# For each SI unit used in the code: the spellings accepted and their factor to SI.
UNITS: dict[str, dict[str, float]] = {
    "Nm": {"Nm": 1.0, "mNm": 1e-3, "N m": 1.0, "mN m": 1e-3},
    "Nm/A": {"Nm/A": 1.0, "mNm/A": 1e-3},
    "kg m^2": {"kg m^2": 1.0, "g cm^2": 1e-7, "kg mm^2": 1e-6},
    "ohm": {"ohm": 1.0, "mohm": 1e-3},
    "H": {"H": 1.0, "mH": 1e-3, "uH": 1e-6},
    "A": {"A": 1.0, "mA": 1e-3},
    "V": {"V": 1.0},
    "degC": {"degC": 1.0},
    "K": {"K": 1.0},
    "rad": {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0, "urad": 1e-6},
    "rad/s": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0},
    "Hz": {"Hz": 1.0, "kHz": 1e3},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
    "1/s": {"1/s": 1.0},
    "A/(rad/s)": {"A/(rad/s)": 1.0, "A s/rad": 1.0},
    "A/rad": {"A/rad": 1.0},
    "Nm s/rad": {"Nm s/rad": 1.0, "mNm s/rad": 1e-3},
    "counts": {"counts": 1.0},
    "1/K": {"1/K": 1.0, "%/K": 1e-2},
    "J/K": {"J/K": 1.0},
    "K/W": {"K/W": 1.0},
    "kg m": {"kg m": 1.0, "g m": 1e-3},
    "fraction": {"fraction": 1.0, "%": 1e-2},
}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def parse_quantity(text: object, si_unit: str) -> float:
    """Return the value of ``text`` (e.g. ``"2.5 mH"``) in ``si_unit``.

    Raises ``ValueError`` with a message that names the expected unit.
    """
    accepted = UNITS[si_unit]
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise ValueError(f"expected a quantity like '1.0 {si_unit}', got {text!r}")
    if isinstance(text, (int, float)):
        raise ValueError(f"missing unit: write '{text} {si_unit}'")
    match = _QUANTITY.match(text)
    if not match:
        raise ValueError(f"cannot read {text!r} as a quantity like '1.0 {si_unit}'")
    number, unit = match.groups()
    if not unit:
        raise ValueError(f"missing unit in {text!r}: write '{number} {si_unit}'")
    if unit not in accepted:
        raise ValueError(f"unit {unit!r} is not one of {', '.join(accepted)}")
    value = float(number) * accepted[unit]
    if not math.isfinite(value):
        raise ValueError(f"{text!r} is not finite")
    return value
