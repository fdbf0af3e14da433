"""CSV: one row per entry, for spreadsheets and firmware build scripts."""

from __future__ import annotations

import math

import numpy as np

from ..table import LookupTable


def render(table: LookupTable) -> bytes:
    """Columns ``index, angle_rad, stored, effort_<units>`` (effort = stored * scale)."""
    rows = [f"index,angle_rad,stored,effort_{table.units}"]
    is_float = table.storage.int_max is None
    for i, (stored, value) in enumerate(zip(table.stored, table.values)):
        stored_text = str(np.float32(stored)) if is_float else str(int(stored))
        rows.append(f"{i},{2.0 * math.pi * i / table.size!r},{stored_text},{float(value)!r}")
    return ("\n".join(rows) + "\n").encode("ascii")
