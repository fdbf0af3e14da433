"""CAN protocol v2 (and its subset v1): protocol messages <-> classic CAN frames, through ``mavcal_v1.dbc``.

Frame id = ``(code << 5) | node`` (11 bits: 6-bit message code, node 1..31); the DBC lists
every message for node 0. A request is a ``Command`` frame, preceded by the ``Set*`` /
``TableWrite`` frames whose values it applies; a reply is a ``Reply`` or ``Error`` frame,
preceded by the data frames it returns; a sample is a ``SampleHead`` and nine ``Sample*``
frames. The two assemblers here put multi-frame messages back together and drop (and count)
what is incomplete, so a lost frame becomes a detected loss, never a wrong value.
"""

from __future__ import annotations

from collections import Counter
from functools import lru_cache
from importlib import resources

import cantools
import numpy as np

from ..device.values import SAMPLE_DTYPE
from .messages import (
    INFO_TEXT_FIELDS,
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

NODE_BITS = 5
NODE_MASK = (1 << NODE_BITS) - 1
MAX_STREAM_COUNT = (1 << 20) - 1  # StreamEnd.Count is 20 bits: longer streams are split
TABLE_CHUNK_VALUES = 32  # 16 TableWrite frames per TABLE_CHUNK
TEXT_BYTES = 6
SAMPLE_FRAMES = 10  # SampleHead + nine Sample* frames


def frame_bits(data_bytes: int = 8) -> int:
    """Bits a classic CAN data frame with an 11-bit id occupies on the bus, worst-case bit
    stuffing and the 3-bit interframe space included (135 for 8 data bytes)."""
    stuffed = 34 + 8 * data_bytes  # SOF..CRC: the bits stuffing applies to
    return stuffed + (stuffed - 1) // 4 + 13  # + stuff bits + CRC delimiter, ACK, EOF, IFS

# Sample frames after SampleHead, in order: (DBC message, signal, SAMPLE_DTYPE field).
SAMPLE_FIELDS = (
    ("SampleTime", "TimeS", "time_s"),
    ("SampleAngle", "AngleRad", "angle_rad"),
    ("SampleVelocity", "VelocityRadS", "velocity_rad_s"),
    ("SampleEffort", "Effort", "effort"),
    ("SampleCurrent", "CurrentA", "current_a"),
    ("SampleBusVoltage", "BusVoltageV", "bus_voltage_v"),
    ("SampleTemperature", "TemperatureC", "temperature_c"),
    ("SampleSetpoint", "SetpointRad", "setpoint_rad"),
    ("SampleFeedforward", "Feedforward", "feedforward"),
)
# Staged values a command applies: command -> ((DBC message, signal, request arg), ...)
STAGED = {
    Command.SET_GAINS: (("SetPosGain", "PosGainPerS", "pos_gain_per_s"), ("SetVelGain", "VelGain", "vel_gain"),
                        ("SetVelIntGain", "VelIntegratorGain", "vel_integrator_gain")),
    Command.SET_POSITION: (("SetVelocity", "VelocityRadS", "velocity_rad_s"), ("SetEffort", "Effort", "effort"),
                           ("SetAngle", "AngleRad", "angle_rad")),
    Command.SET_VELOCITY: (("SetVelocity", "VelocityRadS", "velocity_rad_s"),),
    Command.SET_EFFORT: (("SetEffort", "Effort", "effort"),),
    Command.MOVE: (("SetVelocity", "VelocityRadS", "speed_rad_s"), ("SetAccel", "AccelRadS2", "accel_rad_s2"),
                   ("SetAngle", "AngleRad", "target_rad")),
    Command.SET_PARAM: (("SetParamValue", "ParamValue", "value"),),
}
GAIN_FRAMES = (("GainPos", "PosGainPerS", "pos_gain_per_s"), ("GainVel", "VelGain", "vel_gain"),
               ("GainVelInt", "VelIntegratorGain", "vel_integrator_gain"))
# Command-frame signals <-> request args, and Reply-frame signals <-> reply data.
COMMAND_SIGNALS = {
    Command.HELLO: {"ProtocolVersion": "protocol_version"},
    Command.SET_MODE: {"Mode": "mode"},
    Command.STREAM: {"StreamDecimation": "decimation", "StreamCount": "count", "StreamAverage": "average"},
    Command.TABLE_BEGIN: {"TableSize": "size", "TableUnits": "units"},
    Command.TABLE_CHUNK: {"ChunkOffset": "offset", "ChunkCrc": "crc32"},
    Command.TABLE_COMMIT: {"TableCrc": "crc32"},
    Command.TABLE_READ: {"ReadOffset": "offset", "ReadCount": "count"},
    Command.SET_COMPENSATION: {"Enabled": "enabled"},
    Command.SET_PARAM: {"SetParamId": "param"},
    Command.GET_PARAM: {"GetParamId": "param"},
}
REPLY_SIGNALS = {
    Command.HELLO: {"ProtocolVersion": "protocol_version", "Capabilities": "capabilities",
                    "WatchdogMs": "watchdog_ms", "MaxTableSize": "max_table_size"},
    Command.GET_INFO: {"Cpr": "cpr", "EffortUnit": "effort_unit", "TextFrames": "text_frames"},
    Command.TABLE_READ: {"ReadCrc": "crc32"},
    Command.STREAM: {"StreamCycles": "cycles", "StreamAverage": "average"},  # v2 (0 from a v1 device)
    Command.GET_COMPENSATION: {"TableSize": "size", "Enabled": "enabled", "TableCrc": "crc32"},
    Command.SET_PARAM: {"SetParamId": "param"},
    Command.GET_PARAM: {"GetParamId": "param"},
}
PARAM_COMMANDS = (Command.SET_PARAM, Command.GET_PARAM)  # their reply's value comes in a ParamValue frame


@lru_cache(maxsize=1)
def database() -> cantools.database.can.Database:
    """The protocol's DBC, shipped inside the package."""
    text = resources.files("mavcal.protocol").joinpath("mavcal_v1.dbc").read_text(encoding="utf-8")
    return cantools.database.load_string(text, database_format="dbc")


def code_of(name: str) -> int:
    return database().get_message_by_name(name).frame_id >> NODE_BITS


class CanCodec:
    """Encodes and decodes frames by DBC message name for one node id."""

    def __init__(self, node: int):
        if not 1 <= node <= NODE_MASK:
            raise ValueError(f"node id must be 1..{NODE_MASK}")
        self.node = node
        db = database()
        self._by_code = {m.frame_id >> NODE_BITS: m for m in db.messages}
        self._by_name = {m.name: m for m in db.messages}

    def frame(self, name: str, signals: dict) -> tuple[int, bytes]:
        message = self._by_name[name]
        return message.frame_id | self.node, message.encode(signals)

    def decode(self, frame_id: int, data: bytes) -> tuple[str, dict] | None:
        """(message name, signals), or None for a frame that is not ours or not decodable."""
        if frame_id & NODE_MASK != self.node:
            return None
        message = self._by_code.get(frame_id >> NODE_BITS)
        if message is None:
            return None
        try:
            return message.name, message.decode(bytes(data), decode_choices=False)
        except (cantools.database.DecodeError, ValueError, KeyError):
            return None


def _pairs(values: np.ndarray) -> list[dict]:
    padded = np.append(values, np.float32(0.0)) if len(values) % 2 else values
    return [{"Value0": float(padded[i]), "Value1": float(padded[i + 1])} for i in range(0, len(padded), 2)]


def _text_chunks(text: str) -> list[int]:
    raw = text.encode("utf-8")
    raw = raw.ljust(max(1, -(-len(raw) // TEXT_BYTES)) * TEXT_BYTES, b"\x00")
    return [int.from_bytes(raw[i : i + TEXT_BYTES], "little") for i in range(0, len(raw), TEXT_BYTES)]


# --- host side ------------------------------------------------------------------------
def encode_host(codec: CanCodec, message: HostMessage) -> list[tuple[int, bytes]]:
    if isinstance(message, Heartbeat):
        return [codec.frame("Heartbeat", {"Counter": message.counter & 0xFF})]
    frames = [codec.frame(name, {signal: message.args[arg]}) for name, signal, arg in STAGED.get(message.command, ())]
    if message.command is Command.TABLE_CHUNK:
        frames += [codec.frame("TableWrite", pair) for pair in _pairs(np.asarray(message.args["values"], "<f4"))]
    signals = {"Command": int(message.command), "Tag": message.tag & 0xFF}
    # (a v1 request has no "average": its bytes are v1's)
    signals.update({signal: message.args.get(arg, 0) for signal, arg in COMMAND_SIGNALS.get(message.command, {}).items()})
    return frames + [codec.frame("Command", signals)]


class HostAssembler:
    """Device frames -> device messages, for the host. Knows which tags it sent GET_STATE
    with, so that sample goes into the reply instead of being taken for a stream sample."""

    def __init__(self, codec: CanCodec):
        self.codec = codec
        self.dropped: Counter[str] = Counter()
        self._state_tags: set[int] = set()
        self._read_counts: dict[int, int] = {}
        self._data: dict = {}  # data frames waiting for their Reply
        self._sample: dict | None = None  # a sample being assembled

    def sent(self, message: HostMessage) -> None:
        if isinstance(message, Request):
            if message.command is Command.GET_STATE:
                self._state_tags.add(message.tag)
            elif message.command is Command.TABLE_READ:
                self._read_counts[message.tag] = message.args["count"]

    def feed(self, frame_id: int, data: bytes) -> DeviceMessage | None:
        decoded = self.codec.decode(frame_id, data)
        if decoded is None:
            self.dropped["foreign or undecodable frame"] += 1
            return None
        name, s = decoded
        if name == "SampleHead":
            if self._sample is not None:
                self.dropped["incomplete sample"] += 1
            self._sample = {"tag": s["Tag"], "seq": s["Seq"], "faults": s["Faults"], "next": 0,
                            "record": np.zeros((), SAMPLE_DTYPE)}
            self._sample["record"]["faults"] = s["Faults"]
            return None
        if name.startswith("Sample"):
            return self._sample_field(name, s)
        if name == "InfoText":
            self._data.setdefault("text", {})[(s["Field"], s["Chunk"])] = s["Text"]
        elif name == "InfoLoopRate":
            self._data["loop_rate_hz"] = s["LoopRateHz"]
        elif name == "InfoEffortLimit":
            self._data["effort_limit"] = s["EffortLimit"]
        elif name.startswith("Gain"):
            ((signal, value),) = s.items()
            self._data[next(arg for n, sig, arg in GAIN_FRAMES if n == name)] = value
        elif name == "TableRead":
            self._data.setdefault("values", []).extend((s["Value0"], s["Value1"]))
        elif name == "ParamValue":
            self._data["value"] = s["ParamValue"]
        elif name == "Reply":
            return self._reply(s)
        elif name == "Error":
            self._data = {}
            return ErrorReply(s["Command"], s["Tag"], s["Code"], s["Detail"])
        elif name == "StreamEnd":
            try:
                status = StreamStatus(s["Status"])
            except ValueError:
                self.dropped["bad stream status"] += 1
                return None
            return StreamEnd(s["Tag"], status, s["Faults"], s["Count"])
        elif name == "Boot":
            return Boot(s["ProtocolVersion"])
        else:
            self.dropped[f"unexpected {name}"] += 1  # a host frame: another host on the bus?
        return None

    def _sample_field(self, name: str, s: dict) -> Sample | None:
        sample = self._sample
        if sample is None:
            self.dropped["orphan sample frame"] += 1  # the rest of a sample already dropped
            return None
        if SAMPLE_FIELDS[sample["next"]][0] != name:
            self.dropped["incomplete sample"] += 1  # a frame of it was lost
            self._sample = None
            return None
        _, signal, field = SAMPLE_FIELDS[sample["next"]]
        sample["record"][field] = s[signal]
        sample["next"] += 1
        if sample["next"] < len(SAMPLE_FIELDS):
            return None
        self._sample = None
        record = sample["record"][()]
        if sample["tag"] in self._state_tags:
            self._data["sample"] = record
            return None
        return Sample(sample["tag"], sample["seq"], record)

    def _reply(self, s: dict) -> Reply | None:
        data, self._data = self._data, {}
        try:
            command = Command(s["Command"])
        except ValueError:
            self.dropped["reply to unknown command"] += 1
            return None
        out = {arg: s[signal] for signal, arg in REPLY_SIGNALS.get(command, {}).items()}
        if command is Command.GET_INFO:
            text = data.get("text", {})
            if len(text) != out.pop("text_frames") or "loop_rate_hz" not in data or "effort_limit" not in data:
                self.dropped["incomplete info"] += 1
                return None
            for index, name in enumerate(INFO_TEXT_FIELDS):
                chunks = [text[key] for key in sorted(text) if key[0] == index]
                raw = b"".join(c.to_bytes(TEXT_BYTES, "little") for c in chunks)
                out[name] = raw.rstrip(b"\x00").decode("utf-8", "replace")
            out["loop_rate_hz"], out["effort_limit"] = data["loop_rate_hz"], data["effort_limit"]
        elif command is Command.GET_GAINS:
            if any(arg not in data for _, _, arg in GAIN_FRAMES):
                self.dropped["incomplete gains"] += 1
                return None
            out.update({arg: data[arg] for _, _, arg in GAIN_FRAMES})
        elif command is Command.GET_STATE:
            self._state_tags.discard(s["Tag"])
            if "sample" not in data:
                self.dropped["reply without its sample"] += 1
                return None
            out["sample"] = data["sample"]
        elif command is Command.TABLE_READ:
            count = self._read_counts.pop(s["Tag"], len(data.get("values", [])))
            out["values"] = np.asarray(data.get("values", [])[:count], dtype=np.float64)
        elif command in PARAM_COMMANDS:
            if "value" not in data:
                self.dropped["reply without its parameter value"] += 1
                return None
            out["value"] = data["value"]
        return Reply(command, s["Tag"], out)


# --- device side ----------------------------------------------------------------------
class DeviceAssembler:
    """Host frames -> requests, for the device: keeps the staged Set*/TableWrite values."""

    def __init__(self, codec: CanCodec):
        self.codec = codec
        self._staged: dict[str, float] = {}
        self._table: list[float] = []
        self._table_size = 0  # from the last TABLE_BEGIN: trims a final chunk's padding

    def feed(self, frame_id: int, data: bytes):
        """A Request, a Heartbeat, a ``(tag, command, reason)`` for a bad request, or None."""
        decoded = self.codec.decode(frame_id, data)
        if decoded is None:
            return None
        name, s = decoded
        if name == "Heartbeat":
            return Heartbeat(s["Counter"])
        if name == "TableWrite":
            self._table += [s["Value0"], s["Value1"]]
            return None
        if name.startswith("Set"):
            ((signal, value),) = s.items()
            self._staged[name] = value
            return None
        if name != "Command":
            return None  # a device frame: another device on this node id?
        try:
            command = Command(s["Command"])
        except ValueError:
            return (s["Tag"], s["Command"], "unknown command")
        args = {arg: s[signal] for signal, arg in COMMAND_SIGNALS.get(command, {}).items()}
        staged, self._staged = self._staged, {}  # every Command consumes what was staged before it
        table, self._table = self._table, []
        for message_name, _, arg in STAGED.get(command, ()):
            if message_name not in staged:
                return (s["Tag"], int(command), f"{command.name}: the {message_name} frame is missing")
            args[arg] = staged[message_name]
        if command is Command.TABLE_BEGIN:
            self._table_size = args["size"]
        elif command is Command.TABLE_CHUNK:
            values = table
            if len(values) == self._table_size - args["offset"] + 1:
                values = values[:-1]  # the padding of a final odd chunk
            args["values"] = np.asarray(values, "<f4")
        return Request(command, s["Tag"], args)


def encode_device(codec: CanCodec, message: DeviceMessage) -> list[tuple[int, bytes]]:
    f = codec.frame
    if isinstance(message, Sample):
        return _sample_frames(codec, message.tag, message.seq, message.record)
    if isinstance(message, StreamEnd):
        return [f("StreamEnd", {"Tag": message.tag, "Status": int(message.status), "Count": message.count,
                                "Faults": message.faults})]
    if isinstance(message, ErrorReply):
        return [f("Error", {"Command": message.command, "Tag": message.tag, "Code": message.code,
                            "Detail": message.detail})]
    if isinstance(message, Boot):
        return [f("Boot", {"ProtocolVersion": message.protocol_version})]
    frames = []
    data = dict(message.data)
    c = message.command
    if c is Command.GET_INFO:
        texts = [(i, _text_chunks(data[name])) for i, name in enumerate(INFO_TEXT_FIELDS)]
        frames += [f("InfoText", {"Field": i, "Chunk": n, "Text": chunk}) for i, chunks in texts
                   for n, chunk in enumerate(chunks)]
        frames += [f("InfoLoopRate", {"LoopRateHz": data["loop_rate_hz"]}),
                   f("InfoEffortLimit", {"EffortLimit": data["effort_limit"]})]
        data["text_frames"] = sum(len(chunks) for _, chunks in texts)
    elif c is Command.GET_GAINS:
        frames += [f(name, {signal: data[arg]}) for name, signal, arg in GAIN_FRAMES]
    elif c is Command.GET_STATE:
        frames += _sample_frames(codec, message.tag, 0, data["sample"])
    elif c is Command.TABLE_READ:
        frames += [f("TableRead", pair) for pair in _pairs(np.asarray(data["values"], "<f4"))]
    elif c in PARAM_COMMANDS:
        frames.append(f("ParamValue", {"ParamValue": data["value"]}))
    signals = {"Command": int(c), "Tag": message.tag}
    signals.update({signal: data.get(arg, 0) for signal, arg in REPLY_SIGNALS.get(c, {}).items()})
    return frames + [f("Reply", signals)]


def _sample_frames(codec: CanCodec, tag: int, seq: int, record: np.void) -> list[tuple[int, bytes]]:
    frames = [codec.frame("SampleHead", {"Tag": tag, "Seq": seq & 0xFFFFFF, "Faults": int(record["faults"])})]
    return frames + [codec.frame(name, {signal: float(record[field])}) for name, signal, field in SAMPLE_FIELDS]
