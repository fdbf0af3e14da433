"""JSON: the self-describing form ``load_table`` reads back (``verify`` uploads it)."""

from __future__ import annotations

import json

from ..table import LookupTable
from .trace import table_trace


def render(table: LookupTable) -> bytes:
    """Schema, trace (serial, UTC time, temperature, version, model sha256), size, dtype, scale,
    units, frame, error budget, quality, provenance, crc32, values."""
    doc = table.as_dict()
    doc = {**{k: doc.pop(k) for k in ("schema", "version", "semantics")}, "trace": table_trace(table), **doc}
    return (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode("utf-8")
