"""The Device interface every backend implements, independent of transport.

Collection and verification talk only to :class:`Device`. Angles are mechanical radians in
the device's encoder frame (multi-turn); efforts are in the device's effort unit
(``DeviceInfo.effort_unit``: A, Nm or duty). A device runs in its own time: ``stream``
lets it run for a duration and returns what it measured (wall-clock time on hardware,
simulated time in the simulator), so the same procedure serves both. The values it speaks
are in :mod:`.values`, its errors in :mod:`.errors`.
"""

from __future__ import annotations

import abc
import math
import threading
from typing import Callable, ClassVar, Iterator

import numpy as np

from .errors import DeviceError, DeviceUnsupported
from .values import (
    SAMPLE_DTYPE,
    Capability,
    CompensationTable,
    ControlMode,
    Decimation,
    DeviceInfo,
    DriverParameter,
    Gains,
    cycles_for_rate,
)


class Device(abc.ABC):
    """A motor driver mavcal can calibrate. Use as a context manager: exit always disarms."""

    scheme: ClassVar[str]

    @classmethod
    @abc.abstractmethod
    def from_url(cls, url: "DeviceURL") -> Device:  # noqa: F821 - registry imports base
        """Build the device a parsed URL names (not yet opened)."""

    def __enter__(self) -> Device:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.disarm()
        finally:
            self.close()

    _keepalive: tuple[threading.Event, threading.Thread] | None = None

    def _start_keepalive(self, period_s: float, beat: Callable[[], None]) -> None:
        """Feed the device's watchdog: call ``beat`` every ``period_s`` from a daemon thread until
        :meth:`_stop_keepalive`, or until it raises DeviceError (the next request sees the broken
        link). Stopping it is how a host that cannot deliver DISARM still gets the motor disarmed:
        the device does it itself within its watchdog period."""
        self._stop_keepalive()
        stop = threading.Event()

        def feed() -> None:
            while not stop.wait(period_s):
                try:
                    beat()
                except DeviceError:
                    return

        thread = threading.Thread(target=feed, name=f"watchdog feeder {self.description}", daemon=True)
        self._keepalive = (stop, thread)
        thread.start()

    def _stop_keepalive(self) -> None:
        keepalive, self._keepalive = self._keepalive, None
        if keepalive is not None:
            stop, thread = keepalive
            stop.set()
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @abc.abstractmethod
    def info(self) -> DeviceInfo: ...

    @abc.abstractmethod
    def arm(self) -> None:
        """Energize in the current mode; the position setpoint starts at the present angle."""

    @abc.abstractmethod
    def disarm(self) -> None:
        """De-energize. Must be safe to call at any time, repeatedly, even after a fault."""

    @abc.abstractmethod
    def set_mode(self, mode: ControlMode) -> None: ...

    @abc.abstractmethod
    def set_gains(self, gains: Gains) -> None: ...

    @abc.abstractmethod
    def gains(self) -> Gains: ...

    @abc.abstractmethod
    def command_position(self, angle_rad: float, velocity_rad_s: float = 0.0, effort_ff: float = 0.0) -> None:
        """Position setpoint ``angle_rad`` that then moves at ``velocity_rad_s``."""

    @abc.abstractmethod
    def command_velocity(self, velocity_rad_s: float) -> None: ...

    @abc.abstractmethod
    def command_effort(self, effort: float) -> None: ...

    @abc.abstractmethod
    def read_state(self) -> np.void:
        """The latest state sample (one record of ``SAMPLE_DTYPE``)."""

    @abc.abstractmethod
    def stream(self, duration_s: float, rate_hz: float | None = None) -> np.ndarray:
        """Let the device run ``duration_s`` and return its samples at ``rate_hz``
        (default: every control cycle; :meth:`decimation` says what is delivered). Raises :class:`DeviceFault` (with the samples up
        to the fault) if the device faults meanwhile."""

    def stream_chunks(self, duration_s: float, rate_hz: float | None, chunk_s: float) -> Iterator[np.ndarray]:
        """:meth:`stream` ``duration_s``, handed over ``chunk_s`` at a time (to check and
        record while the device runs). Default: consecutive streams (contiguous only where
        the device waits for the host); a device that streams in real time overrides it
        with one stream."""
        left = duration_s
        while left > 1e-9:
            part = self.stream(min(chunk_s, left), rate_hz)
            left -= chunk_s
            yield part

    def decimation(self, rate_hz: float | None) -> Decimation:
        """What :meth:`stream` at ``rate_hz`` delivers. Default: the nearest whole number of
        control cycles per sample, the last cycle of each (no averaging)."""
        loop = self.info().loop_rate_hz
        return Decimation(cycles_for_rate(loop, rate_hz), False, loop)

    @property
    def runs_moves(self) -> bool:
        """Whether :meth:`start_move` ramps on the device's own clock, ending on target by itself
        (else the host ends it with :meth:`end_move`, so the stream must stop with the ramp)."""
        return False

    def start_move(self, start_rad: float, target_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0) -> float:
        """Start ramping the position setpoint from ``start_rad`` (where it is) to ``target_rad``
        at ``speed_rad_s`` (acceleration limit ``accel_rad_s2``, 0 = none); returns the ramp's
        duration [s]. Stream it, then call :meth:`end_move`.

        Default: host-side stepping: a setpoint moving at the speed, stopped by
        :meth:`end_move`. It ends exactly on target only if the host's stream is contiguous
        with the device's clock (a lock-stepped simulator); devices that run the ramp on
        their own clock override this."""
        if accel_rad_s2:
            raise DeviceUnsupported(f"{self.info().model}: no acceleration-limited moves (host-side stepping)")
        self.command_position(start_rad, math.copysign(speed_rad_s, target_rad - start_rad))
        return abs(target_rad - start_rad) / speed_rad_s

    def end_move(self, target_rad: float) -> None:
        """Make sure the setpoint rests on ``target_rad`` once a move's stream is done."""
        self.command_position(target_rad)

    def move(self, start_rad: float, target_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0,
             rate_hz: float | None = None) -> np.ndarray:
        """Ramp from ``start_rad`` to ``target_rad`` and return the samples of the ramp; the
        setpoint then holds ``target_rad``."""
        if target_rad == start_rad:
            self.command_position(target_rad)
            return np.empty(0, SAMPLE_DTYPE)
        duration = self.start_move(start_rad, target_rad, speed_rad_s, accel_rad_s2)
        samples = self.stream(duration, rate_hz)
        self.end_move(target_rad)
        return samples

    @abc.abstractmethod
    def upload_table(self, table: CompensationTable) -> None: ...

    @abc.abstractmethod
    def set_compensation(self, enabled: bool) -> None: ...

    @abc.abstractmethod
    def compensation(self) -> tuple[CompensationTable | None, bool]:
        """The table on the device (if any) and whether it is enabled."""

    @abc.abstractmethod
    def clear_faults(self) -> None: ...

    # Optional: drivers whose power stage the host may retune. The default is "cannot".
    def driver_parameter(self, parameter: DriverParameter) -> float:
        """The driver's current ``parameter`` (PWM frequency [Hz], dead time [s])."""
        raise self._no_driver_parameter(parameter, "read")

    def set_driver_parameter(self, parameter: DriverParameter, value: float) -> float:
        """Change ``parameter`` while disarmed; returns the value the driver applied (it may
        round). Out of the driver's range: InputError, nothing changed."""
        raise self._no_driver_parameter(parameter, "change")

    def _no_driver_parameter(self, parameter: DriverParameter, verb: str) -> DeviceUnsupported:
        info = self.info()
        return DeviceUnsupported(f"{info.vendor} {info.model} cannot {verb} its {parameter.label} from the host")

    def require(self, capability: Capability) -> None:
        """Raise :class:`DeviceUnsupported` unless the device has ``capability``."""
        info = self.info()
        if capability not in info.capabilities:
            raise DeviceUnsupported(f"{info.vendor} {info.model} does not support {capability.value}")
