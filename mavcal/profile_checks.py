"""Is this profile (and this recording) meant for this device? Checks on the profile and model
side, before a collection and after a fit.

* **profile vs device**: the encoder resolution and effort unit the profile declares against
  what the device reports;
* **spectrum vs profile**: the measured cogging's strongest order should be one slots and
  poles predict at low multiples (LCM multiples, 1-2x slots or poles, orders 1-2): a 9N12P
  profile on a 12N14P motor measures order 84 where 36 was expected;
* **serial**: a recording (or model) made on one unit, continued or compared on another.

Each check returns one-line warnings; :func:`settle` raises them as one InputError (exit 2)
with ``strict``. (The table-vs-device checks before an upload are :mod:`mavcal.preflight`'s.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from .device.values import DeviceInfo
from .errors import InputError
from .profiles import Profile


def profile_vs_device(profile: Profile, info: DeviceInfo) -> list[str]:
    """Mismatches between what the profile declares and what the device reports."""
    out = []
    if profile.encoder.cpr != info.cpr:
        out.append(f"profile {profile.name!r} says {profile.encoder.cpr} encoder counts per revolution, the device "
                   f"({info.model}, serial {info.serial_number}) reports {info.cpr}: is it this motor's profile?")
    if profile.controller.effort_unit != info.effort_unit:
        out.append(f"profile {profile.name!r} says effort in {profile.controller.effort_unit}, the device reports "
                   f"{info.effort_unit}: its limits are read in the device's unit")
    return out


def plausible_dominant_orders(slots: int, poles: int) -> set[int]:
    """Orders the strongest cogging harmonic of a slots/poles motor can have: multiples of
    LCM(slots, poles) (the ideal motor), 1x-2x slots or poles (imperfection), 1-2 (eccentricity,
    a gravity load)."""
    fundamental = math.lcm(slots, poles)
    return {fundamental * m for m in range(1, 4)} | {slots, 2 * slots, poles, 2 * poles, 1, 2}


def spectrum_vs_profile(orders: Iterable[int], amplitudes: Iterable[float], profile: Profile) -> list[str]:
    """A warning when the measured spectrum's strongest order is not one ``profile``'s slots and
    poles predict (``orders``/``amplitudes`` of the fitted model, any effort unit)."""
    pairs = [(abs(a), int(k)) for k, a in zip(orders, amplitudes)]
    if not pairs:
        return []
    _, strongest = max(pairs)
    m = profile.motor
    if strongest in plausible_dominant_orders(m.slots, m.poles):
        return []
    return [f"the measured cogging peaks at order {strongest}; a {m.slots}N{m.poles}P motor (profile "
            f"{profile.name!r}) peaks at {m.cogging_fundamental}, its multiples, or slot/pole orders: "
            "are slots and poles right?"]


def serial_vs_device(recorded: str | None, info: DeviceInfo, what: str) -> list[str]:
    """A warning when ``what`` (e.g. "the recording") was made on another unit than this device."""
    if recorded is None or str(recorded) == info.serial_number:
        return []
    return [f"{what} was made on device serial {recorded}, this device is {info.serial_number}"]


def settle(warnings: list[str], strict: bool) -> list[str]:
    """Return the warnings, or with ``strict`` raise them as one error (exit 2)."""
    if strict and warnings:
        raise InputError("; ".join(warnings) + " (refused with --strict)")
    return warnings
