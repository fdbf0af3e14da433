"""Sample streams over mavcal protocol: the decimation a link can carry, and STREAM requests
reassembled in order with loss, duplicate and short-count detection, handed over in chunks as
they arrive. A mixin of :class:`~mavcal.device.protocol_device.ProtocolDevice`, which provides
``_request``, ``_send``, ``_next_tag``, ``_live``, ``_link``, ``_raise_error``, ``_device_reset``,
``info``, ``protocol_version``, ``timeout_s``, ``retries``, ``ignored`` and ``description``."""

from __future__ import annotations

from typing import Iterator

import numpy as np

from ..protocol.messages import Boot, Command, ErrorReply, Request, Sample, StreamEnd, StreamStatus
from .errors import DeviceError, DeviceFault, DeviceProtocolError, DeviceTimeout
from .values import SAMPLE_DTYPE, Decimation, Fault, cycles_for_rate

# The host fills at most this share of the link's sample capacity (heartbeats and replies share it).
LINK_HEADROOM = 0.95


class StreamTransfer:
    """``decimation``, ``stream`` and ``stream_chunks`` for a protocol device."""

    def decimation(self, rate_hz: float | None) -> Decimation:
        """At most the rate the link carries (:attr:`Link.max_sample_rate_hz`, with headroom),
        so a stream never overflows a real line; boxcar-averaged on a v2 device."""
        loop = self.info().loop_rate_hz
        limit = self._live().max_sample_rate_hz
        cycles = cycles_for_rate(loop, rate_hz, limit * LINK_HEADROOM if limit else None)
        return Decimation(cycles, self.protocol_version >= 2, loop)

    def stream(self, duration_s: float, rate_hz: float | None = None) -> np.ndarray:
        """Ask for ``count`` samples of ``decimation`` control cycles each (the same cycle
        arithmetic as the in-process simulator) and collect them until the end frame."""
        parts: list[np.ndarray] = []
        try:
            for part in self.stream_chunks(duration_s, rate_hz, chunk_s=duration_s + 1.0):
                parts.append(part)
        except DeviceFault as fault:
            raise DeviceFault(fault.faults, samples=np.concatenate(parts + [fault.samples])) from None
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def stream_chunks(self, duration_s: float, rate_hz: float | None, chunk_s: float) -> Iterator[np.ndarray]:
        """One STREAM (several only beyond the link's count limit), handed over every
        ``chunk_s`` of samples as they arrive: no gaps between chunks, even in real time."""
        plan = self.decimation(rate_hz)
        loop, decimation = plan.loop_rate_hz, plan.cycles
        count = max(1, int(round(duration_s * loop / decimation)))
        per_chunk = max(1, int(round(chunk_s * loop / decimation)))
        while count > 0:  # back-to-back requests: contiguous in lockstep, not on a real-time device
            n = min(count, self._live().max_stream_count)
            yield from self._stream(decimation, n, decimation / loop, plan.boxcar, per_chunk)
            count -= n

    def _stream(self, decimation: int, count: int, period_s: float, average: bool,
                per_chunk: int) -> Iterator[np.ndarray]:
        """The samples of one STREAM request, ``per_chunk`` at a time; loss, a short count or
        a fault raise once the stream has ended (the fault with the samples not yet handed over)."""
        args = {"decimation": decimation, "count": count}
        if self.protocol_version >= 2:
            args["average"] = int(average)
        request = Request(Command.STREAM, self._next_tag(), args)
        records: list[np.void] = []
        handed = 0  # records already yielded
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
                    if len(records) - handed >= per_chunk:
                        yield np.array(records[handed:], SAMPLE_DTYPE)
                        handed = len(records)
                elif isinstance(message, StreamEnd):
                    end = message
                elif isinstance(message, ErrorReply):
                    self._raise_error(Command.STREAM, message, False)
                elif message.command is Command.STREAM:
                    heard = True
                    if self.protocol_version >= 2 and (message.data.get("cycles"), message.data.get("average")) \
                            != (decimation, int(average)):
                        raise DeviceProtocolError(f"{self.description}: STREAM of {decimation} cycles (average "
                                                  f"{int(average)}) answered with {message.data}")
                else:
                    self.ignored[type(message).__name__] += 1
        finally:
            if end is None and self._link is not None:
                try:  # interrupted or failed: do not leave the device streaming
                    self._send(Request(Command.STREAM_STOP, self._next_tag()))
                except DeviceError:
                    pass
        rest = np.array(records[handed:], SAMPLE_DTYPE) if len(records) > handed else np.empty(0, SAMPLE_DTYPE)
        if end.faults:
            raise DeviceFault(Fault(end.faults), samples=rest)
        missing = end.count - len(records)
        if lost or missing or end.status is not StreamStatus.COMPLETE or end.count != count:
            raise DeviceProtocolError(
                f"{self.description}: stream incomplete: received {len(records)} of {count} samples "
                f"(device sent {end.count}, {lost} lost in sequence, status {end.status.name.lower()})")
        if len(rest):
            yield rest

