"""Serial protocol v1 on the byte level: COBS framing, CRC, resynchronisation, codec."""

from __future__ import annotations

import numpy as np
import pytest

from mavcal.device import SAMPLE_DTYPE
from mavcal.protocol.framing import (
    FrameReader,
    cobs_decode,
    cobs_encode,
    crc16,
    encode_frame,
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
from mavcal.protocol.serial_codec import (
    DecodeError,
    decode_device,
    decode_host,
    encode_device,
    encode_host,
)


@pytest.mark.parametrize("size", [0, 1, 253, 254, 255, 508, 700])
def test_cobs_round_trips_without_zero_bytes(size):
    rng = np.random.default_rng(size)
    for zeros in (0.0, 0.3, 1.0):
        data = bytes(np.where(rng.random(size) < zeros, 0, rng.integers(1, 256, size)).astype(np.uint8))
        encoded = cobs_encode(data)
        assert 0 not in encoded
        assert cobs_decode(encoded) == data


def test_crc16_is_ccitt_false():
    assert crc16(b"123456789") == 0x29B1  # the catalogued check value of CRC-16/CCITT-FALSE


def test_reader_resynchronises_after_garbage_and_partial_frames():
    reader = FrameReader()
    frames = [encode_frame(b"one"), encode_frame(b"\x00two\x00"), encode_frame(b"three")]
    stream = b"\x13\x37garbage\x00" + frames[0] + frames[1][:4]  # a frame cut short...
    assert reader.feed(stream) == [b"one"]
    assert reader.feed(frames[1][4:] + frames[2]) == [b"\x00two\x00", b"three"]  # ...completes later
    assert reader.stats.frames == 3 and reader.stats.malformed + reader.stats.bad_crc == 1


def test_reader_drops_a_frame_with_a_bad_checksum():
    reader = FrameReader()
    bad = bytearray(encode_frame(b"payload"))
    bad[2] ^= 0x01
    assert reader.feed(bytes(bad) + encode_frame(b"next")) == [b"next"]
    assert reader.stats.bad_crc == 1


def test_reader_survives_a_long_run_of_noise_without_delimiter():
    reader = FrameReader()
    assert reader.feed(b"\xff" * 5000) == []
    assert reader.feed(b"\x00" + encode_frame(b"ok")) == [b"ok"]


def _example_args(command):
    values = {"protocol_version": 1, "mode": 2, "pos_gain_per_s": 60.0, "vel_gain": 0.02, "vel_integrator_gain": 1.0,
              "angle_rad": 1.2345678901234567, "velocity_rad_s": -2.0, "effort": 0.125, "decimation": 8, "count": 1000,
              "size": 1024, "units": 0, "offset": 64, "crc32": 0xDEADBEEF, "enabled": 1,
              "values": np.array([0.5, -0.25, 1.0]), "average": 1, "target_rad": 4.5, "speed_rad_s": 0.25,
              "accel_rad_s2": 12.5, "param": 1, "value": 48000.0}
    args = {name: values[name] for name in REQUEST_ARGS[command]}
    if command is Command.TABLE_READ:
        args["count"] = 32
    return args


@pytest.mark.parametrize("command", list(Command))
def test_every_request_round_trips(command):
    request = Request(command, 17, _example_args(command))
    decoded = decode_host(encode_host(request))
    assert decoded.command is command and decoded.tag == 17
    for name, value in request.args.items():
        assert np.array_equal(decoded.args[name], value), name


def test_a_v1_stream_request_has_v1_bytes_and_decodes_without_averaging():
    v1 = Request(Command.STREAM, 3, {"decimation": 8, "count": 1000})
    assert len(encode_host(v1)) == 2 + 6  # kind, tag, decimation u16, count u32: what a v1 device expects
    assert decode_host(encode_host(v1)).args == {"decimation": 8, "count": 1000}
    v2 = decode_host(encode_host(Request(Command.STREAM, 3, {"decimation": 8, "count": 1000, "average": 1})))
    assert v2.args["average"] == 1


def test_device_messages_round_trip():
    record = np.zeros((), SAMPLE_DTYPE)
    record["time_s"], record["angle_rad"], record["faults"] = 0.125, 3.0000000000000004, 5
    messages = [
        Sample(9, 123456, record),
        StreamEnd(9, StreamStatus.FAULT, 1, 99),
        ErrorReply(int(Command.ARM), 3, 4, 1, "cannot arm"),
        Boot(1),
        Reply(Command.HELLO, 1, {"protocol_version": 1, "capabilities": 63, "watchdog_ms": 1000, "max_table_size": 4096}),
        Reply(Command.STREAM, 2, {"cycles": 9, "average": 1}),
        Reply(Command.STREAM, 2),  # a v1 device answers STREAM with no data
        Reply(Command.GET_INFO, 2, {"cpr": 16384, "effort_unit": 0, "loop_rate_hz": 8000.0, "effort_limit": 1.5,
                                    "vendor": "mavcal", "model": "simulator/gbm2804", "firmware": "é 1",
                                    "serial_number": ""}),
        Reply(Command.GET_STATE, 4, {"sample": record}),
        Reply(Command.TABLE_READ, 5, {"crc32": 7, "values": np.array([1.0, 2.0])}),
        Reply(Command.ARM, 6),
        Reply(Command.SET_PARAM, 7, {"param": 2, "value": 1.5e-7}),
    ]
    for message in messages:
        decoded = decode_device(encode_device(message))
        assert type(decoded) is type(message)
        if isinstance(message, Sample):
            assert decoded.seq == 123456 and decoded.record.tobytes() == record.tobytes()  # bit-exact
        elif isinstance(message, Reply) and message.command is Command.GET_STATE:
            assert decoded.data["sample"].tobytes() == record.tobytes()
        elif isinstance(message, Reply):
            assert {k: list(v) if isinstance(v, np.ndarray) else v for k, v in decoded.data.items()} == \
                {k: list(v) if isinstance(v, np.ndarray) else v for k, v in message.data.items()}
        else:
            assert decoded == message


def test_heartbeat_and_malformed_payloads():
    assert decode_host(encode_host(Heartbeat(300))) == Heartbeat(300 & 0xFF)
    for payload in (b"", b"\x05", bytes([Command.SET_MODE, 1]) + b"\x01\x02", bytes([0x77, 1]), bytes([Command.ARM, 1, 0])):
        with pytest.raises(DecodeError):
            decode_host(payload)
    with pytest.raises(DecodeError):
        decode_device(bytes([0xA2, 1]) + b"short")
