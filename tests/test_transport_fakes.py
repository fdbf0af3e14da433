"""Test doubles for the transport tests: the real simulator firmware behind a pty or a CAN
bus whose outgoing traffic a test can corrupt, delay, drop or reorder.

They are built only from public pieces (FirmwareTransport, the codecs, the framing), so the
host backends under test see exactly what a misbehaving device would send.
"""

from __future__ import annotations

import os
import select
import termios
import time
import tty

import can
import numpy as np

from mavcal.profiles import load_profile
from mavcal.protocol.can_codec import CanCodec, DeviceAssembler
from mavcal.protocol.can_codec import encode_device as can_encode_device
from mavcal.protocol.framing import FrameReader, encode_frame
from mavcal.protocol.serial_codec import DecodeError, decode_host, encode_device
from mavcal.sim import SimMotor
from mavcal.sim.server import SimFirmware
from mavcal.sim.transport import FirmwareTransport, Malformed, SimServer


def firmware(profile="gbm2804", unit=0, seed=3, **kwargs) -> SimFirmware:
    return SimFirmware(SimMotor(load_profile(profile), unit=unit, seed=seed), **kwargs)


class MangledPty(FirmwareTransport):
    """Serial protocol on a pty; ``mangle(message, frame_bytes)`` returns the bytes to write
    (``b""`` drops the frame; a list of byte strings is written piece by piece, 2 ms apart).
    ``requests`` records every decoded host message."""

    def __init__(self, mangle=None):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        self.path = os.ttyname(self._slave)
        self.mangle = mangle or (lambda message, frame: frame)
        self.requests = []
        self._reader = FrameReader()
        self._inbox = []

    def receive(self, timeout_s):
        if not self._inbox and self._master is not None:
            ready, _, _ = select.select([self._master], [], [], timeout_s)
            if ready:
                for payload in self._reader.feed(os.read(self._master, 65536)):
                    try:
                        self._inbox.append(decode_host(payload))
                    except DecodeError as exc:
                        self._inbox.append(Malformed(payload[1], payload[0], str(exc)))
        if not self._inbox:
            return None
        message = self._inbox.pop(0)
        self.requests.append(message)
        return message

    def send(self, messages):
        for message in messages:
            data = self.mangle(message, encode_frame(encode_device(message)))
            for piece in data if isinstance(data, list) else [data]:
                if piece and self._master is not None:
                    os.write(self._master, piece)
                    if isinstance(data, list):
                        time.sleep(0.002)

    def close(self):
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None


class MangledCan(FirmwareTransport):
    """CAN protocol on python-can's virtual bus; ``mangle(message, frames)`` returns the
    ``(id, data)`` frames to put on the bus."""

    def __init__(self, channel, node=1, mangle=None):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.codec = CanCodec(node)
        self.assembler = DeviceAssembler(self.codec)
        self.mangle = mangle or (lambda message, frames: frames)
        self.requests = []

    def receive(self, timeout_s):
        frame = self.bus.recv(timeout_s)
        while frame is not None:
            message = self.assembler.feed(frame.arbitration_id, frame.data)
            if message is not None:
                message = Malformed(*message) if isinstance(message, tuple) else message
                self.requests.append(message)
                return message
            frame = self.bus.recv(0)
        return None

    def send(self, messages):
        for message in messages:
            for frame_id, data in self.mangle(message, can_encode_device(self.codec, message)):
                self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def close(self):
        self.bus.shutdown()


class ManualClock:
    """A firmware clock that moves only when a test says: watchdog timing without wall-clock windows."""

    def __init__(self, now: float = 0.0):
        self.now = now

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def serve(fw, transport, url) -> SimServer:
    return SimServer(fw, transport, url).start()


def wait_for(predicate, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_mangled_pty_passes_traffic_unchanged_by_default():
    transport = MangledPty()
    with SimServer(firmware(), transport, f"serial://{transport.path}").start():
        from mavcal.device import open_device

        with open_device(f"serial://{transport.path}") as device:
            assert device.info().serial_number == "SIM-GBM2804-00000"
    assert any(getattr(r, "command", None) is not None for r in transport.requests)


def exercise(device) -> np.ndarray:
    """A short session every transport must reproduce exactly: arm, ramp, hold, stream at two
    rates (both within what every link carries, slcan at 1 Mbit/s included), read state.
    Returns every sample seen."""
    import numpy as np

    from mavcal.device import ControlMode
    from mavcal.motion import move_to

    with device:
        device.set_mode(ControlMode.POSITION)
        device.arm()
        start = float(device.read_state()["angle_rad"])
        ramp = move_to(device, start, start + 0.3, speed_rad_s=2.0, rate_hz=500.0)
        held = device.stream(0.05, rate_hz=500.0)
        full = device.stream(0.01, rate_hz=250.0)
        last = device.read_state()
        device.disarm()
    return np.concatenate([ramp, held, full, np.array([last])])
