"""MCAP recordings of a collection: the incremental writer and the reader.

A recording keeps every raw sample, every hold summary and every event, so analysis can be
redone offline. Layout (documented for users in ``docs/recording.md``):

* metadata record ``mavcal``: one JSON document per key — ``mavcal`` (version), ``profile``
  (the full resolved profile), ``device`` (vendor, firmware, serial, cpr...), ``method`` (name
  and every parameter), ``plan`` (what the method derived from the start position),
  ``angle_frame`` and ``start_time`` (wall clock only on real hardware: simulator recordings
  are byte-stable per seed).
* ``/mavcal/samples``: blocks of raw samples as column arrays (per-sample JSON messages at
  8 kHz would be several times larger and slower), ``/mavcal/hold``: one message per hold
  point, ``/mavcal/sweep``: one message per finished sweep traverse, ``/mavcal/log``: events
  in Foxglove's ``foxglove.Log`` schema.
* metadata record ``mavcal.status``: written last, in a ``finally``; ``complete`` is
  ``"false"`` after an abort. A file without it (the process was killed) is truncated: the
  reader refuses it unless asked to ``recover`` what was written (``collect --resume``).

Log times are device time in ns (plus a per-session offset so they keep increasing after a
resume on a device whose clock restarted).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
from mcap.records import Channel, DataEnd, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from . import __version__
from .angles import AngleFrame
from .device.base import SAMPLE_DTYPE
from .errors import InputError
from .waveform import Waveform

FORMAT_VERSION = 1
TWO_PI = 2.0 * math.pi
PROFILE = "mavcal"  # the MCAP header's profile field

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


def _samples_schema() -> dict:
    columns = {
        name: {"type": "array", "items": {"type": "number"}, "description": unit} for name, unit in SAMPLE_UNITS.items()
    }
    return {
        "title": "mavcal.SampleBlock",
        "description": "consecutive raw samples as column arrays, all of length count",
        "type": "object",
        "properties": {"count": {"type": "integer"}, **columns},
    }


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


class RecordingWriter:
    """Writes a recording incrementally; :meth:`close` (always call it, in a ``finally``)
    writes the status record and the MCAP summary, so the file is valid after an abort."""

    def __init__(self, path: str | Path, metadata: dict[str, Any], chunk_size: int = 1 << 20):
        self.path = Path(path)
        try:
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as exc:
            raise InputError(f"{self.path}: cannot write ({exc.strerror or exc})") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=f"mavcal {__version__}")
        self._channels = {}
        for topic, title, schema in (
            ("/mavcal/samples", "mavcal.SampleBlock", _samples_schema()),
            ("/mavcal/hold", "mavcal.HoldPoint", _object_schema("mavcal.HoldPoint", HOLD_FIELDS)),
            ("/mavcal/sweep", "mavcal.SweepTraverse", _object_schema("mavcal.SweepTraverse", TRAVERSE_FIELDS)),
            ("/mavcal/log", "foxglove.Log", _LOG_SCHEMA),
        ):
            schema_id = self._writer.register_schema(title, "jsonschema", _dumps(schema))
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_id)
        self._writer.add_metadata("mavcal", {key: json.dumps(value) for key, value in metadata.items()})
        self.time_offset_s = 0.0  # added to device time for MCAP log times (see begin_session)
        self._last_log_ns = 0
        self._closed = False

    def add_plan(self, plan: dict[str, Any]) -> None:
        """What the method derived from the start position (a ``mavcal.plan`` metadata record,
        written once the motor is armed; the reader puts it under ``metadata["plan"]``)."""
        self._writer.add_metadata("mavcal.plan", {"plan": json.dumps(plan)})

    def begin_session(self, device_time_s: float) -> None:
        """Make log times continue after what is already written, whatever the device clock says."""
        if self._last_log_ns:
            self.time_offset_s = self._last_log_ns / 1e9 + 1e-3 - device_time_s

    def _add(self, topic: str, time_s: float, data: dict) -> None:
        log_ns = max(0, int(round((time_s + self.time_offset_s) * 1e9)))
        self._last_log_ns = max(self._last_log_ns, log_ns)
        self._writer.add_message(self._channels[topic], log_time=log_ns, data=_dumps(data), publish_time=log_ns)

    def write_samples(self, records: np.ndarray) -> None:
        """One block message of ``RECORD_DTYPE`` records."""
        if len(records) == 0:
            return
        block: dict[str, Any] = {"count": int(len(records))}
        for name in RECORD_DTYPE.names:
            column = records[name]
            if column.dtype.kind == "f" and not np.isfinite(column).all():
                # a device may not measure a value (an ODrive without thermistor: NaN temperature)
                block[name] = [v if math.isfinite(v) else None for v in column.tolist()]
            else:
                block[name] = column.tolist()
        self._add("/mavcal/samples", float(records["time_s"][0]), block)

    def write_hold(self, summary: dict[str, Any]) -> None:
        self._add("/mavcal/hold", float(summary["time_s"]), {k: _finite(v) for k, v in summary.items()})

    def write_traverse(self, summary: dict[str, Any]) -> None:
        self._add("/mavcal/sweep", float(summary["window_end_s"]), {k: _finite(v) for k, v in summary.items()})

    def log(self, level: str, message: str, time_s: float) -> None:
        """An event on ``/mavcal/log`` (``level``: debug, info, warning, error, fatal)."""
        log_ns = max(0, int(round((time_s + self.time_offset_s) * 1e9)))
        stamp = {"sec": log_ns // 1_000_000_000, "nsec": log_ns % 1_000_000_000}
        self._add("/mavcal/log", time_s, {"timestamp": stamp, "level": LOG_LEVELS[level], "message": message,
                                          "name": "mavcal", "file": "", "line": 0})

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
        self._writer.add_message(self._channels["/mavcal/log"], log_time=log_ns, data=_dumps(event), publish_time=log_ns)

    def close(self, status: dict[str, Any]) -> None:
        """Write the status record (``complete`` true or false) and finish the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.add_metadata("mavcal.status", {
                "complete": "true" if status.get("complete") else "false",
                "status": json.dumps(status, allow_nan=False, default=_finite),
            })
            self._writer.finish()
        finally:
            self._file.close()


# --- reading ----------------------------------------------------------------------------
@dataclass
class Recording:
    """A recording as read back. See the module docstring for what each part holds."""

    path: Path
    metadata: dict[str, Any]
    status: dict[str, Any]
    samples: np.ndarray  # RECORD_DTYPE
    holds: pd.DataFrame | None  # per-point hold summaries (None for sweeps)
    traverses: pd.DataFrame | None  # per-traverse sweep summaries (None for holds)
    events: list[dict] = field(default_factory=list)
    truncated: bool = False  # the file ended early (read with recover=True)
    first_log_ns: int = 0
    last_log_ns: int = 0

    @property
    def complete(self) -> bool:
        return bool(self.status.get("complete")) and not self.truncated

    @property
    def method(self) -> str:
        return str(self.metadata["method"]["name"])

    @property
    def effort_unit(self) -> str:
        return str(self.metadata["device"].get("effort_unit", "A"))

    @property
    def device_time_s(self) -> float:
        """Device time the collection took: the span of samples in each session, summed."""
        total = 0.0
        for session in np.unique(self.samples["session"]):
            t = self.samples["time_s"][self.samples["session"] == session]
            total += float(t.max() - t.min())
        return total

    def waveform(self) -> Waveform:
        """Hold: one entry per good point; sweep: every sample of each finished traverse."""
        frame = AngleFrame.from_dict(self.metadata.get("angle_frame") or {})
        common = dict(effort_unit=self.effort_unit, kind=self.method, source=str(self.path), frame=frame,
                      metadata=self.metadata)
        if self.method == "hold":
            good = self.holds[self.holds["ok"]] if self.holds is not None else pd.DataFrame(columns=list(HOLD_FIELDS))
            return Waveform(
                angle_rad=good["angle_rad"].to_numpy(float),
                direction=good["direction"].to_numpy(np.int8),
                effort=good["effort_mean"].to_numpy(float),
                effort_std=good["effort_std"].to_numpy(float),
                n_samples=good["n_samples"].to_numpy(np.int64),
                temperature_c=good["temperature_c"].to_numpy(float),
                time_s=good["time_s"].to_numpy(float),
                **common,
            )
        s = self.sweep_samples()
        return Waveform(angle_rad=s["angle_rad"], direction=s["direction"], effort=s["effort"], time_s=s["time_s"],
                        velocity_rad_s=s["velocity_rad_s"], temperature_c=s["temperature_c"], **common)

    def forward_backward(self, bins: int | None = None) -> pd.DataFrame:
        """Raw forward/backward pairs, without any model: one row per hold point held good in
        both directions (or, for a sweep, per angle bin that both directions crossed) with
        ``angle_rad`` (measured, mean of the two), ``effort_fwd``, ``effort_bwd``, ``effort_mean``
        (their average: friction cancels) and ``friction`` (half their difference), in the
        recording's effort unit. ``bins`` (sweeps; default: the method's ``max_order`` x 8)."""
        wave = self.waveform()
        if self.method == "hold":
            key = np.round(np.mod(wave.angle_rad, TWO_PI) / TWO_PI * int(self.metadata["method"]["points"]))
            key = np.mod(key, int(self.metadata["method"]["points"])).astype(np.int64)
        else:
            bins = bins or 8 * int(self.metadata["method"]["max_order"])
            key = np.minimum((np.mod(wave.angle_rad, TWO_PI) / TWO_PI * bins).astype(np.int64), bins - 1)
        frame = pd.DataFrame({"key": key, "direction": wave.direction, "angle": np.mod(wave.angle_rad, TWO_PI),
                              "effort": wave.effort})
        # the wrapped angle of a bin near 0 can sit either side of 2*pi: average it as a circular mean
        frame["c"], frame["s"] = np.cos(frame["angle"]), np.sin(frame["angle"])
        per = frame.groupby(["key", "direction"])[["c", "s", "effort"]].mean().unstack("direction").dropna()
        if per.empty or 1 not in per["effort"].columns or -1 not in per["effort"].columns:
            return pd.DataFrame(columns=["angle_rad", "effort_fwd", "effort_bwd", "effort_mean", "friction"])
        angle = np.mod(np.arctan2(per["s"].sum(axis=1), per["c"].sum(axis=1)), TWO_PI)
        fwd, bwd = per["effort"][1].to_numpy(), per["effort"][-1].to_numpy()
        return pd.DataFrame({"angle_rad": angle.to_numpy(), "effort_fwd": fwd, "effort_bwd": bwd,
                             "effort_mean": 0.5 * (fwd + bwd), "friction": 0.5 * (fwd - bwd)})

    def sweep_samples(self) -> np.ndarray:
        """Constant-speed samples of the sweep traverses that finished (an aborted one is left out)."""
        s = self.samples[self.samples["measure"] == 1]
        if self.traverses is None or self.traverses.empty:
            return s[:0]
        done = np.zeros(len(s), bool)
        t = self.traverses
        for session, pass_index, direction in zip(t["session"], t["pass"], t["direction"]):
            done |= (s["session"] == session) & (s["pass"] == pass_index) & (s["direction"] == direction)
        return s[done]

    def summary(self) -> dict[str, Any]:
        """What ``mavcal inspect`` prints: points, directions, coverage, bad points, times."""
        method = self.metadata["method"]
        out: dict[str, Any] = {
            "file": str(self.path),
            "method": self.method,
            "complete": self.complete,
            "status": self.status.get("reason", "truncated" if self.truncated else "unknown"),
            "profile": self.metadata["profile"]["profile"]["name"],
            "device": {k: self.metadata["device"].get(k) for k in ("vendor", "model", "firmware", "serial_number", "cpr")},
            "effort_unit": self.effort_unit,
            "samples": int(len(self.samples)),
            "sessions": int(len(np.unique(self.samples["session"]))) if len(self.samples) else 0,
            "device_time_s": round(self.device_time_s, 6),
            "duration_s": round(self._duration_s(), 6),
            "converged": self.status.get("converged"),
            "events": {lvl: sum(1 for e in self.events if e.get("level") == n) for lvl, n in LOG_LEVELS.items()},
        }
        if self.method == "hold":
            holds = self.holds if self.holds is not None else pd.DataFrame(columns=list(HOLD_FIELDS))
            n = int(method["points"])
            per_direction = {}
            for d, name in ((1, "fwd"), (-1, "bwd")):
                mine = holds[holds["direction"] == d]
                if name in _directions(method) or len(mine):
                    per_direction[name] = {
                        "points": int(len(mine)),
                        "good": int(mine["ok"].sum()),
                        "coverage": round(len(set(mine[mine["ok"]]["point"].tolist())) / n, 6),
                    }
            out["points"] = {"grid": n, "planned": int(self.metadata.get("plan", {}).get("planned", 0)),
                             "recorded": int(len(holds)), "good": int(holds["ok"].sum()) if len(holds) else 0}
            out["directions"] = per_direction
            bad = holds[~holds["ok"].astype(bool)] if len(holds) else holds
            out["bad_points"] = [{"point": int(p), "direction": int(d), "pass": int(k), "commanded_rad": float(a)}
                                 for p, d, k, a in zip(bad["point"], bad["direction"], bad["pass"], bad["commanded_rad"])]
        else:
            s = self.sweep_samples()
            per_direction = {}
            for d, name in ((1, "fwd"), (-1, "bwd")):
                mine = s[s["direction"] == d]
                if name in _directions(method) or len(mine):
                    bins = np.unique((np.mod(mine["angle_rad"], 2 * np.pi) / (2 * np.pi) * 360).astype(int))
                    n_trav = 0 if self.traverses is None else int((self.traverses["direction"] == d).sum())
                    per_direction[name] = {"traverses": n_trav, "samples": int(len(mine)),
                                           "coverage": round(len(bins) / 360, 6)}
            out["passes"] = {"planned": int(method["revolutions"]),
                             "finished": 0 if self.traverses is None else int(self.traverses["pass"].nunique())}
            out["directions"] = per_direction
            out["bad_points"] = []
        return out

    def _duration_s(self) -> float:
        """Span of the recording's log times (device time, plus gaps between sessions)."""
        return (self.last_log_ns - self.first_log_ns) / 1e9


def _directions(method: dict) -> set[str]:
    d = method.get("directions", "both")
    return {"fwd", "bwd"} if d == "both" else {d}


def read_recording(path: str | Path, *, recover: bool = False) -> Recording:
    """Read a mavcal MCAP recording.

    Raises :class:`InputError` (one line, naming the file) if the file is missing, not MCAP,
    corrupt, not a mavcal recording, or truncated. With ``recover=True`` a truncated file
    (the writing process was killed) yields what was written before the cut, marked incomplete.
    """
    path = Path(path)
    try:
        handle = open(path, "rb")
    except FileNotFoundError:
        raise InputError(f"{path}: no such recording") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    topics: dict[int, str] = {}
    blocks: list[np.ndarray] = []
    holds: list[dict] = []
    traverses: list[dict] = []
    events: list[dict] = []
    meta: dict[str, dict[str, str]] = {}
    log_times: list[int] = []
    ended = False
    with handle:
        try:
            for record in StreamReader(handle, validate_crcs=True).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    target = {"/mavcal/samples": blocks, "/mavcal/hold": holds,
                              "/mavcal/sweep": traverses, "/mavcal/log": events}.get(topic)
                    if target is blocks:  # to numpy at once: a sweep has millions of numbers
                        block = _block_records(json.loads(record.data), path)
                        blocks.append(block)
                        log_times.append(record.log_time)
                        if len(block):  # a block spans its samples
                            log_times.append(record.log_time + int(round((block["time_s"][-1] - block["time_s"][0]) * 1e9)))
                    elif target is not None:
                        target.append(json.loads(record.data))
                        log_times.append(record.log_time)
                elif isinstance(record, Metadata):
                    meta[record.name] = dict(record.metadata)
                elif isinstance(record, (DataEnd, Footer)):
                    ended = True
        except InputError:
            raise
        except Exception as exc:  # the mcap package raises many kinds on damaged input
            if "mavcal" not in meta:
                raise InputError(f"{path}: not a readable MCAP recording ({type(exc).__name__}: {exc})") from None
            if not recover:
                raise InputError(f"{path}: truncated or corrupt recording ({type(exc).__name__}); "
                                 "mavcal collect --resume can recover it") from None
    if "mavcal" not in meta:
        raise InputError(f"{path}: not a mavcal recording (no 'mavcal' metadata record)")
    try:
        metadata = {key: json.loads(value) for key, value in meta["mavcal"].items()}
        if "mavcal.plan" in meta:
            metadata["plan"] = json.loads(meta["mavcal.plan"]["plan"])
        status = json.loads(meta["mavcal.status"]["status"]) if "mavcal.status" in meta else {}
        metadata["method"]["name"]
        metadata["device"]
        metadata["profile"]["profile"]["name"]
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: malformed mavcal metadata ({exc})") from None
    truncated = not ended or "mavcal.status" not in meta
    if truncated and not recover:
        raise InputError(f"{path}: truncated recording (no status record); mavcal collect --resume can recover it")
    method = metadata["method"]["name"]
    return Recording(
        path=path,
        metadata=metadata,
        status=status,
        samples=np.concatenate(blocks) if blocks else np.zeros(0, RECORD_DTYPE),
        holds=_table(holds, HOLD_FIELDS) if method == "hold" else None,
        traverses=_table(traverses, TRAVERSE_FIELDS) if method == "sweep" else None,
        events=events,
        truncated=truncated,
        first_log_ns=min(log_times, default=0),
        last_log_ns=max(log_times, default=0),
    )


def _block_records(block: dict, path: Path) -> np.ndarray:
    """One ``/mavcal/samples`` block message as ``RECORD_DTYPE`` records."""
    try:
        out = np.zeros(int(block["count"]), RECORD_DTYPE)
        for name in RECORD_DTYPE.names:
            out[name] = np.asarray(block[name], dtype=RECORD_DTYPE[name])
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"{path}: malformed sample block ({type(exc).__name__}: {exc})") from None
    return out


def _table(rows: list[dict], fields: dict[str, tuple[str, str]]) -> pd.DataFrame:
    kinds = {"integer": "int64", "number": "float64", "boolean": "bool"}
    frame = pd.DataFrame(rows, columns=list(dict.fromkeys([*fields, *(k for r in rows for k in r)])))
    for name, (kind, _unit) in fields.items():
        if kind == "number":
            frame[name] = pd.to_numeric(frame[name], errors="coerce").astype("float64")
        else:
            frame[name] = frame[name].astype(kinds[kind])
    return frame
