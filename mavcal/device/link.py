"""What the serial and CAN backends have in common below the Device interface: a
:class:`Link` carries mavcal protocol messages, and the errors only a protocol device raises."""

from __future__ import annotations

import abc

from ..protocol.messages import DeviceMessage, HostMessage
from .errors import DeviceDisconnected, DeviceProtocolError


class DeviceReset(DeviceDisconnected):
    """The device restarted mid-run: its state (armed, mode, table) is gone. The link has
    handshaken again, so the device can be used (and is disarmed), but the operation that
    was running is aborted."""


class TableCrcError(DeviceProtocolError):
    """The device received a table chunk, or the whole table, whose CRC-32 did not match."""


class Link(abc.ABC):
    """A transport carrying protocol messages. ``send`` may be called from two threads."""

    table_chunk_values: int  # float32 values per TABLE_CHUNK / TABLE_READ on this transport
    max_stream_count: int = 2**32 - 1  # samples one STREAM request may ask for
    # Samples per second the link carries (None: no known limit); the host never asks for more.
    max_sample_rate_hz: float | None = None

    @abc.abstractmethod
    def send(self, message: HostMessage) -> None:
        """Send one message; raise DeviceDisconnected if the link is gone."""

    @abc.abstractmethod
    def receive(self, timeout_s: float) -> DeviceMessage | None:
        """The next device message, or None after ``timeout_s`` of silence (never blocks
        longer). Raise DeviceDisconnected if the link is gone."""

    @abc.abstractmethod
    def close(self) -> None: ...

    def noise(self) -> dict[str, int]:
        """Counts of what the link dropped (corrupt frames, undecodable messages)."""
        return {}
