"""JSON: the self-describing form ``load_table`` reads back (``verify`` uploads it)."""

from __future__ import annotations

import json

from ..table import LookupTable


def render(table: LookupTable) -> bytes:
    """Size, dtype, scale, units, frame, error budget, quality, provenance, crc32, values."""
    return (json.dumps(table.as_dict(), indent=2, allow_nan=False) + "\n").encode("utf-8")
