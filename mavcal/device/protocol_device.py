"""The host side of mavcal protocol v1, shared by the serial and CAN backends.

:class:`ProtocolDevice` implements the whole :class:`~mavcal.device.base.Device` interface
in terms of a :class:`~mavcal.device.link.Link` (send a host message, receive a device message with a timeout);
``SerialLink`` and ``CanLink`` differ only in how messages become bytes or frames. Here
live the behaviours every transport needs: tags and retries with backoff, the heartbeat
that keeps the device's watchdog fed, stream reassembly with loss detection, table upload
in CRC-checked chunks, and recovery from a device reset.
"""

from __future__ import annotations

import abc
import threading
import time
import zlib
from collections import Counter

import numpy as np

from ..errors import InputError
from ..protocol.messages import (
    CAPABILITY_BITS,
    PARAM_CODES,
    PROTOCOL_VERSION,
    UNIT_CODES,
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
    StreamStatus,
)
from .base import (
    SAMPLE_DTYPE,
    Capability,
    CompensationTable,
    ControlMode,
    Device,
    DeviceDisconnected,
    DeviceError,
    DeviceFault,
    DeviceInfo,
    DeviceProtocolError,
    DeviceTimeout,
    DeviceUnsupported,
    DriverParameter,
    Fault,
    Gains,
)
from .link import DeviceReset, Link, TableCrcError

_MODE_CODES = {
    ControlMode.IDLE: Mode.IDLE,
    ControlMode.POSITION: Mode.POSITION,
    ControlMode.VELOCITY: Mode.VELOCITY,
    ControlMode.EFFORT: Mode.EFFORT,
}


class ProtocolDevice(Device):
    """A Device spoken to over mavcal protocol v1. Subclasses build the link in ``_connect``."""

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
        self._send_lock = threading.Lock()
        self._heartbeat_stop = threading.Event()
        self._heartbeat: threading.Thread | None = None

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
        self._heartbeat_stop.clear()
        self._heartbeat = threading.Thread(target=self._feed_watchdog, name=f"heartbeat {self.description}", daemon=True)
        self._heartbeat.start()

    def close(self) -> None:
        self._stop_heartbeat()
        if self._link is not None:
            link, self._link = self._link, None
            link.close()
            self._closed_noise = link.noise()

    def _stop_heartbeat(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat is not None and self._heartbeat is not threading.current_thread():
            self._heartbeat.join(timeout=2.0)
        self._heartbeat = None

    def _feed_watchdog(self) -> None:
        """Send a heartbeat several times per watchdog period until told to stop."""
        period = min(0.1, self._watchdog_s / 4)
        counter = 0
        while not self._heartbeat_stop.wait(period):
            counter = (counter + 1) & 0xFF
            try:
                self._send(Heartbeat(counter))
            except DeviceError:
                return  # the main thread sees the broken link on its next request

    def _handshake(self) -> None:
        hello = self._request(Command.HELLO, protocol_version=PROTOCOL_VERSION, handshake=True)
        if hello.data["protocol_version"] != PROTOCOL_VERSION:
            raise DeviceProtocolError(f"{self.description}: device speaks protocol v{hello.data['protocol_version']}, "
                                      f"mavcal speaks v{PROTOCOL_VERSION}")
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
            self._stop_heartbeat()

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

    def stream(self, duration_s: float, rate_hz: float | None = None) -> np.ndarray:
        """Ask for ``count`` samples every ``decimation`` control cycles (the same cycle
        arithmetic as the in-process simulator) and collect them until the end frame."""
        loop = self.info().loop_rate_hz
        decimation = max(1, int(round(loop / rate_hz))) if rate_hz else 1
        count = max(1, int(round(duration_s * loop / decimation)))
        parts: list[np.ndarray] = []
        while count > 0:  # back-to-back requests are contiguous control cycles on the device
            n = min(count, self._live().max_stream_count)
            try:
                parts.append(self._stream(decimation, n, period_s=decimation / loop))
            except DeviceFault as fault:
                raise DeviceFault(fault.faults, samples=np.concatenate(parts + [fault.samples])) from None
            count -= n
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def _stream(self, decimation: int, count: int, period_s: float) -> np.ndarray:
        request = Request(Command.STREAM, self._next_tag(), {"decimation": decimation, "count": count})
        records: list[np.void] = []
        lost = 0
        end: StreamEnd | None = None
        heard = False  # any frame of this stream: the request arrived, stop resending it
        timeout = self.timeout_s
        silence = self.timeout_s + period_s  # a live stream sends at least one frame per period
        attempts = 0
        try:
            self._send(request)
            while end is None:
                message = self._live().receive(timeout if not heard else silence)
                if message is None:
                    attempts += 1
                    if heard or attempts > self.retries:
                        raise DeviceTimeout(f"{self.description}: stream stalled after {len(records)} of {count} samples")
                    timeout *= 2
                    self._send(request)
                    continue
                if isinstance(message, Boot):
                    self._device_reset(False)
                if getattr(message, "tag", None) != request.tag:
                    self.ignored[type(message).__name__] += 1
                    continue
                if isinstance(message, Sample):
                    heard = True
                    if message.seq < len(records) + lost:
                        self.ignored["duplicate sample"] += 1
                        continue
                    lost += message.seq - (len(records) + lost)
                    records.append(message.record)
                elif isinstance(message, StreamEnd):
                    end = message
                elif isinstance(message, ErrorReply):
                    self._raise_error(Command.STREAM, message, False)
                elif message.command is Command.STREAM:
                    heard = True
                else:
                    self.ignored[type(message).__name__] += 1
        finally:
            if end is None and self._link is not None:
                try:  # interrupted or failed: do not leave the device streaming
                    self._send(Request(Command.STREAM_STOP, self._next_tag()))
                except DeviceError:
                    pass
        samples = np.array(records, SAMPLE_DTYPE) if records else np.empty(0, SAMPLE_DTYPE)
        if end.faults:
            raise DeviceFault(Fault(end.faults), samples=samples)
        missing = end.count - len(records)
        if lost or missing or end.status is not StreamStatus.COMPLETE or end.count != count:
            raise DeviceProtocolError(
                f"{self.description}: stream incomplete: received {len(records)} of {count} samples "
                f"(device sent {end.count}, {lost} lost in sequence, status {end.status.name.lower()})")
        return samples

    # --- compensation -----------------------------------------------------------------
    def upload_table(self, table: CompensationTable) -> None:
        info = self.info()
        if Capability.COMPENSATION not in info.capabilities:
            raise DeviceUnsupported(f"{info.vendor} {info.model} does not support compensation")
        if table.size > self._max_table_size:
            raise InputError(f"compensation table has {table.size} values; the device holds at most {self._max_table_size}")
        if table.units not in UNIT_CODES:
            raise InputError(f"compensation table units {table.units!r}: expected one of {', '.join(UNIT_CODES)}")
        self._request(Command.TABLE_BEGIN, size=table.size, units=UNIT_CODES[table.units])
        step = self._live().table_chunk_values
        values = table.values.astype("<f4")
        for offset in range(0, table.size, step):
            chunk = values[offset : offset + step]
            crc = zlib.crc32(chunk.tobytes())
            for attempt in range(self.retries + 1):
                try:
                    self._request(Command.TABLE_CHUNK, offset=offset, crc32=crc, values=chunk)
                    break
                except TableCrcError:
                    if attempt == self.retries:
                        raise
                    self.ignored["table chunk resent"] += 1
        self._request(Command.TABLE_COMMIT, crc32=table.crc32)

    def set_compensation(self, enabled: bool) -> None:
        self._request(Command.SET_COMPENSATION, enabled=int(bool(enabled)))

    def compensation(self) -> tuple[CompensationTable | None, bool]:
        """Read the table back from the device, chunk by chunk, checking every CRC."""
        state = self._request(Command.GET_COMPENSATION).data
        enabled = bool(state["enabled"])
        if not state["size"]:
            return None, enabled
        step = self._live().table_chunk_values
        chunks = []
        for offset in range(0, state["size"], step):
            count = min(step, state["size"] - offset)
            data = self._request(Command.TABLE_READ, offset=offset, count=count).data
            raw = np.asarray(data["values"], "<f4")
            if len(raw) != count or zlib.crc32(raw.tobytes()) != data["crc32"]:
                raise DeviceProtocolError(f"{self.description}: table read at {offset} failed its CRC")
            chunks.append(raw)
        values = np.concatenate(chunks)
        if zlib.crc32(values.tobytes()) != state["crc32"]:
            raise DeviceProtocolError(f"{self.description}: the table read back does not match the device's CRC")
        return CompensationTable(values.astype(np.float64), units=self.info().effort_unit), enabled

    def clear_faults(self) -> None:
        self._request(Command.CLEAR_FAULTS)

    # --- driver parameters ------------------------------------------------------------
    def driver_parameter(self, parameter: DriverParameter) -> float:
        return float(self._request(Command.GET_PARAM, param=PARAM_CODES[parameter]).data["value"])

    def set_driver_parameter(self, parameter: DriverParameter, value: float) -> float:
        return float(self._request(Command.SET_PARAM, param=PARAM_CODES[parameter], value=float(value)).data["value"])
