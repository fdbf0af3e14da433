"""The one path from the device to the recording during a collection.

Every sample a procedure streams goes through :class:`Recorder`: tagged with where in the
procedure it was taken, buffered into block messages of the recording, and checked against
the safety limits.
Samples a faulting device returned with its :class:`DeviceFault` are written too, so the
recording shows what led to the fault.
"""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

from ..device.base import Device
from ..device.errors import DeviceFault
from ..motion import move_to
from ..recording import RecordingWriter, as_records
from .safety import SafetyMonitor
from .settings import SafetyLimits


class Recorder:
    """Streams from ``device`` into ``writer`` for one session of a collection."""

    def __init__(self, device: Device, writer: RecordingWriter, limits: SafetyLimits, effort_unit: str,
                 sample_rate_hz: float | None, session: int):
        self.device = device
        self.writer = writer
        self.safety = SafetyMonitor(limits, effort_unit)
        self.effort_unit = effort_unit
        self.rate_hz = sample_rate_hz
        self.session = session
        self.first_time_s: float | None = None
        self.last_time_s = 0.0
        self.last_effort = 0.0
        self.block_samples = 4096  # samples per block message (blocks also end with each hold point)
        self._pending: list[np.ndarray] = []
        self._pending_count = 0

    @property
    def device_time_s(self) -> float:
        """Device time this session has streamed so far."""
        return 0.0 if self.first_time_s is None else self.last_time_s - self.first_time_s

    def stream(self, duration_s: float, *, direction: int, pass_index: int, point: int = -1,
               measure: bool | Callable[[np.ndarray], np.ndarray] = False) -> np.ndarray:
        """Let the device run ``duration_s``; record and check what it measured. ``measure``
        marks the samples inside a measurement window (a flag, or a function of the samples)."""
        try:
            samples = self.device.stream(duration_s, self.rate_hz)
        except DeviceFault as exc:
            self.record(exc.samples, direction=direction, pass_index=pass_index, point=point)
            raise
        mask = measure(samples) if callable(measure) else measure
        self.record(samples, direction=direction, pass_index=pass_index, point=point, measure=mask)
        return samples

    def stream_chunks(self, duration_s: float, chunk_s: float, *, direction: int, pass_index: int,
                      measure: Callable[[np.ndarray], np.ndarray]) -> Iterator[np.ndarray]:
        """:meth:`stream` over ``duration_s`` as one device stream, recorded and checked each ``chunk_s``."""
        try:
            for samples in self.device.stream_chunks(duration_s, self.rate_hz, chunk_s):
                self.record(samples, direction=direction, pass_index=pass_index, measure=measure(samples))
                yield samples
        except DeviceFault as exc:
            self.record(exc.samples, direction=direction, pass_index=pass_index)
            raise

    def move(self, start_rad: float, target_rad: float, speed_rad_s: float, *, direction: int, pass_index: int,
             point: int = -1) -> np.ndarray:
        """A ramped move (:func:`mavcal.motion.move_to`), recorded."""
        try:
            samples = move_to(self.device, start_rad, target_rad, speed_rad_s, rate_hz=self.rate_hz)
        except DeviceFault as exc:
            self.record(exc.samples, direction=direction, pass_index=pass_index, point=point)
            raise
        self.record(samples, direction=direction, pass_index=pass_index, point=point)
        return samples

    def record(self, samples: np.ndarray, *, direction: int, pass_index: int, point: int = -1,
               measure: bool | np.ndarray = False) -> None:
        if len(samples) == 0:
            return
        self._pending.append(as_records(samples, direction=direction, pass_index=pass_index, point=point,
                                        measure=measure, session=self.session))
        self._pending_count += len(samples)
        if self._pending_count >= self.block_samples:
            self.flush()
        if self.first_time_s is None:
            self.first_time_s = float(samples["time_s"][0])
        self.last_time_s = float(samples["time_s"][-1])
        self.last_effort = float(samples["effort"][-1])
        self.safety.check(samples)

    def flush(self) -> None:
        """Write the buffered samples as one block (hold points end with this; so does the session)."""
        if self._pending:
            self.writer.write_samples(np.concatenate(self._pending))
            self._pending, self._pending_count = [], 0

    def log(self, level: str, message: str) -> None:
        self.flush()  # keep the file in time order around events
        self.writer.log(level, message, self.last_time_s)
