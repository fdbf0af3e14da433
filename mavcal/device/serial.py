"""``serial://PORT?baud=N`` — a device speaking mavcal serial protocol (v2 or v1) over pyserial.

PORT is anything ``serial.serial_for_url`` opens: a device path (``/dev/ttyACM0``,
``/dev/pts/3``, ``COM4``), ``socket://127.0.0.1:5760`` or ``loop://``. Options:
``baud`` (default 921600), ``timeout`` (first reply timeout in s, default 0.5; it doubles
on each retry) and ``retries`` (default 3). ``baud`` also bounds the sample rate the host asks
for (a sample is 86 bytes on the line: 1071 samples/s at 921600).
"""

from __future__ import annotations

import collections
import io
import os
import select
import time

import serial

from ..errors import InputError
from ..protocol.framing import FrameReader, encode_frame
from ..protocol.messages import DeviceMessage, HostMessage
from ..protocol.serial_codec import SAMPLE_LINE_BYTES, DecodeError, decode_device, encode_host
from .errors import DeviceDisconnected
from .link import Link
from .protocol_device import ProtocolDevice
from .registry import DeviceURL

DEFAULT_BAUD = 921600
POLL_S = 0.01  # the port's read timeout: the longest one read call blocks with no data


READ_CHUNK = 65536  # bytes one read may take: whatever is waiting, never byte by byte


class SerialLink(Link):
    """Serial protocol frames over an open pyserial port. A port with a file descriptor (a
    tty or pty) or a socket (``socket://``) is read by waiting on it and taking everything
    that is there; other pyserial ports (``loop://``) through pyserial's own calls."""

    table_chunk_values = 64

    def __init__(self, port: serial.SerialBase, name: str):
        self.port = port
        self.name = name
        self.reader = FrameReader()
        self.undecodable = 0
        self._inbox: collections.deque[DeviceMessage] = collections.deque()
        self.max_sample_rate_hz = port.baudrate / 10.0 / SAMPLE_LINE_BYTES  # 8N1
        self._socket = getattr(port, "_socket", None)  # pyserial's socket:// handler
        self._fd = None
        if self._socket is None and isinstance(port, serial.Serial):
            try:
                self._fd = port.fileno()
            except (AttributeError, OSError, io.UnsupportedOperation):
                self._fd = None

    def _read(self, timeout_s: float) -> bytes:
        """What arrives within ``timeout_s`` (at least one byte, or b"" on silence)."""
        waitable = self._socket if self._socket is not None else self._fd
        if waitable is None:
            data = self.port.read(1)
            return data + self.port.read(self.port.in_waiting) if data and self.port.in_waiting else data
        ready, _, _ = select.select([waitable], [], [], max(0.0, timeout_s))
        if not ready:
            return b""
        try:
            data = self._socket.recv(READ_CHUNK) if self._socket is not None else os.read(self._fd, READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return b""
        if not data:  # readable but empty: the other end hung up
            raise OSError("the port closed")
        return data

    def send(self, message: HostMessage) -> None:
        try:
            self.port.write(encode_frame(encode_host(message)))
        except (serial.SerialException, OSError) as exc:
            raise DeviceDisconnected(f"{self.name}: write failed ({exc})") from None

    def receive(self, timeout_s: float) -> DeviceMessage | None:
        deadline = time.monotonic() + timeout_s
        while not self._inbox:
            try:
                data = self._read(min(POLL_S, deadline - time.monotonic()))
            except (serial.SerialException, OSError) as exc:
                raise DeviceDisconnected(f"{self.name}: link lost ({exc})") from None
            for payload in self.reader.feed(data):
                try:
                    self._inbox.append(decode_device(payload))
                except DecodeError:
                    self.undecodable += 1
            if not self._inbox and time.monotonic() >= deadline:
                return None
        return self._inbox.popleft()

    def close(self) -> None:
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass

    def noise(self) -> dict[str, int]:
        s = self.reader.stats
        return {"bad_crc": s.bad_crc, "malformed": s.malformed, "undecodable": self.undecodable}


class SerialDevice(ProtocolDevice):
    scheme = "serial"

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, timeout_s: float = 0.5, retries: int = 3):
        super().__init__(f"serial://{port}", timeout_s, retries)
        self.port_url = port
        self.baud = baud

    @classmethod
    def from_url(cls, url: DeviceURL) -> SerialDevice:
        url.check_params({"baud", "timeout", "retries"})
        if not url.target:
            raise InputError(f"device URL {url.text!r}: name a port, e.g. serial:///dev/ttyACM0 or serial://socket://127.0.0.1:5760")
        return cls(url.target, baud=url.number("baud", int, DEFAULT_BAUD, minimum=1),
                   timeout_s=url.number("timeout", float, 0.5, minimum=0.001),
                   retries=url.number("retries", int, 3, minimum=0))

    def _connect(self) -> Link:
        try:
            port = serial.serial_for_url(self.port_url, baudrate=self.baud, timeout=POLL_S, write_timeout=2.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceDisconnected(f"{self.description}: cannot open the port ({exc})") from None
        return SerialLink(port, self.description)
