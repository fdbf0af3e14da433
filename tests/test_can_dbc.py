"""The CAN protocol's DBC file, the codec and the specification agree.

Every frame type the host sends (and every one the device sends) is decoded here with
cantools straight from the DBC shipped in the package, independently of the codec's own
decoding, and ``docs/protocol.md`` lists exactly the DBC's messages and ids.
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import cantools
import numpy as np
import pytest

from mavcal.device import SAMPLE_DTYPE
from mavcal.protocol.can_codec import (
    SAMPLE_FIELDS,
    CanCodec,
    encode_device,
    encode_host,
)
from mavcal.protocol.messages import (
    REQUEST_ARGS,
    Boot,
    Command,
    ErrorReply,
    Heartbeat,
    Reply,
    Request,
    Sample,
    StreamEnd,
    StreamStatus,
)

DOC = Path(__file__).resolve().parent.parent / "docs" / "protocol.md"
NODE = 5


@pytest.fixture(scope="module")
def dbc():
    with resources.as_file(resources.files("mavcal.protocol") / "mavcal_v1.dbc") as path:
        return cantools.database.load_file(str(path))


def _args(command):
    values = {"protocol_version": 1, "mode": 1, "pos_gain_per_s": 61.5, "vel_gain": 0.021, "vel_integrator_gain": 1.25,
              "angle_rad": 2.718281828459045, "velocity_rad_s": -0.5, "effort": 0.0625, "decimation": 8, "count": 4000,
              "size": 1001, "units": 0, "offset": 992, "crc32": 0xCAFEF00D, "enabled": 1,
              "values": np.array([0.5, -0.25, 0.125]), "average": 1, "target_rad": -7.25, "speed_rad_s": 0.375,
              "accel_rad_s2": 40.5, "param": 2, "value": 1.25e-7}
    args = {name: values[name] for name in REQUEST_ARGS[command]}
    if command is Command.TABLE_READ:
        args["count"] = 9
    return args


def _decode_all(dbc, frames):
    out = []
    for frame_id, data in frames:
        assert frame_id <= 0x7FF and frame_id & 0x1F == NODE  # 11-bit, node id in the low bits
        message = dbc.get_message_by_frame_id(frame_id & ~0x1F)
        out.append((message.name, message.decode(data, decode_choices=False)))
    return out


@pytest.mark.parametrize("command", list(Command))
def test_every_request_the_host_sends_decodes_with_the_dbc(dbc, command):
    args = _args(command)
    decoded = _decode_all(dbc, encode_host(CanCodec(NODE), Request(command, 42, args)))
    name, signals = decoded[-1]
    assert name == "Command" and signals["Command"] == int(command) and signals["Tag"] == 42
    carried = {}
    for frame_name, frame_signals in decoded[:-1]:
        if frame_name == "TableWrite":
            carried.setdefault("values", []).extend([frame_signals["Value0"], frame_signals["Value1"]])
        else:
            carried.update(frame_signals)
    carried.update(signals)
    by_signal = {"ProtocolVersion": "protocol_version", "Mode": "mode", "PosGainPerS": "pos_gain_per_s",
                 "VelGain": "vel_gain", "VelIntegratorGain": "vel_integrator_gain", "AngleRad": "angle_rad",
                 "VelocityRadS": "velocity_rad_s", "Effort": "effort", "StreamDecimation": "decimation",
                 "StreamCount": "count", "TableSize": "size", "TableUnits": "units", "ChunkOffset": "offset",
                 "ChunkCrc": "crc32", "TableCrc": "crc32", "ReadOffset": "offset", "ReadCount": "count",
                 "Enabled": "enabled", "StreamAverage": "average", "AccelRadS2": "accel_rad_s2",
                 "SetParamId": "param", "GetParamId": "param", "ParamValue": "value"}
    if command is Command.MOVE:  # MOVE stages its target and speed in SetAngle and SetVelocity
        by_signal.update({"AngleRad": "target_rad", "VelocityRadS": "speed_rad_s"})
    for signal, value in carried.items():
        if signal in by_signal:
            assert value == args[by_signal[signal]], signal  # f64 values exactly
    if "values" in args:
        assert carried["values"][:3] == [0.5, -0.25, 0.125] and carried["values"][3] == 0.0  # odd: padded
    assert {k for k in args if k != "values"} <= {by_signal[s] for s in carried if s in by_signal}


def test_heartbeat_decodes_with_the_dbc(dbc):
    ((name, signals),) = _decode_all(dbc, encode_host(CanCodec(NODE), Heartbeat(7)))
    assert (name, signals) == ("Heartbeat", {"Counter": 7})


def test_every_host_message_in_the_dbc_is_one_the_host_sends(dbc):
    sent = set()
    for command in Command:
        sent |= {name for name, _ in _decode_all(dbc, encode_host(CanCodec(NODE), Request(command, 1, _args(command))))}
    sent.add("Heartbeat")
    assert sent == {m.name for m in dbc.messages if m.senders == ["Host"]}


def test_device_frames_decode_with_the_dbc(dbc):
    record = np.zeros((), SAMPLE_DTYPE)
    for i, (_, _, field) in enumerate(SAMPLE_FIELDS):
        record[field] = 0.1 * (i + 1)
    record["faults"] = 4
    codec = CanCodec(NODE)
    messages = [
        Sample(3, 77, record), StreamEnd(3, StreamStatus.STOPPED, 0, 77), ErrorReply(3, 9, 4, 1), Boot(1),
        Reply(Command.GET_INFO, 1, {"cpr": 4096, "effort_unit": 0, "loop_rate_hz": 8000.0, "effort_limit": 1.5,
                                    "vendor": "mavcal", "model": "simulator/drone1306", "firmware": "x",
                                    "serial_number": "SIM-123456"}),
        Reply(Command.GET_GAINS, 2, {"pos_gain_per_s": 1.0, "vel_gain": 2.0, "vel_integrator_gain": 3.0}),
        Reply(Command.TABLE_READ, 4, {"crc32": 5, "values": np.array([1.0, 2.0, 3.0])}),
        Reply(Command.GET_COMPENSATION, 5, {"size": 1024, "enabled": 1, "crc32": 0xFFFFFFFF}),
        Reply(Command.HELLO, 6, {"protocol_version": 1, "capabilities": 63, "watchdog_ms": 500, "max_table_size": 16384}),
        Reply(Command.STREAM, 7, {"cycles": 9, "average": 1}),
        Reply(Command.GET_PARAM, 8, {"param": 1, "value": 48000.0}),
    ]
    names = set()
    for message in messages:
        decoded = _decode_all(dbc, encode_device(codec, message))
        names |= {name for name, _ in decoded}
        if isinstance(message, Sample):
            assert decoded[0][1] == {"Tag": 3, "Seq": 77, "Faults": 4}
            assert [list(s.values())[0] for _, s in decoded[1:]] == [record[f] for _, _, f in SAMPLE_FIELDS]
    assert names == {m.name for m in dbc.messages if m.senders == ["Device"]}


def test_the_protocol_document_lists_every_dbc_message_with_its_id(dbc):
    rows = dict(re.findall(r"^\|\s*`?(0x[0-9A-Fa-f]{3})`?\s*\|\s*`?(\w+)`?\s*\|", DOC.read_text(), re.M))
    documented = {name: int(frame_id, 16) for frame_id, name in rows.items()}
    assert documented == {m.name: m.frame_id for m in dbc.messages}
