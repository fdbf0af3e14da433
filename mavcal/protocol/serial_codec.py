"""Serial protocol v2 (and its subset v1): protocol messages <-> frame payloads (``[kind u8][tag u8][body]``).

Framing (COBS + CRC-16) is :mod:`mavcal.protocol.framing`; this module lays out the body of
each message, little-endian throughout. Kinds 1-20 and 40-41 are the :class:`Command` requests,
0x00 is the host heartbeat, 0xA0-0xA4 are what the device sends.
"""

from __future__ import annotations

import struct

import numpy as np

from ..device.values import SAMPLE_DTYPE
from .messages import (
    INFO_TEXT_FIELDS,
    WIRE_SAMPLE_DTYPE,
    Boot,
    Command,
    DeviceMessage,
    ErrorReply,
    Heartbeat,
    HostMessage,
    Reply,
    Request,
    Sample,
    StreamEnd,
    StreamStatus,
)

KIND_HEARTBEAT = 0x00
KIND_REPLY = 0xA0
KIND_ERROR = 0xA1
KIND_SAMPLE = 0xA2
KIND_STREAM_END = 0xA3
KIND_BOOT = 0xA4


class DecodeError(ValueError):
    """A payload that passed its CRC but does not parse as a protocol v1 message."""


# Fixed-layout request bodies; TABLE_CHUNK is followed by its float32 values.
_REQUEST_BODY = {
    Command.HELLO: "<B",
    Command.SET_MODE: "<B",
    Command.SET_GAINS: "<3d",
    Command.SET_POSITION: "<3d",
    Command.SET_VELOCITY: "<d",
    Command.SET_EFFORT: "<d",
    Command.STREAM: "<HI",
    Command.TABLE_BEGIN: "<HB",
    Command.TABLE_CHUNK: "<HI",
    Command.TABLE_COMMIT: "<I",
    Command.TABLE_READ: "<HB",
    Command.SET_COMPENSATION: "<B",
    Command.MOVE: "<3d",
    Command.SET_PARAM: "<Bd",
    Command.GET_PARAM: "<B",
}
_REQUEST_FIELDS = {
    Command.HELLO: ("protocol_version",),
    Command.SET_MODE: ("mode",),
    Command.SET_GAINS: ("pos_gain_per_s", "vel_gain", "vel_integrator_gain"),
    Command.SET_POSITION: ("angle_rad", "velocity_rad_s", "effort"),
    Command.SET_VELOCITY: ("velocity_rad_s",),
    Command.SET_EFFORT: ("effort",),
    Command.STREAM: ("decimation", "count"),
    Command.TABLE_BEGIN: ("size", "units"),
    Command.TABLE_CHUNK: ("offset", "crc32"),
    Command.TABLE_COMMIT: ("crc32",),
    Command.TABLE_READ: ("offset", "count"),
    Command.SET_COMPENSATION: ("enabled",),
    Command.MOVE: ("target_rad", "speed_rad_s", "accel_rad_s2"),
    Command.SET_PARAM: ("param", "value"),
    Command.GET_PARAM: ("param",),
}
_STREAM_AVERAGE = struct.Struct("<B")  # v2: STREAM's optional last byte
_REPLY_BODY = {
    Command.HELLO: ("<BBHH", ("protocol_version", "capabilities", "watchdog_ms", "max_table_size")),
    Command.GET_INFO: ("<IBdd", ("cpr", "effort_unit", "loop_rate_hz", "effort_limit")),
    Command.GET_GAINS: ("<3d", ("pos_gain_per_s", "vel_gain", "vel_integrator_gain")),
    Command.TABLE_READ: ("<I", ("crc32",)),
    Command.GET_COMPENSATION: ("<HBI", ("size", "enabled", "crc32")),
    Command.STREAM: ("<HB", ("cycles", "average")),  # v2; a v1 reply is empty
    Command.SET_PARAM: ("<Bd", ("param", "value")),
    Command.GET_PARAM: ("<Bd", ("param", "value")),
}
# Bytes a sample occupies on the line: kind, tag, seq and the fields, CRC-16, one COBS code
# byte (the payload is under 254 bytes) and the delimiter.
SAMPLE_LINE_BYTES = 2 + WIRE_SAMPLE_DTYPE.itemsize + 2 + 1 + 1  # 86
_ERROR = struct.Struct("<BBI")
_STREAM_END = struct.Struct("<BII")


def _values(raw: bytes) -> np.ndarray:
    if len(raw) % 4:
        raise DecodeError("table values are not whole float32s")
    return np.frombuffer(raw, "<f4").astype(np.float64)


def sample_bytes(seq: int, record: np.void) -> bytes:
    wire = np.zeros(1, WIRE_SAMPLE_DTYPE)
    wire["seq"] = seq
    for name in SAMPLE_DTYPE.names:
        wire[name] = record[name]
    return wire.tobytes()


def _sample(raw: bytes) -> tuple[int, np.void]:
    if len(raw) != WIRE_SAMPLE_DTYPE.itemsize:
        raise DecodeError(f"a sample is {WIRE_SAMPLE_DTYPE.itemsize} bytes, got {len(raw)}")
    wire = np.frombuffer(raw, WIRE_SAMPLE_DTYPE)[0]
    record = np.zeros(1, SAMPLE_DTYPE)
    for name in SAMPLE_DTYPE.names:
        record[name] = wire[name]
    return int(wire["seq"]), record[0]


# --- host -> device -------------------------------------------------------------------
def encode_host(message: HostMessage) -> bytes:
    if isinstance(message, Heartbeat):
        return bytes([KIND_HEARTBEAT, message.counter & 0xFF])
    head = bytes([int(message.command), message.tag & 0xFF])
    fmt = _REQUEST_BODY.get(message.command)
    if fmt is None:
        return head
    body = struct.pack(fmt, *(message.args[name] for name in _REQUEST_FIELDS[message.command]))
    if message.command is Command.STREAM and "average" in message.args:
        body += _STREAM_AVERAGE.pack(message.args["average"])
    if message.command is Command.TABLE_CHUNK:
        body += np.asarray(message.args["values"], dtype="<f4").tobytes()
    return head + body


def decode_host(payload: bytes) -> HostMessage:
    if len(payload) < 2:
        raise DecodeError("a frame needs a kind and a tag")
    kind, tag, body = payload[0], payload[1], payload[2:]
    if kind == KIND_HEARTBEAT:
        return Heartbeat(tag)
    try:
        command = Command(kind)
    except ValueError:
        raise DecodeError(f"unknown request kind {kind:#04x}") from None
    fmt = _REQUEST_BODY.get(command)
    if fmt is None:
        if body:
            raise DecodeError(f"{command.name} takes no arguments")
        return Request(command, tag)
    size = struct.calcsize(fmt)
    sizes = (size, size + _STREAM_AVERAGE.size) if command is Command.STREAM else (size,)
    if len(body) < size or (len(body) not in sizes and command is not Command.TABLE_CHUNK):
        raise DecodeError(f"{command.name} body is {len(body)} bytes, expected {' or '.join(map(str, sizes))}")
    args = dict(zip(_REQUEST_FIELDS[command], struct.unpack(fmt, body[:size])))
    if command is Command.STREAM and len(body) > size:
        (args["average"],) = _STREAM_AVERAGE.unpack(body[size:])
    if command is Command.TABLE_CHUNK:
        args["values"] = _values(body[size:])
    return Request(command, tag, args)


# --- device -> host -------------------------------------------------------------------
def _text(value: str) -> bytes:
    raw = value.encode("utf-8")[:255]
    return bytes([len(raw)]) + raw


def encode_device(message: DeviceMessage) -> bytes:
    if isinstance(message, Sample):
        return bytes([KIND_SAMPLE, message.tag]) + sample_bytes(message.seq, message.record)
    if isinstance(message, StreamEnd):
        return bytes([KIND_STREAM_END, message.tag]) + _STREAM_END.pack(int(message.status), message.faults, message.count)
    if isinstance(message, ErrorReply):
        return bytes([KIND_ERROR, message.tag]) + _ERROR.pack(message.command, message.code, message.detail) \
            + message.message.encode("utf-8")
    if isinstance(message, Boot):
        return bytes([KIND_BOOT, 0, message.protocol_version])
    head = bytes([KIND_REPLY, message.tag, int(message.command)])
    data = message.data
    if message.command is Command.GET_STATE:
        return head + sample_bytes(0, data["sample"])
    layout = _REPLY_BODY.get(message.command)
    if layout is None or (message.command is Command.STREAM and not data):
        return head
    fmt, names = layout
    body = struct.pack(fmt, *(data[name] for name in names))
    if message.command is Command.GET_INFO:
        body += b"".join(_text(data[name]) for name in INFO_TEXT_FIELDS)
    elif message.command is Command.TABLE_READ:
        body += np.asarray(data["values"], dtype="<f4").tobytes()
    return head + body


def decode_device(payload: bytes) -> DeviceMessage:
    if len(payload) < 2:
        raise DecodeError("a frame needs a kind and a tag")
    kind, tag, body = payload[0], payload[1], payload[2:]
    if kind == KIND_SAMPLE:
        seq, record = _sample(body)
        return Sample(tag, seq, record)
    if kind == KIND_STREAM_END:
        if len(body) != _STREAM_END.size:
            raise DecodeError("bad STREAM_END length")
        status, faults, count = _STREAM_END.unpack(body)
        try:
            return StreamEnd(tag, StreamStatus(status), faults, count)
        except ValueError:
            raise DecodeError(f"unknown stream status {status}") from None
    if kind == KIND_ERROR:
        if len(body) < _ERROR.size:
            raise DecodeError("bad ERROR length")
        command, code, detail = _ERROR.unpack(body[: _ERROR.size])
        return ErrorReply(command, tag, code, detail, body[_ERROR.size :].decode("utf-8", "replace"))
    if kind == KIND_BOOT:
        if len(body) != 1:
            raise DecodeError("bad BOOT length")
        return Boot(body[0])
    if kind != KIND_REPLY or not body:
        raise DecodeError(f"unknown device frame kind {kind:#04x}")
    try:
        command = Command(body[0])
    except ValueError:
        raise DecodeError(f"reply to unknown command {body[0]}") from None
    body = body[1:]
    if command is Command.GET_STATE:
        return Reply(command, tag, {"sample": _sample(body)[1]})
    layout = _REPLY_BODY.get(command)
    if layout is None or (command is Command.STREAM and not body):
        if body:
            raise DecodeError(f"reply to {command.name} carries no data")
        return Reply(command, tag)
    fmt, names = layout
    size = struct.calcsize(fmt)
    if len(body) < size:
        raise DecodeError(f"reply to {command.name} is too short")
    data = dict(zip(names, struct.unpack(fmt, body[:size])))
    rest = body[size:]
    if command is Command.GET_INFO:
        for name in INFO_TEXT_FIELDS:
            if not rest or len(rest) < 1 + rest[0]:
                raise DecodeError("GET_INFO text fields are truncated")
            data[name] = rest[1 : 1 + rest[0]].decode("utf-8", "replace")
            rest = rest[1 + rest[0] :]
        if rest:
            raise DecodeError("GET_INFO reply has trailing bytes")
    elif command is Command.TABLE_READ:
        data["values"] = _values(rest)
    elif rest:
        raise DecodeError(f"reply to {command.name} has trailing bytes")
    return Reply(command, tag, data)
