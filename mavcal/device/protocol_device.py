"""The host side of mavcal protocol v2 (and v1 devices), shared by the serial and CAN backends.

:class:`ProtocolDevice` implements the whole :class:`~mavcal.device.base.Device` interface
in terms of a :class:`~mavcal.device.link.Link` (send a host message, receive a device message with a timeout);
``SerialLink`` and ``CanLink`` differ only in how messages become bytes or frames. Here
live the behaviours every transport needs: tags and retries with backoff, the heartbeat
that keeps the device's watchdog fed, stream reassembly with loss detection (:mod:`.protocol_stream`),
table upload in CRC-checked chunks (:mod:`.protocol_table`), and recovery from a device reset. HELLO negotiates the revision: a
v2 device runs moves on its own clock (MOVE) and averages decimated samples (boxcar); with a
v1 device the host steps moves itself and samples are every k-th cycle.
"""

from __future__ import annotations

import abc
import itertools
import threading
import time
from collections import Counter

import numpy as np

from ..errors import InputError
from ..protocol.messages import (
    CAPABILITY_BITS,
    MIN_PROTOCOL_VERSION,
    PARAM_CODES,
    PROTOCOL_VERSION,
    UNIT_NAMES,
    Boot,
    Command,
    ErrorCode,
    ErrorReply,
    Heartbeat,
    HostMessage,
    Mode,
    Reply,
    Request,
    Sample,
    StreamEnd,
)
from .base import Device
from .errors import DeviceDisconnected, DeviceFault, DeviceProtocolError, DeviceTimeout, DeviceUnsupported
from .link import DeviceReset, Link, TableCrcError
from .protocol_stream import StreamTransfer
from .protocol_table import TableTransfer
from .values import SAMPLE_DTYPE, ControlMode, DeviceInfo, DriverParameter, Fault, Gains, ramp_duration_s

_MODE_CODES = {
    ControlMode.IDLE: Mode.IDLE,
    ControlMode.POSITION: Mode.POSITION,
    ControlMode.VELOCITY: Mode.VELOCITY,
    ControlMode.EFFORT: Mode.EFFORT,
}


class ProtocolDevice(TableTransfer, StreamTransfer, Device):
    """A Device spoken to over mavcal protocol v1 or v2. Subclasses build the link in ``_connect``."""

    def __init__(self, description: str, timeout_s: float = 0.5, retries: int = 3):
        self.description = description  # for messages: the URL
        self.timeout_s = timeout_s  # first reply timeout; doubles on each retry
        self.retries = retries  # resends after the first attempt before DeviceTimeout
        self.ignored: Counter[str] = Counter()  # stale replies, stray samples... by kind
        self._link: Link | None = None
        self._closed_noise: dict[str, int] = {}
        self._tag = 0
        self._info: DeviceInfo | None = None
        self._watchdog_s = 1.0
        self._max_table_size = 0
        self.protocol_version = 0  # negotiated in HELLO
        self._send_lock = threading.Lock()

    @abc.abstractmethod
    def _connect(self) -> Link:
        """Open the transport (raise DeviceDisconnected or InputError if it cannot be)."""

    # --- link lifecycle ---------------------------------------------------------------
    def open(self) -> None:
        if self._link is not None:
            return
        self._link = self._connect()
        try:
            self._handshake()
        except BaseException:
            self.close()
            raise
        counter = itertools.count(1)  # the heartbeat's 8-bit counter
        self._start_keepalive(min(0.1, self._watchdog_s / 4), lambda: self._send(Heartbeat(next(counter) & 0xFF)))

    def close(self) -> None:
        self._stop_keepalive()
        if self._link is not None:
            link, self._link = self._link, None
            link.close()
            self._closed_noise = link.noise()

    def _handshake(self) -> None:
        """HELLO with the newest revision; the device answers the revision it will speak (at
        most that). A strict v1 device refuses a version it does not know: ask again for v1."""
        try:
            hello = self._request(Command.HELLO, protocol_version=PROTOCOL_VERSION, handshake=True)
        except (InputError, DeviceProtocolError):
            hello = self._request(Command.HELLO, protocol_version=MIN_PROTOCOL_VERSION, handshake=True)
        version = hello.data["protocol_version"]
        if not MIN_PROTOCOL_VERSION <= version <= PROTOCOL_VERSION:
            raise DeviceProtocolError(f"{self.description}: device speaks protocol v{version}, "
                                      f"mavcal speaks v{MIN_PROTOCOL_VERSION}..v{PROTOCOL_VERSION}")
        self.protocol_version = version
        self._watchdog_s = hello.data["watchdog_ms"] / 1000.0
        self._max_table_size = hello.data["max_table_size"]
        bits = hello.data["capabilities"]
        info = self._request(Command.GET_INFO, handshake=True).data
        unit = UNIT_NAMES.get(info["effort_unit"])
        if unit is None:
            raise DeviceProtocolError(f"{self.description}: unknown effort unit code {info['effort_unit']}")
        self._info = DeviceInfo(
            vendor=info["vendor"], model=info["model"], firmware=info["firmware"],
            serial_number=info["serial_number"], cpr=int(info["cpr"]), effort_unit=unit,
            loop_rate_hz=float(info["loop_rate_hz"]),
            capabilities=frozenset(c for c, bit in CAPABILITY_BITS.items() if bits & bit),
            effort_limit=float(info["effort_limit"]),
            max_table_size=self._max_table_size or None,
        )

    def _live(self) -> Link:
        if self._link is None:
            raise DeviceDisconnected(f"{self.description}: not connected (open the device first)")
        return self._link

    def _send(self, message: HostMessage) -> None:
        link = self._live()
        with self._send_lock:
            link.send(message)

    def _next_tag(self) -> int:
        self._tag = (self._tag + 1) & 0xFF
        return self._tag

    # --- request / reply --------------------------------------------------------------
    def _request(self, command: Command, handshake: bool = False, **args) -> Reply:
        """Send ``command`` and return its reply: resend (same tag) with doubling timeouts,
        then DeviceTimeout. Error replies become the matching mavcal exception."""
        request = Request(command, self._next_tag(), args)
        timeout = self.timeout_s
        for attempt in range(self.retries + 1):
            self._send(request)
            deadline = time.monotonic() + timeout
            while (left := deadline - time.monotonic()) > 0:
                message = self._live().receive(left)
                if message is None:
                    break
                if isinstance(message, Boot):
                    self._device_reset(handshake)
                    continue
                if getattr(message, "tag", None) != request.tag or isinstance(message, (Sample, StreamEnd)) \
                        or message.command != command:
                    self.ignored[type(message).__name__] += 1  # stale or stray: not ours
                    continue
                if isinstance(message, ErrorReply):
                    self._raise_error(command, message, handshake)
                return message
            timeout *= 2
        raise DeviceTimeout(f"{self.description}: no reply to {command.name} after {self.retries + 1} attempts "
                            f"({self._total_wait():.2f} s)")

    def _total_wait(self) -> float:
        return self.timeout_s * (2 ** (self.retries + 1) - 1)

    def _raise_error(self, command: Command, error: ErrorReply, handshake: bool) -> None:
        known = error.code in ErrorCode._value2member_map_
        text = error.message or (ErrorCode(error.code).name.lower().replace("_", " ") if known else f"error {error.code}")
        where = f"{self.description}: {command.name}"
        if error.code == ErrorCode.NO_SESSION and not handshake:
            self._device_reset(handshake)
        if error.code == ErrorCode.FAULTED:
            raise DeviceFault(Fault(error.detail), f"{where}: device faulted ({Fault(error.detail).describe()})")
        if error.code == ErrorCode.UNSUPPORTED or (error.code == ErrorCode.UNKNOWN_COMMAND
                                                   and command in (Command.SET_PARAM, Command.GET_PARAM)):
            raise DeviceUnsupported(f"{where}: not supported by the device")  # the parameter commands are optional
        if error.code == ErrorCode.BAD_ARGUMENT:
            raise InputError(f"{where}: device rejected the arguments ({text})")
        if error.code == ErrorCode.BAD_STATE and command is Command.SET_COMPENSATION:
            raise InputError("no compensation table on the device: upload one first")
        if error.code == ErrorCode.BAD_STATE and command is Command.SET_PARAM:
            raise InputError(f"{where}: disarm before changing a driver parameter")
        if error.code == ErrorCode.BAD_CRC:
            raise TableCrcError(f"{where}: the device found a bad CRC ({text})")
        raise DeviceProtocolError(f"{where}: device answered {text}")

    def _device_reset(self, handshake: bool) -> None:
        """The device restarted: shake hands again so it is usable, then abort the operation."""
        if handshake:
            return  # a Boot during the handshake itself is the device starting: carry on
        self._handshake()
        raise DeviceReset(f"{self.description}: the device restarted mid-run (state lost, motor disarmed); "
                          "the link is re-established, start the operation again")

    def link_noise(self) -> dict[str, int]:
        """What was dropped: corrupt frames on the link and ignored (stale, stray) messages."""
        noise = dict(self._link.noise() if self._link is not None else self._closed_noise)
        noise.update({f"ignored {kind}": n for kind, n in self.ignored.items()})
        return noise

    # --- Device interface -------------------------------------------------------------
    def info(self) -> DeviceInfo:
        self._live()
        return self._info

    def arm(self) -> None:
        self._request(Command.ARM)

    def disarm(self) -> None:
        """Send DISARM. If the link is gone, stop feeding the watchdog instead, so the device
        disarms itself within its watchdog period; never raises for a dead link."""
        if self._link is None:
            return
        try:
            self._request(Command.DISARM)
        except DeviceReset:
            pass  # a restarted device is disarmed
        except (DeviceTimeout, DeviceDisconnected, DeviceProtocolError):
            self._stop_keepalive()

    def set_mode(self, mode: ControlMode) -> None:
        self._request(Command.SET_MODE, mode=int(_MODE_CODES[mode]))

    def set_gains(self, gains: Gains) -> None:
        self._request(Command.SET_GAINS, pos_gain_per_s=gains.pos_gain_per_s, vel_gain=gains.vel_gain,
                      vel_integrator_gain=gains.vel_integrator_gain)

    def gains(self) -> Gains:
        data = self._request(Command.GET_GAINS).data
        return Gains(data["pos_gain_per_s"], data["vel_gain"], data["vel_integrator_gain"])

    def command_position(self, angle_rad: float, velocity_rad_s: float = 0.0, effort_ff: float = 0.0) -> None:
        self._request(Command.SET_POSITION, angle_rad=float(angle_rad), velocity_rad_s=float(velocity_rad_s),
                      effort=float(effort_ff))

    def command_velocity(self, velocity_rad_s: float) -> None:
        self._request(Command.SET_VELOCITY, velocity_rad_s=float(velocity_rad_s))

    def command_effort(self, effort: float) -> None:
        self._request(Command.SET_EFFORT, effort=float(effort))

    def read_state(self) -> np.void:
        sample = self._request(Command.GET_STATE).data["sample"]
        if sample["faults"]:
            raise DeviceFault(Fault(int(sample["faults"])), samples=np.array([sample], SAMPLE_DTYPE))
        return sample

    @property
    def runs_moves(self) -> bool:
        return self.protocol_version >= 2

    def start_move(self, start_rad: float, target_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0) -> float:
        """v2: MOVE, run on the device's clock from its setpoint, ending exactly on target;
        v1: host-side stepping (:meth:`Device.start_move`)."""
        if self.protocol_version < 2:
            return super().start_move(start_rad, target_rad, speed_rad_s, accel_rad_s2)
        self._request(Command.MOVE, target_rad=float(target_rad), speed_rad_s=float(speed_rad_s),
                      accel_rad_s2=float(accel_rad_s2))
        return ramp_duration_s(target_rad - start_rad, speed_rad_s, accel_rad_s2)

    def end_move(self, target_rad: float) -> None:
        if self.protocol_version < 2:
            super().end_move(target_rad)  # v2: the device ends on target by itself

    def clear_faults(self) -> None:
        self._request(Command.CLEAR_FAULTS)

    # --- driver parameters ------------------------------------------------------------
    def driver_parameter(self, parameter: DriverParameter) -> float:
        return float(self._request(Command.GET_PARAM, param=PARAM_CODES[parameter]).data["value"])

    def set_driver_parameter(self, parameter: DriverParameter, value: float) -> float:
        return float(self._request(Command.SET_PARAM, param=PARAM_CODES[parameter], value=float(value)).data["value"])
