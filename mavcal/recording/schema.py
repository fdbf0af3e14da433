"""The recording format's vocabulary: record dtype, message fields with their units, JSON
schemas of the MCAP channels, and the conversions both the writer and the reader use."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ..device.values import SAMPLE_DTYPE

FORMAT_VERSION = 2  # 2: sample blocks are binary columns (1: JSON column arrays, still read)
TWO_PI = 2.0 * math.pi
PROFILE = "mavcal"  # the MCAP header's profile field
# Sample blocks: message encoding of the binary column blocks, and of their schema (a JSON
# document declaring the columns in order, with dtype and unit).
COLUMNS_ENCODING = "mavcal.columns"
# The decimated per-sample channel for plotting in Foxglove: samples averaged in groups to
# about this rate [Hz], one JSON message each.
PLOT_RATE_HZ = 250.0
PLOT_FIELDS = {
    "time_s": ("number", "s, device clock, mean over the group"),
    "angle_rad": ("number", "mechanical rad, encoder frame (multi-turn)"),
    "velocity_rad_s": ("number", "mechanical rad/s (device estimate)"),
    "effort": ("number", "device effort unit, feedback only"),
    "setpoint_rad": ("number", "mechanical rad, position setpoint"),
    "direction": ("integer", "+1 forward, -1 backward"),
    "n_samples": ("integer", "raw samples averaged"),
}

# Raw samples as stored: the device's SAMPLE_DTYPE plus where in the procedure each one was taken.
RECORD_DTYPE = np.dtype(
    SAMPLE_DTYPE.descr
    + [
        ("direction", "i1"),  # +1 forward / -1 backward travel or approach
        ("pass", "i2"),  # pass index (hold: interleaved grid subset; sweep: revolution)
        ("point", "i4"),  # hold point index on the grid, -1 outside a hold (moves, sweeps)
        ("measure", "u1"),  # 1: inside a hold's averaging window or a sweep's constant-speed traverse
        ("session", "u1"),  # 0 for the first run, +1 for each --resume
    ]
)

SAMPLE_UNITS = {
    "time_s": "s, device clock",
    "angle_rad": "mechanical rad, encoder frame (multi-turn)",
    "velocity_rad_s": "mechanical rad/s (device estimate)",
    "effort": "device effort unit (metadata device.effort_unit), feedback only, excludes feedforward",
    "current_a": "A, measured q-axis current",
    "bus_voltage_v": "V",
    "temperature_c": "degC, winding",
    "faults": "device fault bit mask",
    "setpoint_rad": "mechanical rad, position setpoint",
    "feedforward": "device effort unit, compensation feedforward",
    "direction": "+1 forward, -1 backward",
    "pass": "pass index",
    "point": "hold grid point, -1 outside holds",
    "measure": "1 inside a measurement window",
    "session": "0 first run, +1 per resume",
}

HOLD_FIELDS = {
    "point": ("integer", "grid index k: commanded angle 2*pi*k/points"),
    "direction": ("integer", "+1 forward approach, -1 backward approach"),
    "pass": ("integer", "pass index"),
    "session": ("integer", "0 first run, +1 per resume"),
    "commanded_rad": ("number", "mechanical rad in [0, 2*pi), the grid angle"),
    "angle_rad": ("number", "mechanical rad, MEASURED mean angle over the window (same turn as commanded_rad)"),
    "angle_std_rad": ("number", "mechanical rad"),
    "effort_mean": ("number", "device effort unit, mean holding effort over the window"),
    "effort_std": ("number", "device effort unit, standard deviation over the window"),
    "n_samples": ("integer", "samples averaged"),
    "settle_s": ("number", "s, from arrival to settled (timeout if not settled)"),
    "attempts": ("integer", "1, or 2 after a retry"),
    "ok": ("boolean", "false: timed out twice, marked bad"),
    "velocity_mean_rad_s": ("number", "rad/s over the window"),
    "position_error_mean_rad": ("number", "rad, setpoint minus measured angle, over the window"),
    "temperature_c": ("number", "degC, winding, over the window"),
    "time_s": ("number", "s, device clock at the middle of the window"),
    "window_start_s": ("number", "s, device clock"),
    "window_end_s": ("number", "s, device clock"),
}

TRAVERSE_FIELDS = {
    "pass": ("integer", "revolution index"),
    "direction": ("integer", "+1 forward, -1 backward"),
    "session": ("integer", "0 first run, +1 per resume"),
    "speed_rad_s": ("number", "rad/s, commanded"),
    "n_samples": ("integer", "samples in the constant-speed window"),
    "velocity_mean_rad_s": ("number", "rad/s"),
    "velocity_std_rad_s": ("number", "rad/s, speed ripple"),
    "effort_mean": ("number", "device effort unit (friction + mean load)"),
    "temperature_c": ("number", "degC"),
    "window_start_s": ("number", "s, device clock"),
    "window_end_s": ("number", "s, device clock"),
}

# Foxglove's log schema (https://docs.foxglove.dev/docs/visualization/message-schemas/log).
LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
_LOG_SCHEMA = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
            "description": "Timestamp of log message (device clock)",
        },
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [{"title": name.upper(), "const": value} for name, value in LOG_LEVELS.items()],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}


def _object_schema(title: str, fields: dict[str, tuple[str, str]]) -> dict:
    return {
        "title": title,
        "type": "object",
        "properties": {name: {"type": kind, "description": unit} for name, (kind, unit) in fields.items()},
    }


def columns_schema() -> dict:
    """The declared layout of a binary sample block (format 2): a little-endian uint32
    ``count``, then each column's ``count`` values back to back, in this order and dtype."""
    return {
        "title": "mavcal.SampleColumns",
        "layout": "uint32 count (little-endian), then for each column in order: count values of its dtype",
        "columns": [{"name": name, "dtype": RECORD_DTYPE[name].newbyteorder("<").str, "unit": SAMPLE_UNITS[name]}
                    for name in RECORD_DTYPE.names],
    }


def encode_columns(records: np.ndarray) -> bytes:
    """One block of ``RECORD_DTYPE`` records as a binary message (layout: :func:`columns_schema`)."""
    parts = [np.uint32(len(records)).astype("<u4").tobytes()]
    for name in RECORD_DTYPE.names:
        parts.append(np.ascontiguousarray(records[name], dtype=RECORD_DTYPE[name].newbyteorder("<")).tobytes())
    return b"".join(parts)


def decode_columns(data: bytes, schema: dict) -> np.ndarray:
    """A binary block back to ``RECORD_DTYPE`` records, by the columns its schema declares
    (a column the schema lacks stays zero; one this mavcal does not know is skipped).
    ValueError if the message does not match the schema."""
    count = int(np.frombuffer(data, "<u4", 1)[0])
    out = np.zeros(count, RECORD_DTYPE)
    offset = 4
    for column in schema["columns"]:
        dtype = np.dtype(column["dtype"])
        end = offset + count * dtype.itemsize
        if end > len(data):
            raise ValueError(f"block ends inside column {column['name']!r}")
        if column["name"] in RECORD_DTYPE.names:
            out[column["name"]] = np.frombuffer(data, dtype, count, offset)
        offset = end
    if offset != len(data):
        raise ValueError(f"{len(data) - offset} bytes after the last column")
    return out


def plot_points(records: np.ndarray, group: int) -> list[dict]:
    """``records`` averaged in consecutive groups of ``group`` samples (the last may be
    shorter; a direction change starts a new group): the decimated plot channel's messages."""
    if len(records) == 0:
        return []
    run_starts = np.concatenate([[0], np.flatnonzero(np.diff(records["direction"]) != 0) + 1])
    run_ends = np.append(run_starts[1:], len(records))
    starts = np.concatenate([np.arange(a, b, group) for a, b in zip(run_starts, run_ends)])
    counts = np.diff(np.append(starts, len(records)))
    columns = {name: np.add.reduceat(records[name].astype(np.float64), starts) / counts
               for name, (kind, _) in PLOT_FIELDS.items() if kind == "number" and name in records.dtype.names}
    columns = {name: [_finite(v) for v in values.tolist()] for name, values in columns.items()}
    columns["direction"] = records["direction"][starts].astype(int).tolist()
    columns["n_samples"] = counts.tolist()
    names = list(columns)
    return [dict(zip(names, row)) for row in zip(*columns.values())]


def _finite(value: Any) -> Any:
    """JSON has no NaN or infinity: write null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _dumps(data: Any) -> bytes:
    return json.dumps(data, separators=(",", ":"), allow_nan=False).encode()


def as_records(samples: np.ndarray, *, direction: int, pass_index: int, point: int = -1,
               measure: bool | np.ndarray = False, session: int = 0) -> np.ndarray:
    """Device samples tagged with where in the procedure they were taken (``RECORD_DTYPE``)."""
    out = np.zeros(len(samples), RECORD_DTYPE)
    for name in SAMPLE_DTYPE.names:
        out[name] = samples[name]
    out["direction"] = direction
    out["pass"] = pass_index
    out["point"] = point
    out["measure"] = measure
    out["session"] = session
    return out
