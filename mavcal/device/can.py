"""``can://INTERFACE/CHANNEL?node=N&bitrate=B`` — a device speaking mavcal CAN protocol (v2 or v1).

INTERFACE and CHANNEL are python-can's (``virtual/bench``, ``socketcan/can0``,
``slcan//dev/ttyACM0``, ``pcan/PCAN_USBBUS1``, ``gs_usb/0``...). Leave either out
(``can:///can0``, ``can://socketcan/``) and python-can's own configuration supplies it
(``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE`` or ``~/.canrc``), as for any python-can
program. ``node`` (1..31, default 1) is the device's node id, ``timeout`` and ``retries``
as for ``serial://``; any other option is passed to ``can.Bus`` as a keyword (numbers and
true/false converted), e.g. ``sleep_after_open=0`` for slcan. ``bitrate`` (default 1 Mbit/s;
none on the ``virtual`` bus) bounds the sample rate the host asks for (a sample is ten
frames: 740 samples/s at 1 Mbit/s with worst-case stuffing).
"""

from __future__ import annotations

import collections
import time

import can
from can.interfaces.slcan import slcanBus

from ..errors import InputError
from ..protocol.can_codec import (
    MAX_STREAM_COUNT,
    NODE_MASK,
    SAMPLE_FRAMES,
    TABLE_CHUNK_VALUES,
    CanCodec,
    HostAssembler,
    encode_host,
    frame_bits,
)
from ..protocol.messages import DeviceMessage, HostMessage
from .errors import DeviceDisconnected
from .link import Link
from .protocol_device import ProtocolDevice
from .registry import DeviceURL

OWN_PARAMS = {"node", "timeout", "retries"}


def bus_kwargs(url: DeviceURL, own: set[str]) -> dict:
    """python-can ``Bus`` keywords from a ``can://``-style URL: interface/channel from the
    target (omitted when empty, so python-can's config applies), the rest from the query."""
    interface, _, channel = url.target.partition("/")
    kwargs: dict = {}
    if interface:
        kwargs["interface"] = interface
    if channel:
        kwargs["channel"] = channel
    for key, text in url.params.items():
        if key in own:
            continue
        kwargs[key] = _literal(text)
    return kwargs


def _literal(text: str):
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


class SlcanBus(slcanBus):
    """python-can's slcan interface, reading what the adapter has sent at once (python-can
    reads one byte per call) and splitting it into frames itself; otherwise unchanged."""

    _TERMINATORS = (ord("\r"), ord("\a"))

    def _read(self, timeout: float | None) -> str | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        port = self.serialPortOrig
        while True:
            ends = [i for i in (self._buffer.find(t) for t in self._TERMINATORS) if i >= 0]
            if ends:
                end = min(ends) + 1
                line = self._buffer[:end].decode("ascii", "replace")
                del self._buffer[:end]
                return line
            try:
                data = port.read(max(1, port.in_waiting))  # blocks at most the port's timeout
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"Could not read from serial device: {exc}") from exc
            self._buffer.extend(data)
            if not data and deadline is not None and time.monotonic() >= deadline:
                return None


def open_bus(kwargs: dict, description: str) -> can.BusABC:
    """``can.Bus(**kwargs)`` with python-can's errors turned into mavcal's; slcan through
    :class:`SlcanBus`."""
    try:
        if kwargs.get("interface") == "slcan":
            return SlcanBus(**{k: v for k, v in kwargs.items() if k != "interface"})
        return can.Bus(**kwargs)
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        raise InputError(f"{description}: python-can cannot use this interface ({exc})") from None
    except (can.CanError, OSError) as exc:
        raise DeviceDisconnected(f"{description}: cannot open the CAN interface ({exc})") from None


class CanLink(Link):
    """mavcal CAN protocol v1 over a python-can bus, for one node id."""

    table_chunk_values = TABLE_CHUNK_VALUES
    max_stream_count = MAX_STREAM_COUNT

    def __init__(self, bus: can.BusABC, node: int, name: str, bitrate: float | None = None):
        self.bus = bus
        self.name = name
        if bitrate:  # a sample is SAMPLE_FRAMES frames of 8 bytes
            self.max_sample_rate_hz = bitrate / (SAMPLE_FRAMES * frame_bits(8))
        self.codec = CanCodec(node)
        self.assembler = HostAssembler(self.codec)
        self.error_frames = 0
        self._inbox: collections.deque[DeviceMessage] = collections.deque()

    def send(self, message: HostMessage) -> None:
        self.assembler.sent(message)
        try:
            for frame_id, data in encode_host(self.codec, message):
                self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), timeout=1.0)
        except (can.CanError, OSError) as exc:
            raise DeviceDisconnected(f"{self.name}: CAN send failed ({exc})") from None

    def receive(self, timeout_s: float) -> DeviceMessage | None:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            try:
                frame = self.bus.recv(max(0.0, left))
            except (can.CanError, OSError) as exc:
                raise DeviceDisconnected(f"{self.name}: CAN bus error ({exc})") from None
            if frame is None:
                return None
            if frame.is_error_frame:
                self.error_frames += 1
            elif not frame.is_extended_id and not frame.is_remote_frame:
                message = self.assembler.feed(frame.arbitration_id, frame.data)
                if message is not None:
                    return message
            if time.monotonic() >= deadline:
                return None

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            pass

    def noise(self) -> dict[str, int]:
        return {"error_frames": self.error_frames, **self.assembler.dropped}


class CanDevice(ProtocolDevice):
    scheme = "can"

    def __init__(self, bus_options: dict, node: int = 1, timeout_s: float = 0.5, retries: int = 3,
                 description: str | None = None):
        super().__init__(description or f"can node {node}", timeout_s, retries)
        self.bus_options = bus_options
        self.node = node

    @classmethod
    def from_url(cls, url: DeviceURL) -> CanDevice:
        node = url.number("node", int, 1, minimum=1)
        if node > NODE_MASK:
            raise InputError(f"device URL {url.text!r}: node must be 1..{NODE_MASK}")
        kwargs = bus_kwargs(url, OWN_PARAMS)
        kwargs.setdefault("can_filters", [{"can_id": node, "can_mask": NODE_MASK, "extended": False}])
        return cls(kwargs, node=node, timeout_s=url.number("timeout", float, 0.5, minimum=0.001),
                   retries=url.number("retries", int, 3, minimum=0), description=url.text)

    def link_bitrate(self) -> float | None:
        """The bus's bitrate: the URL's ``bitrate``, else 1 Mbit/s (classic CAN's highest),
        except python-can's in-process ``virtual`` bus, which has none."""
        if "bitrate" in self.bus_options:
            return float(self.bus_options["bitrate"])
        return None if self.bus_options.get("interface") == "virtual" else 1e6

    def _connect(self) -> Link:
        return CanLink(open_bus(self.bus_options, self.description), self.node, self.description, self.link_bitrate())
