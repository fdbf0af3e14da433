"""The mavcal protocol v2 vocabulary (v1 is its subset), independent of transport (serial or CAN).

A host sends :class:`Request` messages (a :class:`Command` with a tag and arguments); the
device answers each with one :class:`Reply` or :class:`ErrorReply` carrying the same tag,
and while streaming sends :class:`Sample` messages and a final :class:`StreamEnd`. The
serial and CAN codecs (``serial_codec``, ``can_codec``) turn these into bytes or frames;
``docs/protocol.md`` is the normative description.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from ..device.values import SAMPLE_DTYPE, Capability, DriverParameter

PROTOCOL_VERSION = 2  # the newest revision mavcal speaks; HELLO negotiates down to what the device speaks
MIN_PROTOCOL_VERSION = 1


class Command(enum.IntEnum):
    """Request codes; the same numbers on serial (frame kind) and CAN (``Command`` signal)."""

    HELLO = 1
    GET_INFO = 2
    ARM = 3
    DISARM = 4
    SET_MODE = 5
    SET_GAINS = 6
    GET_GAINS = 7
    SET_POSITION = 8
    SET_VELOCITY = 9
    SET_EFFORT = 10
    GET_STATE = 11
    STREAM = 12
    STREAM_STOP = 13
    TABLE_BEGIN = 14
    TABLE_CHUNK = 15
    TABLE_COMMIT = 16
    TABLE_READ = 17
    SET_COMPENSATION = 18
    GET_COMPENSATION = 19
    CLEAR_FAULTS = 20
    MOVE = 24  # v2: ramp the position setpoint to a target on the device's clock
    # Driver parameters (numbered apart from the core set so other additions do not collide).
    SET_PARAM = 40
    GET_PARAM = 41


class ErrorCode(enum.IntEnum):
    UNKNOWN_COMMAND = 1
    BAD_REQUEST = 2  # malformed arguments or length
    NO_SESSION = 3  # no HELLO since the device started: it was reset
    FAULTED = 4  # cannot do it while faulted; detail = fault mask
    BAD_STATE = 5  # not now (e.g. a table chunk out of order, no table to enable)
    BAD_CRC = 6  # a table chunk or the whole table failed its CRC-32
    BAD_ARGUMENT = 7  # well-formed but out of range (mode, table size, units)
    UNSUPPORTED = 8  # the device lacks the capability


class StreamStatus(enum.IntEnum):
    COMPLETE = 0  # every requested sample was sent
    STOPPED = 1  # the host sent STREAM_STOP
    FAULT = 2  # the device ended the stream early because it faulted


class Mode(enum.IntEnum):
    """Control mode codes (``SET_MODE``)."""

    IDLE = 0
    POSITION = 1
    VELOCITY = 2
    EFFORT = 3


# Capability bits in the HELLO reply.
CAPABILITY_BITS = {
    Capability.POSITION: 1,
    Capability.VELOCITY: 2,
    Capability.EFFORT: 4,
    Capability.GAINS: 8,
    Capability.STREAM: 16,
    Capability.COMPENSATION: 32,
}

# Driver parameter codes (SET_PARAM / GET_PARAM ``param``); values are f64 in the unit the name says.
PARAM_CODES = {DriverParameter.PWM_FREQUENCY_HZ: 1, DriverParameter.DEADTIME_S: 2}
PARAM_NAMES = {code: parameter for parameter, code in PARAM_CODES.items()}

# Effort / table unit codes.
UNIT_CODES = {"A": 0, "Nm": 1, "duty": 2}
UNIT_NAMES = {code: name for name, code in UNIT_CODES.items()}

# Info strings, in the order GET_INFO carries them (CAN ``Field`` numbers).
INFO_TEXT_FIELDS = ("vendor", "model", "firmware", "serial_number")

# A sample on the wire: a sequence number then SAMPLE_DTYPE's fields, all little-endian
# (IEEE-754 binary64 for the reals, so the host sees exactly what the firmware computed).
WIRE_SAMPLE_DTYPE = np.dtype([("seq", "<u4")] + [(name, SAMPLE_DTYPE[name].newbyteorder("<")) for name in SAMPLE_DTYPE.names])

# Arguments each request carries, by name; the codecs lay them out (units in the names).
REQUEST_ARGS: dict[Command, tuple[str, ...]] = {
    Command.HELLO: ("protocol_version",),
    Command.GET_INFO: (),
    Command.ARM: (),
    Command.DISARM: (),
    Command.SET_MODE: ("mode",),
    Command.SET_GAINS: ("pos_gain_per_s", "vel_gain", "vel_integrator_gain"),
    Command.GET_GAINS: (),
    Command.SET_POSITION: ("angle_rad", "velocity_rad_s", "effort"),
    Command.SET_VELOCITY: ("velocity_rad_s",),
    Command.SET_EFFORT: ("effort",),
    Command.GET_STATE: (),
    Command.STREAM: ("decimation", "count", "average"),  # average: v2 only (absent = 0)
    Command.STREAM_STOP: (),
    Command.TABLE_BEGIN: ("size", "units"),
    Command.TABLE_CHUNK: ("offset", "crc32", "values"),
    Command.TABLE_COMMIT: ("crc32",),
    Command.TABLE_READ: ("offset", "count"),
    Command.SET_COMPENSATION: ("enabled",),
    Command.GET_COMPENSATION: (),
    Command.CLEAR_FAULTS: (),
    Command.MOVE: ("target_rad", "speed_rad_s", "accel_rad_s2"),
    Command.SET_PARAM: ("param", "value"),
    Command.GET_PARAM: ("param",),
}

# Data each successful reply carries, by name.
REPLY_DATA: dict[Command, tuple[str, ...]] = {
    Command.HELLO: ("protocol_version", "capabilities", "watchdog_ms", "max_table_size"),
    Command.GET_INFO: ("cpr", "effort_unit", "loop_rate_hz", "effort_limit", *INFO_TEXT_FIELDS),
    Command.GET_GAINS: ("pos_gain_per_s", "vel_gain", "vel_integrator_gain"),
    Command.GET_STATE: ("sample",),
    Command.STREAM: ("cycles", "average"),  # v2 only: what each sample is (v1 replies carry nothing)
    Command.TABLE_READ: ("crc32", "values"),
    Command.GET_COMPENSATION: ("size", "enabled", "crc32"),
    Command.SET_PARAM: ("param", "value"),  # the value the driver applied (it may round)
    Command.GET_PARAM: ("param", "value"),
}


@dataclass
class Request:
    command: Command
    tag: int  # 0..255, chosen by the host; a repeated tag is a retry
    args: dict = field(default_factory=dict)


@dataclass
class Heartbeat:
    counter: int  # 0..255, host-incremented; carries no reply


@dataclass
class Reply:
    command: Command
    tag: int
    data: dict = field(default_factory=dict)


@dataclass
class ErrorReply:
    command: int
    tag: int
    code: int
    detail: int = 0  # the fault mask for FAULTED, else 0
    message: str = ""  # human-readable (serial only)


@dataclass
class Sample:
    tag: int  # the STREAM (or GET_STATE) request's tag
    seq: int  # 0, 1, 2... within one stream
    record: np.void  # one SAMPLE_DTYPE record


@dataclass
class StreamEnd:
    tag: int
    status: StreamStatus
    faults: int
    count: int  # samples the device sent


@dataclass
class Boot:
    """Sent by the device when it (re)starts: any session the host had is gone."""

    protocol_version: int


HostMessage = Request | Heartbeat
DeviceMessage = Reply | ErrorReply | Sample | StreamEnd | Boot
