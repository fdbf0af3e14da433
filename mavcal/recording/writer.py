"""The incremental MCAP writer of a collection (layout: :mod:`mavcal.recording`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..interrupts import deferred
from .schema import (
    _LOG_SCHEMA,
    COLUMNS_ENCODING,
    HOLD_FIELDS,
    LOG_LEVELS,
    PLOT_FIELDS,
    PLOT_RATE_HZ,
    PROFILE,
    TRAVERSE_FIELDS,
    _dumps,
    _finite,
    _object_schema,
    columns_schema,
    encode_columns,
    plot_points,
)

if TYPE_CHECKING:
    from .record import Recording


class RecordingWriter:
    """Writes a recording incrementally; :meth:`close` (always call it, in a ``finally``)
    writes the status record and the MCAP summary, so the file is valid after an abort."""

    def __init__(self, path: str | Path, metadata: dict[str, Any], chunk_size: int = 1 << 20):
        self.path = Path(path)
        self._file: BinaryIO = open(self.path, "wb")  # an OSError is the caller's to report (it knows the target)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"mavcal {__version__}")
        self._channels = {}
        schema_id = self._writer.register_schema("mavcal.SampleColumns", COLUMNS_ENCODING, _dumps(columns_schema()))
        self._channels["/mavcal/samples"] = self._writer.register_channel("/mavcal/samples", COLUMNS_ENCODING, schema_id)
        for topic, title, schema in (
            ("/mavcal/plot", "mavcal.PlotPoint", _object_schema("mavcal.PlotPoint", PLOT_FIELDS)),
            ("/mavcal/hold", "mavcal.HoldPoint", _object_schema("mavcal.HoldPoint", HOLD_FIELDS)),
            ("/mavcal/sweep", "mavcal.SweepTraverse", _object_schema("mavcal.SweepTraverse", TRAVERSE_FIELDS)),
            ("/mavcal/log", "foxglove.Log", _LOG_SCHEMA),
        ):
            schema_id = self._writer.register_schema(title, "jsonschema", _dumps(schema))
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
        self._writer.add_metadata("mavcal", {key: json.dumps(value) for key, value in metadata.items()})
        self.time_offset_s = 0.0  # added to device time for MCAP log times (see begin_session)
        self._last_log_ns = 0
        self._first_log_ns: int | None = None
        self._closed = False
        # what was written, kept so the caller can use the recording without reading it back
        self._metadata = {key: json.loads(json.dumps(value)) for key, value in metadata.items()}
        self._kept: dict[str, list] = {"samples": [], "holds": [], "traverses": [], "events": []}
        self._status: dict[str, Any] = {}

    def add_plan(self, plan: dict[str, Any]) -> None:
        """What the method derived from the start position (a ``mavcal.plan`` metadata record,
        written once the motor is armed; the reader puts it under ``metadata["plan"]``)."""
        with deferred():
            self._writer.add_metadata("mavcal.plan", {"plan": json.dumps(plan)})
        self._metadata["plan"] = json.loads(json.dumps(plan))

    def begin_session(self, device_time_s: float) -> None:
        """Make log times continue after what is already written, whatever the device clock says."""
        if self._last_log_ns:
            self.time_offset_s = self._last_log_ns / 1e9 + 1e-3 - device_time_s

    def _add(self, topic: str, time_s: float, data: dict | bytes) -> None:
        log_ns = max(0, int(round((time_s + self.time_offset_s) * 1e9)))
        self._last_log_ns = max(self._last_log_ns, log_ns)
        if self._first_log_ns is None:
            self._first_log_ns = log_ns
        payload = data if isinstance(data, bytes) else _dumps(data)
        with deferred():  # a record is written whole or not at all
            self._writer.add_message(self._channels[topic], log_time=log_ns, data=payload, publish_time=log_ns)

    def write_samples(self, records: np.ndarray) -> None:
        """One binary block message of ``RECORD_DTYPE`` records, and their decimated plot points."""
        if len(records) == 0:
            return
        self._add("/mavcal/samples", float(records["time_s"][0]), encode_columns(records))
        end_ns = int(round((float(records["time_s"][-1]) + self.time_offset_s) * 1e9))
        self._last_log_ns = max(self._last_log_ns, end_ns)  # a block spans its samples (as the reader counts)
        if len(records) > 1:
            dt = float(np.median(np.diff(records["time_s"])))
            group = max(1, int(round(1.0 / (PLOT_RATE_HZ * dt)))) if dt > 0 else 1
        else:
            group = 1
        for point in plot_points(records, group):
            self._add("/mavcal/plot", point["time_s"], point)
        self._kept["samples"].append(records.copy())

    def write_hold(self, summary: dict[str, Any]) -> None:
        data = {k: _finite(v) for k, v in summary.items()}
        self._add("/mavcal/hold", float(summary["time_s"]), data)
        self._kept["holds"].append(data)

    def write_traverse(self, summary: dict[str, Any]) -> None:
        data = {k: _finite(v) for k, v in summary.items()}
        self._add("/mavcal/sweep", float(summary["window_end_s"]), data)
        self._kept["traverses"].append(data)

    def log(self, level: str, message: str, time_s: float) -> None:
        """An event on ``/mavcal/log`` (``level``: debug, info, warning, error, fatal)."""
        log_ns = max(0, int(round((time_s + self.time_offset_s) * 1e9)))
        stamp = {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000}
        event = {"timestamp": stamp, "level": LOG_LEVELS[level], "message": message, "name": "mavcal", "file": "",
                 "line": 0}
        self._add("/mavcal/log", time_s, event)
        self._kept["events"].append(event)

    def copy_from(self, rec: "Recording") -> None:
        """Re-write everything an earlier (interrupted) recording holds, for ``--resume``."""
        sessions = np.unique(rec.samples["session"]) if len(rec.samples) else np.array([0])
        for session in sessions:
            part = rec.samples[rec.samples["session"] == session]
            for start in range(0, len(part), 8192):
                self.write_samples(part[start : start + 8192])
        if rec.holds is not None:
            for row in rec.holds.to_dict("records"):
                self.write_hold({k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()})
        if rec.traverses is not None:
            for row in rec.traverses.to_dict("records"):
                self.write_traverse({k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()})
        for event in rec.events:
            self._copy_event(event)
        self._last_log_ns = max(self._last_log_ns, rec.last_log_ns)

    def _copy_event(self, event: dict) -> None:
        stamp = event.get("timestamp") or {"sec": 0, "nsec": 0}
        log_ns = int(stamp["sec"]) * 1_000_000_000 + int(stamp["nsec"])
        self._last_log_ns = max(self._last_log_ns, log_ns)
        with deferred():
            self._writer.add_message(self._channels["/mavcal/log"], log_time=log_ns, data=_dumps(event),
                                     publish_time=log_ns)
        self._kept["events"].append(event)

    def abandon(self) -> None:
        """Close the file without finishing it (writing failed: the caller deletes it)."""
        self._closed = True
        try:
            self._file.close()
        except OSError:
            pass

    def close(self, status: dict[str, Any]) -> None:
        """Write the status record (``complete`` true or false) and finish the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._status = json.loads(json.dumps(status, default=_finite))
        try:
            with deferred():  # a second Ctrl-C or SIGTERM waits until the file is finished
                self._writer.add_metadata("mavcal.status", {
                    "complete": "true" if status.get("complete") else "false",
                    "status": json.dumps(status, allow_nan=False, default=_finite),
                })
                self._writer.finish()
        finally:
            self._file.close()



    def recording(self) -> "Recording":
        """The finished recording as :func:`~mavcal.recording.read_recording` would read it back,
        from memory (``calibrate`` and ``verify`` use their collections without re-reading)."""
        from .reader import recording_from_parts

        if not self._closed:
            raise RuntimeError("close the writer first")
        return recording_from_parts(self.path, self._metadata, self._status, self._kept, truncated=False,
                                    first_log_ns=self._first_log_ns or 0, last_log_ns=self._last_log_ns)
