"""The firmware lookup table: a cogging model sampled, sized, quantized and checked.

Semantics (fixed, documented in ``docs/tables.md``): ``values[i]`` is the feedforward effort
[``units``] the firmware ADDS to its controller output when the measured mechanical angle is
``2*pi*i/size`` rad in the model's encoder frame; between entries it interpolates linearly,
wrapping at one revolution. Integer tables store ``stored[i]`` with ``values[i] = stored[i] *
scale``.

:mod:`.lookup` holds the table as a value (storage, units, budget, serialisation, loading);
:mod:`.build` makes one from a model. API (what ``export-table``, ``verify`` and ``calibrate`` call)::

    table = build_table(model, size="auto", dtype="float32", units=None, max_interp_error=0.01)
    table.budget                     # ErrorBudget vs the model, in table units
    table.evaluate(angle_rad)        # physical effort, interpolated as firmware and simulator do
    table.lookup_counts(raw_counts)  # exactly what the generated C integer path returns
    table.to_compensation_table("A") # mavcal.device.CompensationTable for Device.upload_table
    table.crc32                      # CRC-32 of the little-endian payload (C, bin and JSON agree)
    table = load_table("table.json") # the JSON export form; checks schema, version and crc32
    mavcal.export.write_table(table, path, fmt)   # c, json, csv, bin, moteus, odrive
"""

from .build import (
    DEFAULT_MAX_TOTAL_ERROR,
    build_smallest_table,
    build_table,
    choose_size,
    least_squares_entries,
    model_effort,
    model_sha256,
    quantize,
)
from .lookup import (
    ADDED_RIPPLE_SHARE,
    DEFAULT_MAX_INTERP_ERROR,
    DTYPES,
    MAX_SIZE,
    MIN_GRID_POINTS,
    MIN_SIZE,
    SCHEMA,
    SEMANTICS,
    UNITS,
    VERSION,
    EffortConversion,
    ErrorBudget,
    LookupTable,
    StorageType,
    check_size,
    load_table,
    remaining_with,
    ripple_allowance,
)

__all__ = [
    "ADDED_RIPPLE_SHARE", "DEFAULT_MAX_INTERP_ERROR", "DEFAULT_MAX_TOTAL_ERROR", "DTYPES", "MAX_SIZE",
    "MIN_GRID_POINTS", "MIN_SIZE", "SCHEMA", "SEMANTICS", "UNITS", "VERSION", "EffortConversion", "ErrorBudget",
    "LookupTable", "StorageType", "build_smallest_table", "build_table", "check_size", "choose_size",
    "least_squares_entries", "load_table", "model_effort", "model_sha256", "quantize", "remaining_with",
    "ripple_allowance",
]
