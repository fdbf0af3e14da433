"""The Device interface every backend implements, independent of transport.

Collection and verification talk only to :class:`Device`. Angles are mechanical radians in
the device's encoder frame (multi-turn); efforts are in the device's effort unit
(``DeviceInfo.effort_unit``: A, Nm or duty). A device runs in its own time: ``stream``
lets it run for a duration and returns what it measured (wall-clock time on hardware,
simulated time in the simulator), so the same procedure serves both.
"""

from __future__ import annotations

import abc
import enum
import zlib
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import ExitCode, MavcalError

# One state sample. ``effort`` is the feedback controller's output, *excluding* the
# compensation table's feedforward (reported separately), so with compensation on it shows
# what the table left for the controller to do.
SAMPLE_DTYPE = np.dtype(
    [
        ("time_s", "f8"),
        ("angle_rad", "f8"),
        ("velocity_rad_s", "f8"),
        ("effort", "f8"),
        ("current_a", "f8"),
        ("bus_voltage_v", "f8"),
        ("temperature_c", "f8"),
        ("faults", "u4"),
        ("setpoint_rad", "f8"),
        ("feedforward", "f8"),
    ]
)


class ControlMode(enum.Enum):
    IDLE = "idle"
    POSITION = "position"  # setpoint angle, moving at the commanded velocity
    VELOCITY = "velocity"
    EFFORT = "effort"


class Fault(enum.IntFlag):
    NONE = 0
    OVERCURRENT = 1
    OVERTEMPERATURE = 2
    POSITION_ERROR = 4
    WATCHDOG = 8
    UNDERVOLTAGE = 16
    OTHER = 1 << 31

    def describe(self) -> str:
        names = [f.name.lower().replace("_", "-") for f in Fault if f and f in self]
        return ", ".join(names) or "none"


class Capability(str, enum.Enum):
    POSITION = "position"
    VELOCITY = "velocity"
    EFFORT = "effort"
    GAINS = "gains"
    STREAM = "stream"
    COMPENSATION = "compensation"


class DriverParameter(str, enum.Enum):
    """Power-stage settings a driver may let the host read and change (the unit is in the name)."""

    PWM_FREQUENCY_HZ = "pwm_frequency_hz"
    DEADTIME_S = "deadtime_s"

    @property
    def label(self) -> str:
        return {"pwm_frequency_hz": "PWM frequency", "deadtime_s": "dead time"}[self.value]


@dataclass(frozen=True)
class DeviceInfo:
    vendor: str
    model: str
    firmware: str
    serial_number: str
    cpr: int  # encoder counts per mechanical revolution
    effort_unit: str  # "A", "Nm" or "duty"
    loop_rate_hz: float
    capabilities: frozenset[Capability]
    effort_limit: float  # the device's own effort limit, in effort_unit

    def as_dict(self) -> dict:
        return {
            "vendor": self.vendor,
            "model": self.model,
            "firmware": self.firmware,
            "serial_number": self.serial_number,
            "cpr": self.cpr,
            "effort_unit": self.effort_unit,
            "loop_rate_hz": self.loop_rate_hz,
            "capabilities": sorted(c.value for c in self.capabilities),
            "effort_limit": self.effort_limit,
        }


@dataclass(frozen=True)
class Gains:
    """Cascaded position -> velocity PI gains, in the device's effort unit."""

    pos_gain_per_s: float  # velocity setpoint per rad of position error [(rad/s)/rad]
    vel_gain: float  # effort per rad/s of velocity error
    vel_integrator_gain: float  # effort per rad of integrated velocity error


@dataclass(frozen=True)
class CompensationTable:
    """Feedforward effort added at measured angle ``2*pi*i/size`` (linear interpolation, wrapping)."""

    values: np.ndarray = field(repr=False)  # effort, in the device's effort unit
    units: str = "A"

    def __post_init__(self):
        values = np.ascontiguousarray(self.values, dtype=np.float64)
        if values.ndim != 1 or values.size < 2 or not np.all(np.isfinite(values)):
            raise ValueError("a compensation table needs at least 2 finite values")
        object.__setattr__(self, "values", values)

    @property
    def size(self) -> int:
        return int(self.values.size)

    @property
    def crc32(self) -> int:
        """CRC-32 of the values as little-endian float32, as they cross the wire."""
        return zlib.crc32(self.values.astype("<f4").tobytes())

    def evaluate(self, angle_rad: np.ndarray | float) -> np.ndarray:
        """The feedforward effort at ``angle_rad``, interpolated as the firmware does."""
        x = np.mod(np.asarray(angle_rad, dtype=float) / (2 * np.pi), 1.0) * self.size
        i0 = np.floor(x).astype(np.int64) % self.size
        frac = x - np.floor(x)
        return self.values[i0] + frac * (self.values[(i0 + 1) % self.size] - self.values[i0])


# --- errors -------------------------------------------------------------------------------
class DeviceError(MavcalError):
    """Cannot talk to the device as expected."""

    exit_code = ExitCode.DEVICE


class DeviceTimeout(DeviceError):
    """The device did not answer in time."""


class DeviceDisconnected(DeviceError):
    """The link to the device is gone."""


class DeviceProtocolError(DeviceError):
    """The device answered something the protocol does not allow."""


class DeviceUnsupported(DeviceError):
    """The device cannot do what was asked."""

    exit_code = ExitCode.UNSUPPORTED


class DeviceFault(DeviceError):
    """The device reported a fault and disarmed itself."""

    exit_code = ExitCode.FAULT

    def __init__(self, faults: Fault, message: str | None = None, samples: np.ndarray | None = None):
        self.faults = Fault(faults)
        self.samples = samples if samples is not None else np.empty(0, SAMPLE_DTYPE)
        super().__init__(message or f"device fault: {self.faults.describe()}")


# --- the interface ------------------------------------------------------------------------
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
        (default: every control cycle). Raises :class:`DeviceFault` (with the samples up
        to the fault) if the device faults meanwhile."""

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
