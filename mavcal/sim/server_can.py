"""The simulator firmware on a CAN bus: any python-can bus, or an emulated slcan adapter.

``CanTransport`` puts :class:`~mavcal.sim.server.SimFirmware` on a bus as node N. A bus is
anything with python-can's ``send(msg)`` / ``recv(timeout)`` / ``shutdown()``: a real
interface, python-can's in-process ``virtual`` bus, or :class:`SlcanPty` — a
pseudo-terminal that behaves like a USB slcan (Lawicel) adapter with the simulated device
on its bus, so the host's python-can ``slcan`` interface runs unmodified against it.
"""

from __future__ import annotations

import collections
import errno
import os
import select
import termios
import tty

import can

from ..protocol.can_codec import CanCodec, DeviceAssembler, encode_device, frame_bits
from ..protocol.messages import DeviceMessage, HostMessage, Sample
from .pacing import LineModel
from .transport import FirmwareTransport, Malformed

WRITE_STALL_S = 1.0
TX_QUEUE_S = 0.1  # the modelled CAN TX queue holds this much bus time


def can_line(bitrate: int) -> LineModel:
    """A CAN bus at ``bitrate`` (frames cost :func:`frame_bits`) behind a TX queue of :data:`TX_QUEUE_S`."""
    return LineModel(float(bitrate), bitrate * TX_QUEUE_S)


class CanTransport(FirmwareTransport):
    """Firmware frames on ``bus`` as node ``node``."""

    def __init__(self, bus, node: int = 1, own_bus: bool = True, line: LineModel | None = None):
        self.bus = bus
        self.codec = CanCodec(node)
        self.assembler = DeviceAssembler(self.codec)
        self._own_bus = own_bus
        self.line = line  # None: frames go out as fast as the bus takes them (lockstep)

    def receive(self, timeout_s: float) -> HostMessage | Malformed | None:
        frame = self.bus.recv(timeout_s)
        while frame is not None:
            if not frame.is_extended_id and not frame.is_error_frame and not frame.is_remote_frame:
                message = self.assembler.feed(frame.arbitration_id, frame.data)
                if isinstance(message, tuple):
                    return Malformed(*message)
                if message is not None:
                    return message
            frame = self.bus.recv(0)
        return None

    def send(self, messages: list[DeviceMessage]) -> None:
        for message in messages:
            frames = [can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
                      for frame_id, data in encode_device(self.codec, message)]
            if self.line is None:
                for frame in frames:
                    self.bus.send(frame)
            else:  # a sample's ten frames are queued, or dropped, together
                self.line.offer(frames, sum(frame_bits(len(f.data)) for f in frames), isinstance(message, Sample))
        self.pump()

    def pump(self) -> None:
        if self.line is not None:
            for frames in self.line.due():
                for frame in frames:
                    self.bus.send(frame)

    def close(self) -> None:
        if self._own_bus:
            self.bus.shutdown()


class SlcanPty:
    """A pseudo-terminal acting as an slcan adapter whose CAN side is this object.

    The host opens :attr:`path` with python-can (``can://slcan/<path>``); what it transmits
    (data frames ``tIIILDD..`` and remote requests ``rIIIL``) comes out of :meth:`recv`, and
    what :meth:`send` is given it receives.
    Adapter commands (open, close, bitrate, version...) are acknowledged.
    """

    def __init__(self):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self._buffer = bytearray()
        self._frames: collections.deque[can.Message] = collections.deque()
        self.dropped_bytes = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self._frames and self._master is not None:
            ready, _, _ = select.select([self._master], [], [], timeout or 0)
            if ready:
                try:
                    data = os.read(self._master, 65536)
                except OSError as exc:
                    data = b"" if exc.errno not in (errno.EAGAIN, errno.EINTR) else None
                if data:
                    self._buffer += data
                    self._parse()
        return self._frames.popleft() if self._frames else None

    def _parse(self) -> None:
        replies = bytearray()
        while (end := self._buffer.find(b"\r")) >= 0:
            line = bytes(self._buffer[:end]).decode("ascii", "replace")
            del self._buffer[: end + 1]
            if line[:1] in ("t", "r") and len(line) >= 5:  # a data frame, or a remote (RTR) request
                try:
                    dlc = int(line[4])
                    remote = line[0] == "r"
                    data = b"" if remote else bytes.fromhex(line[5 : 5 + 2 * dlc])
                    if dlc > 8 or (not remote and len(data) != dlc):
                        raise ValueError(line)
                    self._frames.append(can.Message(arbitration_id=int(line[1:4], 16), data=data, dlc=dlc,
                                                    is_remote_frame=remote, is_extended_id=False))
                    replies += b"z\r"
                except ValueError:
                    replies += b"\a"
            elif line[:1] == "V":
                replies += b"V1013\r"
            else:  # O, C, L, S<n>, s<btr>, F...: an adapter setting; acknowledge
                replies += b"\r"
        if replies:
            self._write(bytes(replies))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_remote_frame:
            self._write(f"r{msg.arbitration_id:03X}{msg.dlc:d}\r".encode("ascii"))
        else:
            self._write(f"t{msg.arbitration_id:03X}{msg.dlc:d}{bytes(msg.data).hex().upper()}\r".encode("ascii"))

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and self._master is not None:
            _, ready, _ = select.select([], [self._master], [], WRITE_STALL_S)
            if not ready:
                self.dropped_bytes += len(view)
                return
            try:
                view = view[os.write(self._master, view):]
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EINTR):
                    self.dropped_bytes += len(view)
                    return

    def shutdown(self) -> None:
        """Unplug the adapter: the host's next read fails (EIO)."""
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

