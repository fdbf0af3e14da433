"""The simulator firmware behind mavcal protocol v2 (or v1): what a real board would run.

:class:`SimFirmware` answers protocol requests for one :class:`~mavcal.sim.SimMotor`, keeps
the host session, runs the watchdog, streams samples, and paces simulated time:

* lockstep (``speed=None``, the default): the simulated clock advances only while a
  STREAM or GET_STATE request runs, as fast as the CPU allows. Host commands then land on
  exactly the control cycles they land on in-process, so a collection over a transport
  records what ``sim://`` records for the same seed.
* paced (``speed=1.0`` real time, ``speed=N`` N times real time): the motor runs
  continuously against the wall clock, like hardware; commands land whenever they arrive.
  The transports then also model the line (:class:`~mavcal.sim.pacing.LineModel`): what the device sends
  leaves at the baud rate or CAN bitrate through a bounded TX queue, and samples that do
  not fit are dropped, as on hardware.

:func:`.transport.serve` runs it over any :class:`~.transport.FirmwareTransport` (serial, CAN) until stopped.
"""

from __future__ import annotations

import threading
import time
import zlib
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..device.values import Fault
from ..protocol.messages import (
    CAPABILITY_BITS,
    MIN_PROTOCOL_VERSION,
    PARAM_NAMES,
    PROTOCOL_VERSION,
    UNIT_CODES,
    Boot,
    Command,
    DeviceMessage,
    ErrorCode,
    ErrorReply,
    Heartbeat,
    HostMessage,
    Mode,
    Reply,
    Request,
    Sample,
    StreamEnd,
    StreamStatus,
)
from . import kernel as k
from .motor import MAX_TABLE_SIZE, SimMotor, samples_from_rows
from .pacing import Pacer
from .transport import Malformed

_KERNEL_MODES = {Mode.IDLE: k.MODE_IDLE, Mode.POSITION: k.MODE_POSITION, Mode.VELOCITY: k.MODE_VELOCITY,
                 Mode.EFFORT: k.MODE_EFFORT}
LOCKSTEP_CHUNK_SAMPLES = 64  # samples simulated and sent per step while streaming in lockstep
MAX_READ_COUNT = 64  # values per TABLE_READ (a serial payload's limit; CAN asks for at most 32)


@dataclass
class _Stream:
    tag: int
    decimation: int  # control cycles per sample
    count: int  # samples requested
    average: bool = False  # v2: each sample is the mean of its cycles (boxcar)
    sent: int = 0


def _request_key(request: Request) -> tuple:
    """What identifies a retry: tag, command and every argument (a table chunk re-sent with
    the same tag but other values is a new request, not a retry)."""
    args = tuple((name, value.tobytes() if isinstance(value, np.ndarray) else value)
                 for name, value in sorted(request.args.items()))
    return (request.tag, int(request.command), args)


class SimFirmware:
    """Device-side protocol v1 for one simulated motor. Not thread-safe: one serve loop calls it
    (other threads may call :meth:`request_reset`)."""

    def __init__(self, motor: SimMotor, speed: float | None = None, watchdog_s: float = 1.0,
                 clock=time.monotonic, protocol_version: int = PROTOCOL_VERSION):
        if speed is not None and speed <= 0:
            raise ValueError("speed must be > 0 (or None for lockstep)")
        if not MIN_PROTOCOL_VERSION <= protocol_version <= PROTOCOL_VERSION:
            raise ValueError(f"protocol_version must be {MIN_PROTOCOL_VERSION}..{PROTOCOL_VERSION}")
        self.motor = motor
        self.speed = speed
        self.protocol_version = protocol_version  # the newest revision this firmware speaks
        self.watchdog_s = watchdog_s
        self._clock = clock
        self._reset_requested = threading.Event()
        self.watchdog_trips = 0
        self._boot()

    def _boot(self) -> None:
        """Power-on state: no session, disarmed, idle, no table."""
        self.motor.disarm()
        self.motor.set_mode(k.MODE_IDLE)
        self.motor.set_compensation(False)
        self.motor.set_table(None)
        self.motor.clear_faults()
        self.session = False
        self.version = self.protocol_version  # negotiated in HELLO
        self.firmware_faults = 0  # faults the firmware raises itself (watchdog)
        self._mode = Mode.IDLE
        self._last: tuple[tuple, list[DeviceMessage]] | None = None  # (request key, replies)
        self._stream: _Stream | None = None
        self._table: np.ndarray | None = None  # committed values, float32
        self._staging: np.ndarray | None = None  # a table being uploaded
        self._staged_units = 0
        self._staged_next = 0
        self._heard = self._clock()
        self._pacer = Pacer(self.motor, self.speed or 1.0, self._clock())

    @property
    def faults(self) -> int:
        return self.motor.faults | self.firmware_faults

    def startup(self) -> list[DeviceMessage]:
        """What the firmware announces when it starts."""
        return [Boot(self.protocol_version)]

    def request_reset(self) -> None:
        """Simulate a firmware restart (from any thread); the serve loop performs it."""
        self._reset_requested.set()

    # --- the loop body ----------------------------------------------------------------
    def poll(self) -> list[DeviceMessage]:
        """Advance time as the pacing says and run the watchdog; return what to send."""
        if self._reset_requested.is_set():
            self._reset_requested.clear()
            self._boot()
            return [Boot(self.protocol_version)]
        now = self._clock()
        if self.session and self.motor.armed and now - self._heard > self.watchdog_s:
            self.motor.disarm()  # the host went silent: never leave the motor energized
            self.firmware_faults |= int(Fault.WATCHDOG)
            self.watchdog_trips += 1
        if self.speed is None:
            return self._run_stream(LOCKSTEP_CHUNK_SAMPLES * (self._stream.decimation if self._stream else 0))
        due = self._pacer.due(now, self._stream.decimation if self._stream is not None else 1)
        if self._stream is not None:
            return self._run_stream(due)
        if due > 0:
            self.motor.run_steps(due, due)
        return []

    def idle_timeout_s(self) -> float:
        """How long the serve loop may wait for a host message before calling :meth:`poll`."""
        if self.speed is None and self._stream is None:
            return 0.05
        return 0.0 if self.speed is None else 0.002

    def _run_stream(self, cycles: int) -> list[DeviceMessage]:
        stream = self._stream
        if stream is None:
            return []
        n = min(cycles // stream.decimation, stream.count - stream.sent)
        out: list[DeviceMessage] = []
        if n > 0:
            samples = samples_from_rows(self.motor.run_steps(n * stream.decimation, stream.decimation, stream.average))
            samples["faults"] |= self.firmware_faults
            for record in samples:
                out.append(Sample(stream.tag, stream.sent, record))
                stream.sent += 1
        if stream.sent == stream.count:
            out.append(StreamEnd(stream.tag, StreamStatus.COMPLETE, self.faults, stream.sent))
            self._stream = None
        return out

    # --- requests ---------------------------------------------------------------------
    def handle(self, message: HostMessage | Malformed) -> list[DeviceMessage]:
        self._heard = self._clock()
        if isinstance(message, Heartbeat):
            return []
        if isinstance(message, Malformed):
            return [ErrorReply(message.command, message.tag, ErrorCode.BAD_REQUEST, 0, message.reason)]
        key = _request_key(message)
        if self._last and self._last[0] == key:
            return list(self._last[1])  # a retry: answer again, do not act twice
        if not self.session and message.command is not Command.HELLO:
            return [ErrorReply(message.command, message.tag, ErrorCode.NO_SESSION, 0, "no session: send HELLO")]
        try:
            replies = self._execute(message)
        except _Refused as refused:
            replies = [ErrorReply(message.command, message.tag, refused.code, refused.detail, refused.text)]
        self._last = (key, [r for r in replies if not isinstance(r, (Sample, StreamEnd))])
        return replies

    def _execute(self, request: Request) -> list[DeviceMessage]:
        c, a, m = request.command, request.args, self.motor
        data: dict = {}
        if c is Command.MOVE and self.version < 2:
            raise _Refused(ErrorCode.UNKNOWN_COMMAND, f"{c.name} is protocol v2")
        if c is Command.HELLO:
            if a["protocol_version"] < MIN_PROTOCOL_VERSION:
                raise _Refused(ErrorCode.BAD_ARGUMENT, f"protocol v{a['protocol_version']} is not spoken here")
            self.version = min(a["protocol_version"], self.protocol_version)
            self.session = True
            data = {"protocol_version": self.version,
                    "capabilities": sum(CAPABILITY_BITS.values()),
                    "watchdog_ms": int(round(self.watchdog_s * 1000)),
                    "max_table_size": MAX_TABLE_SIZE}
        elif c is Command.GET_INFO:
            pr = m.profile
            data = {"cpr": pr.encoder.cpr, "effort_unit": UNIT_CODES[pr.controller.effort_unit],
                    "loop_rate_hz": pr.controller.loop_rate_hz, "effort_limit": pr.limits.current_a,
                    "vendor": "mavcal", "model": f"simulator/{pr.name}", "firmware": f"mavcal-sim {__version__}",
                    "serial_number": m.truth.serial_number}
        elif c is Command.ARM:
            if self.faults:
                raise _Refused(ErrorCode.FAULTED, "cannot arm: clear the device fault first", self.faults)
            m.arm(_KERNEL_MODES[self._mode])
        elif c is Command.DISARM:
            m.disarm()
        elif c is Command.SET_MODE:
            try:
                mode = Mode(a["mode"])
            except ValueError:
                raise _Refused(ErrorCode.BAD_ARGUMENT, f"unknown mode {a['mode']}") from None
            m.set_mode(_KERNEL_MODES[mode])
            self._mode = mode
        elif c is Command.SET_GAINS:
            m.set_gains(a["pos_gain_per_s"], a["vel_gain"], a["vel_integrator_gain"])
        elif c is Command.GET_GAINS:
            data = dict(zip(("pos_gain_per_s", "vel_gain", "vel_integrator_gain"), m.gains))
        elif c is Command.SET_POSITION:
            m.set_position(a["angle_rad"], a["velocity_rad_s"], a["effort"])
        elif c is Command.SET_VELOCITY:
            m.set_velocity(a["velocity_rad_s"])
        elif c is Command.SET_EFFORT:
            m.set_effort(a["effort"])
        elif c is Command.GET_STATE:
            rows = m.run_steps(1) if self.speed is None else m.last_sample()[None, :]
            record = samples_from_rows(rows)[-1]
            record["faults"] |= self.firmware_faults
            data = {"sample": record}
        elif c is Command.MOVE:
            speed, accel = a["speed_rad_s"], a["accel_rad_s2"]
            if not (np.isfinite(a["target_rad"]) and np.isfinite(speed) and speed > 0 and np.isfinite(accel) and accel >= 0):
                raise _Refused(ErrorCode.BAD_ARGUMENT, "MOVE needs a finite target, speed > 0 and acceleration >= 0")
            if not m.armed or m.mode != k.MODE_POSITION:
                raise _Refused(ErrorCode.BAD_STATE, "MOVE needs the motor armed in position mode")
            m.move(a["target_rad"], speed, accel)
        elif c is Command.STREAM:
            if a["decimation"] < 1 or a["count"] < 1:
                raise _Refused(ErrorCode.BAD_ARGUMENT, "decimation and count must be >= 1")
            average = bool(a.get("average", 0)) and self.version >= 2
            replies: list[DeviceMessage] = []
            if self._stream is not None:  # a new STREAM ends the running one
                old = self._stream
                replies.append(StreamEnd(old.tag, StreamStatus.STOPPED, self.faults, old.sent))
            self._stream = _Stream(request.tag, a["decimation"], a["count"], average)
            data = {"cycles": a["decimation"], "average": int(average)} if self.version >= 2 else {}
            return replies + [Reply(c, request.tag, data)]
        elif c is Command.STREAM_STOP:
            if self._stream is not None:
                stream, self._stream = self._stream, None
                return [StreamEnd(stream.tag, StreamStatus.STOPPED, self.faults, stream.sent), Reply(c, request.tag)]
        elif c is Command.TABLE_BEGIN:
            if not 2 <= a["size"] <= MAX_TABLE_SIZE:
                raise _Refused(ErrorCode.BAD_ARGUMENT, f"table size must be 2..{MAX_TABLE_SIZE}")
            if a["units"] != UNIT_CODES[m.profile.controller.effort_unit]:
                raise _Refused(ErrorCode.BAD_ARGUMENT, f"table units must be {m.profile.controller.effort_unit}")
            self._staging = np.zeros(a["size"], "<f4")
            self._staged_units, self._staged_next = a["units"], 0
        elif c is Command.TABLE_CHUNK:
            values = np.asarray(a["values"], "<f4")
            if self._staging is None or a["offset"] != self._staged_next \
                    or a["offset"] + len(values) > len(self._staging) or not len(values):
                raise _Refused(ErrorCode.BAD_STATE, "table chunk out of order")
            if zlib.crc32(values.tobytes()) != a["crc32"]:
                raise _Refused(ErrorCode.BAD_CRC, f"chunk at {a['offset']}: CRC mismatch")
            self._staging[a["offset"] : a["offset"] + len(values)] = values
            self._staged_next += len(values)
        elif c is Command.TABLE_COMMIT:
            if self._staging is None or self._staged_next != len(self._staging):
                raise _Refused(ErrorCode.BAD_STATE, "table incomplete")
            if zlib.crc32(self._staging.tobytes()) != a["crc32"]:
                self._staging = None
                raise _Refused(ErrorCode.BAD_CRC, "whole-table CRC mismatch; upload again")
            self._table, self._staging = self._staging, None
            m.set_table(self._table.astype(np.float64))
        elif c is Command.TABLE_READ:
            if self._table is None or a["offset"] + a["count"] > len(self._table) or not a["count"]:
                raise _Refused(ErrorCode.BAD_ARGUMENT, "no table there")
            if a["count"] > MAX_READ_COUNT:
                raise _Refused(ErrorCode.BAD_ARGUMENT, f"at most {MAX_READ_COUNT} values per TABLE_READ")
            values = self._table[a["offset"] : a["offset"] + a["count"]]
            data = {"crc32": zlib.crc32(values.tobytes()), "values": values.astype(np.float64)}
        elif c is Command.SET_COMPENSATION:
            if a["enabled"] and self._table is None:
                raise _Refused(ErrorCode.BAD_STATE, "no compensation table: upload one first")
            m.set_compensation(bool(a["enabled"]))
        elif c is Command.GET_COMPENSATION:
            table = self._table
            data = {"size": 0 if table is None else len(table), "enabled": int(m.compensation_enabled),
                    "crc32": 0 if table is None else zlib.crc32(table.tobytes())}
        elif c is Command.CLEAR_FAULTS:
            m.clear_faults()
            self.firmware_faults = 0
        elif c in (Command.SET_PARAM, Command.GET_PARAM):
            data = self._driver_parameter(c, a)
        else:  # pragma: no cover - every Command is handled above
            raise _Refused(ErrorCode.UNKNOWN_COMMAND, c.name)
        return [Reply(c, request.tag, data)]


    def _driver_parameter(self, c: Command, a: dict) -> dict:
        """SET_PARAM / GET_PARAM: the simulated driver's PWM frequency [Hz] and dead time [s]."""
        m, parameter = self.motor, PARAM_NAMES.get(a["param"])
        if parameter is None:
            raise _Refused(ErrorCode.UNSUPPORTED, f"no driver parameter {a['param']}")
        if c is Command.SET_PARAM:
            if m.armed:
                raise _Refused(ErrorCode.BAD_STATE, "disarm before changing a driver parameter")
            try:
                m.set_driver(**{parameter.value: a["value"]})
            except ValueError as exc:
                raise _Refused(ErrorCode.BAD_ARGUMENT, str(exc)) from None
        return {"param": a["param"], "value": float(getattr(m, parameter.value))}


class _Refused(Exception):
    def __init__(self, code: ErrorCode, text: str, detail: int = 0):
        super().__init__(text)
        self.code, self.text, self.detail = code, text, detail
