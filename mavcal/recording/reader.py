"""Reading a mavcal MCAP recording back (layout: :mod:`mavcal.recording`)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from ..errors import InputError
from .record import Damage, Recording
from .schema import (
    COLUMNS_ENCODING,
    FORMAT_VERSION,
    HOLD_FIELDS,
    RECORD_DTYPE,
    TRAVERSE_FIELDS,
    decode_columns,
)

READ_FORMATS = tuple(range(1, FORMAT_VERSION + 1))  # every recording_format this mavcal reads


def _records(handle, damage: Damage):
    """The MCAP records in file order, chunks opened one by one: a chunk that fails its CRC or
    decompression is counted in ``damage`` and skipped, and reading goes on after it."""
    skipping = False
    try:
        for record in StreamReader(handle, emit_chunks=True, validate_crcs=True).records:
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # CRC mismatch, zstd error, a cut record inside
                    damage.chunks += 1
                    skipping = True
                    continue
                skipping = False
                yield from inner
            elif isinstance(record, MessageIndex):
                if skipping:
                    damage.messages[record.channel_id] = damage.messages.get(record.channel_id, 0) + len(record.records)
            else:
                yield record
    except CRCValidationError as exc:
        if not isinstance(exc.record, DataEnd):
            raise
        damage.data_crc = True  # explained by the chunks skipped, or damage outside them
        yield exc.record


def _ends_with_magic(handle) -> bool:
    handle.seek(0, 2)
    if handle.tell() < 8:
        return False
    handle.seek(-8, 2)
    return handle.read(8) == b"\x89MCAP0\r\n"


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
    schemas: dict[int, Schema] = {}
    column_schemas: dict[int, dict] = {}  # channel id -> declared columns of binary sample blocks
    blocks: list[np.ndarray] = []
    holds: list[dict] = []
    traverses: list[dict] = []
    events: list[dict] = []
    meta: dict[str, dict[str, str]] = {}
    log_times: list[int] = []
    ended = False
    damage = Damage()
    with handle:
        try:
            for record in _records(handle, damage):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    topics[record.id] = record.topic
                    if record.message_encoding == COLUMNS_ENCODING:
                        column_schemas[record.id] = _columns_schema(schemas.get(record.schema_id), path)
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    target = {"/mavcal/samples": blocks, "/mavcal/hold": holds,
                              "/mavcal/sweep": traverses, "/mavcal/log": events}.get(topic)
                    if target is blocks:  # to numpy at once: a sweep has millions of numbers
                        block = _block_records(record.data, column_schemas.get(record.channel_id), path)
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
            # a file that still ends with the MCAP magic was finished: it is damaged inside, not cut short
            damage.structure = _ends_with_magic(handle)
            if not recover:
                what = "corrupt recording (damaged inside a finished file)" if damage.structure else "truncated recording"
                raise InputError(f"{path}: {what} ({type(exc).__name__}); mavcal collect --resume can recover "
                                 "what it holds") from None
    if damage and not recover:
        raise InputError(f"{path}: corrupt recording: {damage.describe(topics)}")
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
        fmt = metadata["mavcal"].get("recording_format")
    except (KeyError, TypeError, AttributeError, RecursionError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: malformed mavcal metadata ({exc})") from None
    if fmt not in READ_FORMATS:
        raise InputError(f"{path}: recording format {fmt!r} is not supported (this mavcal reads "
                         f"{', '.join(map(str, READ_FORMATS))})")
    truncated = not ended or "mavcal.status" not in meta
    if truncated and not recover:
        raise InputError(f"{path}: truncated recording (no status record); mavcal collect --resume can recover it")
    return recording_from_parts(path, metadata, status, {"samples": blocks, "holds": holds, "traverses": traverses,
                                                         "events": events}, truncated=truncated and not damage.structure,
                                first_log_ns=min(log_times, default=0), last_log_ns=max(log_times, default=0),
                                damage=damage, topics=topics)


def recording_from_parts(path: Path, metadata: dict, status: dict, parts: dict[str, list], *, truncated: bool,
                         first_log_ns: int, last_log_ns: int, damage: Damage | None = None,
                         topics: dict[int, str] | None = None) -> Recording:
    """A :class:`Recording` from its decoded parts (sample blocks, hold and traverse rows, events)."""
    method = metadata["method"]["name"]
    blocks = parts["samples"]
    return Recording(
        path=Path(path),
        metadata=metadata,
        status=status,
        samples=np.concatenate(blocks) if blocks else np.zeros(0, RECORD_DTYPE),
        holds=_table(parts["holds"], HOLD_FIELDS) if method == "hold" else None,
        traverses=_table(parts["traverses"], TRAVERSE_FIELDS) if method == "sweep" else None,
        events=list(parts["events"]),
        truncated=truncated,
        damage=damage or Damage(),
        topics=dict(topics or {}),
        first_log_ns=first_log_ns,
        last_log_ns=last_log_ns,
    )


def _columns_schema(schema: Schema | None, path: Path) -> dict:
    """The declared columns of a binary sample channel (format 2)."""
    try:
        declared = json.loads(schema.data)
        declared["columns"][0]["name"], declared["columns"][0]["dtype"]
        return declared
    except (AttributeError, KeyError, IndexError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: sample channel has no usable column schema ({type(exc).__name__})") from None


def _block_records(data: bytes, columns: dict | None, path: Path) -> np.ndarray:
    """One ``/mavcal/samples`` block message as ``RECORD_DTYPE`` records: binary columns as
    its channel's schema declares them (format 2), or JSON column arrays (format 1)."""
    if columns is not None:
        try:
            return decode_columns(data, columns)
        except (ValueError, TypeError, IndexError) as exc:
            raise InputError(f"{path}: malformed sample block ({exc})") from None
    try:
        block = json.loads(data)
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
            try:
                frame[name] = frame[name].astype(kinds[kind])
            except (TypeError, ValueError):
                raise InputError(f"malformed summary records: field {name!r} is not always {kind}") from None
    return frame
