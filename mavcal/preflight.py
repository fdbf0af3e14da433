"""Pre-flight: is this table safe and meant for this device? Checked before anything is uploaded
or moved (``verify``, and ``calibrate`` before its verification).

Three checks, each against the device's own info:

* **effort**: every entry, in the device's effort unit, within the device's effort limit
  (``DeviceInfo.effort_limit``; the profile's current limit when the device reports none);
* **frame**: the table is indexed in the device's encoder frame (same cpr, zero 0, direction
  +1: the frame every recording from the device is in);
* **serial**: the table was fitted on this device (its provenance names the serial).

Effort and frame failures are :class:`~mavcal.errors.InputError` (exit 2, nothing moved);
a serial mismatch, a table without a frame cpr or a device without a known limit is a
warning, and an error with ``strict``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .device.values import CompensationTable, DeviceInfo
from .errors import InputError
from .profiles import Profile
from .table.lookup import LookupTable


@dataclass(frozen=True)
class Preflight:
    """The table as it will be uploaded (device effort unit) and the warnings it passed with."""

    upload: CompensationTable
    warnings: tuple[str, ...]


def preflight(table: LookupTable, info: DeviceInfo, profile: Profile | None = None, *,
              strict: bool = False, source: str = "table") -> Preflight:
    """Check ``table`` against the device ``info`` (and ``profile``); raise InputError or return
    the compensation table to upload with any warnings. ``strict`` turns warnings into errors."""
    warnings: list[str] = []

    def doubt(message: str) -> None:
        if strict:
            raise InputError(f"{source}: {message} (refused with --strict)")
        warnings.append(f"{source}: {message}")

    if info.max_table_size is not None and table.size > info.max_table_size:
        raise InputError(f"{source}: {table.size} entries, the device holds at most {info.max_table_size}: "
                         f"export it with --size {info.max_table_size} or smaller")
    upload = table.to_compensation_table(info.effort_unit)
    limit, limit_source = effort_limit(info, profile)
    peak = float(np.max(np.abs(upload.values)))
    if limit is None:
        doubt(f"the device reports no effort limit and no profile gives one: the table's peak "
              f"{peak:.4g} {info.effort_unit} is unchecked")
    elif peak > limit:
        raise InputError(f"{source}: entries reach {peak:.4g} {info.effort_unit}, beyond the {limit_source} "
                         f"of {limit:.4g} {info.effort_unit}: refusing to upload")

    frame = table.frame
    if frame.cpr is None:
        doubt(f"the table's angle frame has no cpr: cannot confirm it is this device's {info.cpr}-count encoder frame")
    elif frame.cpr != info.cpr:
        raise InputError(f"{source}: the table is for a {frame.cpr}-count encoder, the device has {info.cpr} "
                         "counts per revolution: wrong angle frame")
    if frame.direction != 1 or (frame.zero_counts % (frame.cpr or info.cpr)) != 0:
        raise InputError(f"{source}: the table's angle frame (zero_counts {frame.zero_counts}, direction "
                         f"{frame.direction:+d}) is not the device's (zero_counts 0, direction +1)")

    serials = table_serials(table)
    if not serials:
        doubt(f"the table records no device serial: cannot confirm it was fitted on {info.serial_number}")
    elif info.serial_number not in serials:
        doubt(f"the table was fitted on device {', '.join(serials)}, this is {info.serial_number}")
    return Preflight(upload, tuple(warnings))


def effort_limit(info: DeviceInfo, profile: Profile | None) -> tuple[float | None, str]:
    """The effort limit [device effort unit] a table must stay within, and where it comes from."""
    if math.isfinite(info.effort_limit) and info.effort_limit > 0:
        return float(info.effort_limit), "device's effort limit"
    if profile is not None:
        if info.effort_unit == "A":
            return profile.limits.current_a, "profile's current limit"
        if info.effort_unit == "Nm":
            return profile.limits.current_a * profile.motor.kt_nm_per_a, "profile's current limit x kt"
    return None, ""


def table_serials(table: LookupTable) -> list[str]:
    """Device serial numbers the table's model was fitted from (its provenance)."""
    recorded = (table.provenance.get("model") or {}).get("device_serial_number")
    if recorded is None:
        return []
    return [str(s) for s in recorded] if isinstance(recorded, list) else [str(recorded)]
