"""How the simulated device meets the wall clock: :class:`Pacer` turns wall time into control
cycles at ``speed`` x real time, and :class:`LineModel` lets what the device sends out at the
rate of its line (a UART's bytes/s, a CAN bus's bits/s) through a bounded TX queue."""

from __future__ import annotations

import time

from .motor import SimMotor


class LineModel:
    """A line of ``units_per_s`` (bytes/s of a UART, bits/s of a CAN bus) behind a TX queue
    of ``queue_units``: :meth:`offer` queues an item that costs ``units``, :meth:`due` returns
    the items whose transmission has ended by now. A sample that does not fit in the queue is
    dropped (counted in :attr:`dropped`); replies always queue, so they are late, never lost."""

    def __init__(self, units_per_s: float, queue_units: float, clock=time.monotonic):
        self.units_per_s = units_per_s
        self.queue_units = queue_units
        self.dropped = 0
        self._clock = clock
        self._queue: list[tuple[float, float, object]] = []  # (leaves at, units, item)
        self._line_free_s = 0.0  # when the line finishes what is queued

    def queued_units(self, now: float) -> float:
        return max(0.0, self._line_free_s - now) * self.units_per_s

    def offer(self, item, units: float, droppable: bool) -> None:
        now = self._clock()
        if droppable and self.queued_units(now) + units > self.queue_units:
            self.dropped += 1
            return
        self._line_free_s = max(self._line_free_s, now) + units / self.units_per_s
        self._queue.append((self._line_free_s, units, item))

    def due(self) -> list:
        now = self._clock()
        n = 0
        while n < len(self._queue) and self._queue[n][0] <= now:
            n += 1
        out = [item for _, _, item in self._queue[:n]]
        del self._queue[:n]
        return out


class Pacer:
    """Wall-clock time -> simulated control cycles due, at ``speed`` x real time."""

    MAX_BURST_S = 0.05  # behind by more (a slow or busy CPU): let simulated time slip instead

    def __init__(self, motor: SimMotor, speed: float, now: float):
        self.motor = motor
        self.speed = speed
        self._anchor = (now, motor.time_s)

    def due(self, now: float, step_cycles: int = 1) -> int:
        """Control cycles due by ``now``. ``step_cycles``: the fewest the caller runs at once (a
        stream's cycles per sample). The burst cap stays above two steps: under one, a sample of 755
        cycles (10.6 Hz, what a 9600-baud line carries) would never be due under a cap of 400; at one,
        each capped step would run ahead of the reset clock and halve the rate."""
        dt = self.motor.dt_s
        due = int((now - self._anchor[0]) * self.speed / dt) - int(round((self.motor.time_s - self._anchor[1]) / dt))
        burst = max(int(self.MAX_BURST_S / dt), 2 * step_cycles)
        if due > burst:
            self._anchor = (now, self.motor.time_s)
            due = burst
        return due
