"""The simulator firmware on a serial line: a pseudo-terminal or a TCP socket (``socket://``).

A pty is what a USB-serial adapter looks like to the host (``/dev/pts/N``); the socket is
for hosts without ptys. Either way the bytes are serial protocol v1 (COBS + CRC-16 frames).
"""

from __future__ import annotations

import collections
import errno
import os
import select
import socket
import termios
import tty

from ..protocol.framing import FrameReader, encode_frame
from ..protocol.messages import DeviceMessage, HostMessage, Sample
from ..protocol.serial_codec import SAMPLE_LINE_BYTES, DecodeError, decode_host, encode_device
from .pacing import LineModel
from .transport import FirmwareTransport, Malformed

WRITE_STALL_S = 1.0  # a host that reads nothing for this long is gone: drop what we had to send
TX_QUEUE_S = 0.1  # the modelled UART TX queue holds this much line time


def serial_line(baud: int) -> LineModel:
    """A UART at ``baud`` 8N1 (10 bits a byte) behind a TX queue of :data:`TX_QUEUE_S`, and of two
    sample frames at least (at 4800 baud 0.1 s is 48 bytes, under one 86-byte sample: all were lost)."""
    return LineModel(baud / 10.0, max(baud / 10.0 * TX_QUEUE_S, 2.0 * SAMPLE_LINE_BYTES))


class _FramedTransport(FirmwareTransport):
    """Frames over a byte stream given by a file descriptor (``_fd()``, None = no host yet)."""

    def __init__(self, line: LineModel | None = None):
        self._reader = FrameReader()
        self._inbox: collections.deque = collections.deque()
        self.dropped_bytes = 0
        self.line = line  # None: bytes go out as fast as the fd takes them (lockstep)

    def _fd(self) -> int | None:
        raise NotImplementedError

    def _lost(self) -> None:
        """The host end went away."""

    def receive(self, timeout_s: float) -> HostMessage | Malformed | None:
        if not self._inbox:
            self._fill(timeout_s)
        return self._inbox.popleft() if self._inbox else None

    def _fill(self, timeout_s: float) -> None:
        fd = self._fd()
        if fd is None:
            return
        ready, _, _ = select.select([fd], [], [], timeout_s)
        if not ready:
            return
        try:
            data = os.read(fd, 65536)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EINTR):
                return
            data = b""
        if not data:
            self._lost()
            return
        for payload in self._reader.feed(data):
            try:
                self._inbox.append(decode_host(payload))
            except DecodeError as exc:
                self._inbox.append(Malformed(payload[1] if len(payload) > 1 else 0, payload[0], str(exc)))

    def send(self, messages: list[DeviceMessage]) -> None:
        if self.line is None:
            self._write(b"".join(encode_frame(encode_device(m)) for m in messages))
            return
        for m in messages:
            frame = encode_frame(encode_device(m))
            self.line.offer(frame, len(frame), droppable=isinstance(m, Sample))
        self.pump()

    def pump(self) -> None:
        if self.line is not None:
            due = self.line.due()
            if due:
                self._write(b"".join(due))

    def _write(self, data: bytes) -> None:
        fd = self._fd()
        if fd is None:
            return
        data = memoryview(data)
        while data:
            _, ready, _ = select.select([], [fd], [], WRITE_STALL_S)
            if not ready:
                self.dropped_bytes += len(data)
                return
            try:
                data = data[os.write(fd, data):]
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EINTR):
                    continue
                self.dropped_bytes += len(data)
                self._lost()
                return


class PtyTransport(_FramedTransport):
    """A new pseudo-terminal; the host opens :attr:`path` (``/dev/pts/N``) as its serial port."""

    def __init__(self, line: LineModel | None = None):
        super().__init__(line)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)  # no echo, no line editing: a binary line
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)

    def _fd(self) -> int | None:
        return self._master

    def close(self) -> None:
        """Close both ends: the host's next read fails with EIO, as when a USB adapter is unplugged."""
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = None


class SocketTransport(_FramedTransport):
    """Listens on ``127.0.0.1:port`` (0 = any free port); one host connection at a time."""

    def __init__(self, port: int = 0, host: str = "127.0.0.1", line: LineModel | None = None):
        super().__init__(line)
        self._listener = socket.create_server((host, port))
        self._listener.setblocking(False)
        self.port = self._listener.getsockname()[1]
        self.url = f"socket://{host}:{self.port}"
        self._client: socket.socket | None = None

    def _fd(self) -> int | None:
        if self._client is None:
            ready, _, _ = select.select([self._listener], [], [], 0)
            if not ready:
                return None
            self._client, _ = self._listener.accept()
            self._client.setblocking(False)
            self._client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._reader = FrameReader()
        return self._client.fileno()

    def receive(self, timeout_s: float):
        if self._client is None:  # wait for a host to connect, within the timeout
            select.select([self._listener], [], [], timeout_s)
        return super().receive(timeout_s if self._client is not None else 0)

    def _lost(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def close(self) -> None:
        self._lost()
        self._listener.close()
