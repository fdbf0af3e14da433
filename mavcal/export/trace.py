"""Traceability: which motor a table belongs to, when and how it was calibrated.

One record (:func:`trace_of`) from the model's provenance: the device serial number, the UTC
date-time the calibration recording started (null for the simulator, whose recordings are
byte-stable per seed), the mean winding temperature during it, the mavcal version and the
model's sha256. Every table format, ``summary.json`` and the report header carry it.
"""

from __future__ import annotations

import datetime
from typing import Any

from ..model import CoggingModel
from ..table import LookupTable
from ..table.build import model_sha256

TRACE_KEYS = ("serial_number", "calibrated_utc", "temperature_c", "mavcal_version", "model_sha256")


def trace_of(model_provenance: dict[str, Any], mavcal_version: str | None, model_sha256: str | None) -> dict[str, Any]:
    """The traceability record; None where a field is unknown (e.g. a CSV from elsewhere)."""
    serial = model_provenance.get("device_serial_number")
    if isinstance(serial, list):
        serial = ", ".join(str(s) for s in serial)
    return {"serial_number": serial, "calibrated_utc": _utc_seconds(model_provenance.get("calibrated_utc")),
            "temperature_c": model_provenance.get("temperature_c"), "mavcal_version": mavcal_version,
            "model_sha256": model_sha256}


def _utc_seconds(text: str | None) -> str | None:
    """An ISO 8601 time as ``YYYY-MM-DDTHH:MM:SSZ`` (UTC, whole seconds)."""
    if not text:
        return None
    try:
        stamp = datetime.datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        return str(text)
    if stamp.tzinfo is not None:
        stamp = stamp.astimezone(datetime.timezone.utc)
    return stamp.strftime("%Y-%m-%dT%H:%M:%SZ")


def table_trace(table: LookupTable) -> dict[str, Any]:
    """The record of a :class:`~mavcal.table.LookupTable` (from the provenance it was built with)."""
    p = table.provenance
    return trace_of(p.get("model") or {}, p.get("mavcal_version"), p.get("model_sha256"))


def model_trace(model: CoggingModel) -> dict[str, Any]:
    """The record of a :class:`~mavcal.model.CoggingModel`."""
    return trace_of(model.provenance, model.provenance.get("mavcal_version"), model_sha256(model))


def describe(trace: dict[str, Any]) -> str:
    """One line: ``serial X, calibrated 2026-12-15T00:35:00Z, 31.2 degC, mavcal 0.1.0, model sha256 ...``."""
    temperature = trace["temperature_c"]
    return (f"serial {trace['serial_number'] or 'unknown'}, calibrated {trace['calibrated_utc'] or '(time unknown)'}"
            f", {'temperature unknown' if temperature is None else f'{temperature:.1f} degC'}, "
            f"mavcal {trace['mavcal_version'] or 'unknown'}, model sha256 {trace['model_sha256'] or 'unknown'}")
