"""What the Device interface speaks: the state sample, control modes, faults, capabilities,
driver parameters, device info, stream decimation, gains and compensation tables.

Plain values shared by every layer that handles device data (the protocol codecs, the
simulator, recordings, collection, tables), below the interface itself (:mod:`.base`).
"""

from __future__ import annotations

import enum
import math
import zlib
from dataclasses import dataclass, field

import numpy as np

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
    max_table_size: int | None = None  # most entries upload_table takes; None: the device states no limit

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
            "max_table_size": self.max_table_size,
        }


@dataclass(frozen=True)
class Decimation:
    """How a stream turns control cycles into samples: one sample per ``cycles`` cycles,
    either their mean (``boxcar``: an anti-aliasing filter, its gain at frequency f is
    sinc(f * cycles / loop_rate)) or the last of them."""

    cycles: int  # control cycles per sample, >= 1
    boxcar: bool
    loop_rate_hz: float

    @property
    def rate_hz(self) -> float:
        return self.loop_rate_hz / self.cycles

    def as_dict(self) -> dict:
        return {"cycles_per_sample": self.cycles, "boxcar": self.boxcar, "loop_rate_hz": self.loop_rate_hz}


def cycles_for_rate(loop_rate_hz: float, rate_hz: float | None, max_rate_hz: float | None = None) -> int:
    """Control cycles per sample for a requested rate (None: every cycle), never faster than
    ``max_rate_hz`` (what the link carries)."""
    cycles = max(1, int(round(loop_rate_hz / rate_hz))) if rate_hz else 1
    if max_rate_hz:
        cycles = max(cycles, math.ceil(loop_rate_hz / max_rate_hz - 1e-9))
    return cycles


def ramp_duration_s(distance_rad: float, speed_rad_s: float, accel_rad_s2: float = 0.0) -> float:
    """Duration [s] of a move over ``distance_rad`` cruising at ``speed_rad_s`` with
    acceleration limit ``accel_rad_s2`` (0 = none), from rest to rest: trapezoidal, or
    triangular when the distance is too short to reach the speed."""
    d = abs(distance_rad)
    if not accel_rad_s2:
        return d / speed_rad_s
    if d >= speed_rad_s**2 / accel_rad_s2:
        return d / speed_rad_s + speed_rad_s / accel_rad_s2
    return 2.0 * math.sqrt(d / accel_rad_s2)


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
